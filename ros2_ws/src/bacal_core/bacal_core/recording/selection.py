"""What the recorder of a bacal run records: topic selection, stored metadata, default name.

The ROS recorder node only converts its parameters and the graph into these calls.
``KNOWN_TOPICS`` are the topics it subscribes to from its start, with their types and QoS, so
that nothing published before its first discovery is lost; any other topic under ``topics`` is
found by discovery. ``run_metadata`` gives the ``custom_data`` every recording of a run keeps:
``software_version``, ``recorder``, ``started_utc``, and when given ``stand_parameters`` (the
text of the stand parameter file), ``stand_params_file`` (its absolute path) and ``scenario``.
"""

import datetime
from pathlib import Path
from typing import Iterable, Sequence

from bacal_core.provenance import software_version
from bacal_core.run import topics

#: The log of every node (rcl_interfaces/msg/Log).
ROSOUT = '/rosout'
#: Recorded by default: every project topic, /diagnostics and the nodes' log.
DEFAULT_TOPICS = (topics.NAMESPACE.rstrip('/'), topics.DIAGNOSTICS, ROSOUT)
RECORDER = 'bacal_recording/recorder'
#: The prefix of the parameter files ``launch_ros`` writes to the temporary directory (a
#: node's parameter dict, a file with substitutions): never the stand file.
LAUNCH_TEMPORARY_PREFIX = 'launch_params_'

#: Topics of known type and QoS, subscribed from the recorder's start: name → (type, QoS
#: kind). The kinds are the profiles of ``bacal_ros.qos`` by lower-case name (docs/interface.md
#: §1, DESIGN.md §5), ``sensor_data`` and ``rosout`` (the QoS rcl gives every log publisher).
KNOWN_TOPICS = {
    topics.ANGLE: ('sensor_msgs/msg/JointState', 'data'),
    topics.SPECIFIC_FORCE: ('sensor_msgs/msg/Imu', 'events'),
    topics.ACCEL_RAW: ('geometry_msgs/msg/Vector3Stamped', 'sensor_data'),
    topics.TARGET: ('std_msgs/msg/Float64', 'command'),
    topics.FACE: ('std_msgs/msg/UInt8', 'latched'),
    topics.FACE_REQUEST: ('std_msgs/msg/UInt8', 'latched'),
    topics.NEXT_ANGLE: ('std_msgs/msg/Float64', 'latched'),
    topics.STATUS: ('std_msgs/msg/String', 'latched'),
    topics.RESULT: ('std_msgs/msg/String', 'latched'),
    topics.DWELLS: ('std_msgs/msg/String', 'history'),
    topics.RUN_INPUTS: ('std_msgs/msg/String', 'history'),
    topics.DIAGNOSTICS: ('diagnostic_msgs/msg/DiagnosticArray', 'diagnostics'),
    ROSOUT: ('rcl_interfaces/msg/Log', 'rosout'),
}


def check_topics(prefixes: Sequence[str]) -> list[str]:
    """Return ``prefixes`` as a list; ValueError unless all are absolute and there is one."""
    bad = [t for t in prefixes if not t.startswith('/')]
    if not prefixes or bad:
        raise ValueError(f'topics must be absolute topic names (at least one), got '
                         f'{list(prefixes)!r}')
    return list(prefixes)


def wanted(topic: str, prefixes: Iterable[str]) -> bool:
    """Tell whether ``topic`` is one of ``prefixes`` or lies under one of them."""
    return any(topic == p or topic.startswith(p.rstrip('/') + '/') for p in prefixes)


def known_topics(prefixes: Iterable[str]) -> dict[str, tuple[str, str]]:
    """Return the `KNOWN_TOPICS` that ``prefixes`` select, in the table's order."""
    prefixes = list(prefixes)
    return {name: known for name, known in KNOWN_TOPICS.items() if wanted(name, prefixes)}


def is_launch_temporary(path: str) -> bool:
    """Tell whether ``path`` is a parameter file ``launch_ros`` wrote (``launch_params_*``)."""
    return Path(path).name.startswith(LAUNCH_TEMPORARY_PREFIX)


def params_files_from_args(argv: Sequence[str]) -> list[str]:
    """Return the ``--params-file`` paths among the ROS arguments of a command line."""
    files, in_ros = [], False
    for i, arg in enumerate(argv):
        if arg == '--ros-args':
            in_ros = True
        elif arg == '--':
            in_ros = False
        elif in_ros and arg == '--params-file' and i + 1 < len(argv):
            files.append(argv[i + 1])
    return files


def default_output(now: datetime.datetime) -> str:
    """Return rosbag2's default recording name for local time ``now``."""
    return f'rosbag2_{now.strftime("%Y_%m_%d-%H_%M_%S")}'


def run_metadata(stand_params_file: str, scenario: str, argv: Sequence[str],
                 started: datetime.datetime) -> dict[str, str]:
    """Return the ``custom_data`` of a recording (module docstring).

    Parameters
    ----------
    stand_params_file : str
        The stand parameter YAML to store; empty: the last ``--params-file`` of ``argv``'s ROS
        arguments that ``launch_ros`` did not write (`is_launch_temporary`), if any.
    scenario : str
        Scenario name or YAML text; empty: none stored.
    argv : sequence of str
        The recorder's command line.
    started : datetime.datetime
        Start of the recording, timezone-aware.

    Raises
    ------
    ValueError
        When the stand parameter file cannot be read, naming it.
    """
    custom = {'software_version': software_version(), 'recorder': RECORDER,
              'started_utc': started.astimezone(datetime.timezone.utc).isoformat()}
    if not stand_params_file:
        given = [f for f in params_files_from_args(argv) if not is_launch_temporary(f)]
        stand_params_file = given[-1] if given else ''
    if stand_params_file:
        try:
            custom['stand_parameters'] = Path(stand_params_file).read_text()
        except (OSError, UnicodeDecodeError) as exc:
            raise ValueError(f'stand_params_file {stand_params_file!r} cannot be read: '
                             f'{exc}') from None
        custom['stand_params_file'] = str(Path(stand_params_file).resolve())
    if scenario:
        custom['scenario'] = scenario
    return custom
