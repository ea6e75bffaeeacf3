"""The node graph of a run, as commands: one place for what ``demo`` and ``run`` start.

Both start the same graph as separate processes — turntable driver, accelerometer driver,
estimator, recorder — and the demo adds the virtual stand in front of it. The launch file
``stand.launch.py`` starts the same nodes with the same parameters on a ROS install. Node
parameters go on the command line (``--ros-args -p name:=value`` and ``--params-file``), exactly
as ``ros2 run`` would pass them.

Pure: no rclpy. Executables are found by a lookup function (the ament index at run time).
"""

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

#: Stop ranks: the supervisor stops rank 0 first, the recorder (rank 1) last.
STOP_FIRST, STOP_LAST = 0, 1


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

    def argv(self, lookup: Callable[[str, str], Path]) -> list[str]:
        """Return the command line, with the executable found by ``lookup(pkg, exe)``."""
        args = [str(lookup(self.package, self.executable)), *self.extra_args]
        ros = [f'{k}:={ros_value(v)}' for k, v in self.parameters.items()]
        if ros or self.params_files:
            args.append('--ros-args')
            for path in self.params_files:
                args += ['--params-file', str(path)]
            for item in ros:
                args += ['-p', item]
        return args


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


def _with(first: Path | None, files: tuple[Path, ...]) -> tuple[Path, ...]:
    return files if first is None else (Path(first), *files)


def stand_graph(params_file: Path, output_dir: Path, turntable_port: str | None,
                accel_port: str | None, use_sim_time: bool,
                estimator_parameters: dict[str, Any] | None = None,
                driver_configs: dict[str, Path] | None = None) -> list[NodeCommand]:
    """
    Return the four nodes of a run, recorder first so it sees every message from the start.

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
                    parameters={**common, 'output_dir': str(Path(output_dir) / 'recording')},
                    stop_rank=STOP_LAST, node_name='bacal_recorder'),
        NodeCommand('turntable', 'bacal_turntable', 'turntable_driver',
                    params_files=_with(configs.get('turntable'), files),
                    parameters={**common, **table, 'autostart': False},
                    node_name='turntable_driver'),
        NodeCommand('accel', 'bacal_accel', 'accel_driver',
                    params_files=_with(configs.get('accel'), files),
                    parameters={**common, **accel, 'autostart': False},
                    node_name='accel_driver'),
        NodeCommand('estimator', 'bacal_estimator', 'estimator', params_files=files,
                    parameters={**common, 'output_dir': str(output_dir),
                                **(estimator_parameters or {})},
                    node_name='bacal_estimator'),
    ]
