"""The node graph of a run, as commands: the one definition of what a run starts.

``./bacal run``, ``./bacal demo`` and both launch files start this graph — turntable driver,
accelerometer driver, estimator, recorder, and for the demo the virtual stand in front of it —
with the same executables, node names, parameter files and parameters: the front doors start
the commands as processes (``bacal_bringup.session``), the launch files turn them into
``launch_ros`` actions (``bacal_bringup.launch_graph``). Node parameters go on the command line
(``--ros-args --params-file … -p NODE:name:=value``), as ``ros2 run`` would pass them; the node
prefix makes them beat the params files' section of the node in any order of sections.

The drivers are never autostarted: they are configured and activated once the recorder and the
estimator subscribe to the data topics (`DATA_LISTENERS`, ``bacal_bringup.activation``), so the
recording holds every message the estimator decides on and a replay reproduces the live run.

The restart policy is here too: the recorder and the estimator carry ``restart_parameters``
(``resume: true``) and ``max_restarts`` (3). When one dies mid-run, the supervisor of the front
doors and the launch files (``launch_graph``) both start it again with those parameters, as
`NodeCommand.restarts_after` decides, so the recorder continues its recording with a new file
and the estimator takes its accepted dwells back from its journal (docs/reliability.md); any
other node that dies ends the run.

Pure: no rclpy. Executables and shared files are found by lookup functions (the ament index at
run time).
"""

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

from bacal_core.recording.writer import DISK_FULL_EXIT
from bacal_core.run import topics

#: Stop ranks: the supervisor stops rank 0 first, the recorder (rank 1) last.
STOP_FIRST, STOP_LAST = 0, 1
#: The lifecycle drivers, in the order they are configured and activated.
DRIVER_NODES = ('turntable_driver', 'accel_driver')
#: The data topics the estimator decides on; the recorder must hear them from the first message.
DATA_LISTENERS = {topics.ANGLE: ('bacal_recorder', 'bacal_estimator'),
                  topics.SPECIFIC_FORCE: ('bacal_recorder', 'bacal_estimator')}
#: ``driver_configs`` key → (package, file in its ``config/``): each driver's shipped parameters.
DRIVER_CONFIGS = {'turntable': ('bacal_turntable', 'turntable.yaml'),
                  'accel': ('bacal_accel', 'accel.yaml')}
#: The virtual stand's stand parameter file, in bacal_bringup's ``config/``.
VIRTUAL_STAND_FILE = 'virtual_stand.yaml'
#: What the recorder and the estimator are restarted with when they die during a run.
RESUME = {'resume': True}
#: How many times a node with ``restart_parameters`` is restarted in one run.
MAX_RESTARTS = 3
#: Exit statuses after which no node is restarted: the recorder's disk is full.
FINAL_EXITS = (DISK_FULL_EXIT,)
#: Wall seconds the activator waits for each step (nodes up, subscriptions, transitions).
ACTIVATION_TIMEOUT_S = 60.0


@dataclass(frozen=True)
class NodeCommand:
    """One process of the graph: which executable, with which ROS arguments."""

    name: str
    package: str
    executable: str
    parameters: dict[str, Any] = field(default_factory=dict)
    params_files: tuple[Path, ...] = ()
    extra_args: tuple[str, ...] = ()
    stop_rank: int = STOP_FIRST
    node_name: str = ''
    lifecycle: bool = False
    restart_parameters: dict[str, Any] | None = None
    max_restarts: int = MAX_RESTARTS

    def restarts_after(self, returncode: int, restarts: int) -> bool:
        """Tell whether the process is started again after it exited with ``returncode``.

        ``restarts``: how often it was restarted already. Only a process with
        ``restart_parameters`` is, at most ``max_restarts`` times, never after `FINAL_EXITS`.
        """
        return (self.restart_parameters is not None and restarts < self.max_restarts
                and returncode not in FINAL_EXITS)

    def run_parameters(self, restart: bool = False) -> dict[str, Any]:
        """Return the parameters of the first start, or of a restart (``restart_parameters``)."""
        return {**self.parameters, **((self.restart_parameters or {}) if restart else {})}

    def argv(self, lookup: Callable[[str, str], Path], restart: bool = False) -> list[str]:
        """Return the command line, with the executable found by ``lookup(pkg, exe)``.

        ``restart``: the command that restarts the process (its ``restart_parameters`` added).
        """
        args = [str(lookup(self.package, self.executable)), *self.extra_args]
        # ``-p NODE:name:=value``: a bare ``-p`` goes to ``/**``, which loses to the params
        # file's section of the node whenever that file names ``/**`` first
        prefix = f'{self.node_name}:' if self.node_name else ''
        ros = [f'{prefix}{k}:={ros_value(v)}' for k, v in self.run_parameters(restart).items()]
        if ros or self.params_files:
            args.append('--ros-args')
            for path in self.params_files:
                args += ['--params-file', str(path)]
            for item in ros:
                args += ['-p', item]
        return args


@dataclass(frozen=True)
class VirtualStandFiles:
    """What the virtual stand creates in a demo's run directory (the graph needs them)."""

    turntable_port: Path
    accel_port: Path
    stand_file: Path
    truth: Path

    @classmethod
    def of(cls, out: Path) -> 'VirtualStandFiles':
        """Return the files of run directory ``out``: ptys in ``tty/``, ``stand.yaml``."""
        out = Path(out)
        return cls(out / 'tty' / 'turntable', out / 'tty' / 'accel', out / 'stand.yaml',
                   out / 'truth.yaml')

    def waited_for(self) -> dict[str, Path]:
        """Return the files the graph cannot start without, by what they are."""
        return {'turntable': self.turntable_port, 'accel': self.accel_port,
                'stand parameters': self.stand_file}


def ros_value(value: Any) -> str:
    """Format a parameter value for ``-p name:=value`` (YAML syntax, as rcl parses it)."""
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, (int, float)):
        return repr(value)
    if isinstance(value, (list, tuple)):
        return '[' + ', '.join(ros_value(v) for v in value) + ']'
    text = str(value)
    return text if text and all(c.isalnum() or c in '/._-' for c in text) else repr(text)


def driver_configs(share: Callable[[str], Path]) -> dict[str, Path]:
    """Return the drivers' shipped parameter files, ``share(package)`` being its share dir."""
    return {key: Path(share(package)) / 'config' / name
            for key, (package, name) in DRIVER_CONFIGS.items()}


def stand_graph(params_file: Path, output_dir: Path, turntable_port: str | None,
                accel_port: str | None, use_sim_time: bool,
                estimator_parameters: dict[str, Any] | None = None,
                driver_configs: dict[str, Path] | None = None) -> list[NodeCommand]:
    """
    Return the nodes of a run, recorder first so it sees every message from the start.

    Parameters
    ----------
    params_file : Path
        The stand parameter file (``stand.yaml`` shape, docs/interface.md §2), read by every
        node (``/**`` key) — the estimator takes the stand quantities and dwell times from it.
    output_dir : Path
        Run directory: ``recording/`` and ``calibration.yaml`` go there.
    turntable_port, accel_port : str or None
        Serial ports (device paths or pyserial URLs); None: the ``port`` of the parameter file.
    use_sim_time : bool
        True on the virtual stand (``/clock``), False on the stand.
    estimator_parameters : dict, optional
        Further estimator parameters that override the file (e.g. ``drive_table``).
    driver_configs : dict, optional
        ``turntable``/``accel`` → the driver's shipped parameter file, read before
        ``params_file`` (so the stand file and the ports given here override it).
    """
    common = {'use_sim_time': use_sim_time}
    files = (Path(params_file),)
    configs = driver_configs or {}
    table = {} if turntable_port is None else {'port': turntable_port}
    accel = {} if accel_port is None else {'port': accel_port}
    return [
        NodeCommand('recorder', 'bacal_recording', 'recorder', params_files=files,
                    parameters={**common, 'output_dir': str(Path(output_dir) / 'recording'),
                                'stand_params_file': str(Path(params_file).resolve())},
                    stop_rank=STOP_LAST, node_name='bacal_recorder',
                    restart_parameters=RESUME),
        # the long-lived owner of /bacal/run/face: operators and set_face set its parameter
        NodeCommand('face', 'bacal_bringup', 'face', parameters=common,
                    node_name=topics.FACE_OWNER.lstrip('/')),
        NodeCommand('turntable', 'bacal_turntable', 'turntable_driver',
                    params_files=_with(configs.get('turntable'), files),
                    parameters={**common, **table, 'autostart': False},
                    node_name=DRIVER_NODES[0], lifecycle=True),
        NodeCommand('accel', 'bacal_accel', 'accel_driver',
                    params_files=_with(configs.get('accel'), files),
                    parameters={**common, **accel, 'autostart': False},
                    node_name=DRIVER_NODES[1], lifecycle=True),
        NodeCommand('estimator', 'bacal_estimator', 'estimator', params_files=files,
                    parameters={**common, 'output_dir': str(output_dir),
                                **(estimator_parameters or {})},
                    node_name='bacal_estimator', restart_parameters=RESUME),
        # the stand in 3D from the table angle and the face (it only listens)
        NodeCommand('stand_view', 'bacal_bringup', 'stand_view',
                    parameters={**common, 'stand_params_files': [str(p) for p in files]},
                    node_name='bacal_stand_view'),
    ]


def virtual_stand(scenario: Path, speed: float, out: Path, base: Path) -> NodeCommand:
    """Return the virtual stand's command: ptys, truth and stand file as `VirtualStandFiles`.

    The stand file it writes is ``base`` (the installed ``virtual_stand.yaml``) with the
    scenario's stand quantities and plan: the one file every node of the demo reads and the
    recorder stores.
    """
    files = VirtualStandFiles.of(out)
    return NodeCommand('virtual_stand', 'bacal_sim', 'virtual_stand',
                       extra_args=('--scenario', str(scenario), '--speed', repr(float(speed)),
                                   '--tty-dir', str(files.turntable_port.parent),
                                   '--truth-out', str(files.truth),
                                   '--params-out', str(files.stand_file),
                                   '--params-base', str(base)),
                       node_name='virtual_stand')


def demo_graph(out: Path, driver_configs: dict[str, Path] | None = None) -> list[NodeCommand]:
    """
    Return the run graph of a demo, started once the virtual stand's files exist.

    Parameters
    ----------
    out : Path
        Run directory of the demo (the virtual stand's ``tty/`` and ``stand.yaml`` are there).
    driver_configs : dict, optional
        As for `stand_graph`.
    """
    files = VirtualStandFiles.of(out)
    return stand_graph(files.stand_file, out, str(files.turntable_port), str(files.accel_port),
                       use_sim_time=True, driver_configs=driver_configs)


def activator(timeout_s: float = ACTIVATION_TIMEOUT_S) -> NodeCommand:
    """Return the command that activates the drivers once `DATA_LISTENERS` subscribed.

    The front doors do this step in-process (``RunSession.activate_drivers``); under launch this
    one-shot process does it (``ros2 run bacal_bringup activate``).
    """
    return NodeCommand('activate', 'bacal_bringup', 'activate',
                       extra_args=('--timeout', repr(float(timeout_s))),
                       node_name='bacal_activate')


def live_view(address: str, use_sim_time: bool) -> NodeCommand:
    """Return the Foxglove WebSocket server's command (``--foxglove [HOST:]PORT``).

    ``address`` is ``[HOST:]PORT`` as the node's ``address`` parameter reads it. The server is
    stopped last, with the recorder, so a viewer follows the run to its end.
    """
    return NodeCommand('foxglove', 'bacal_bringup', 'foxglove',
                       parameters={'use_sim_time': use_sim_time, 'address': address},
                       stop_rank=STOP_LAST, node_name='bacal_foxglove')


def _with(first: Path | None, files: tuple[Path, ...]) -> tuple[Path, ...]:
    return files if first is None else (Path(first), *files)
