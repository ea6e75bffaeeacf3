"""What the recorder of a bacal run records: topic selection, stored metadata, default name.

The ROS recorder node only converts its parameters and the graph into these calls.
``run_metadata`` gives the ``custom_data`` every recording of a run keeps: ``software_version``,
``recorder``, ``started_utc``, and when given ``stand_parameters`` (the text of the stand
parameter file), ``stand_params_file`` (its absolute path) and ``scenario``.
"""

import datetime
from pathlib import Path
from typing import Iterable, Sequence

from bacal_core.provenance import software_version
from bacal_core.run import topics

#: Recorded by default: every project topic and /diagnostics.
DEFAULT_TOPICS = (topics.NAMESPACE.rstrip('/'), topics.DIAGNOSTICS)
RECORDER = 'bacal_recording/recorder'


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
        arguments, if any.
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
        given = params_files_from_args(argv)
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
