"""The run graph (``bacal_bringup.graph``) as ``launch`` actions, for the two launch files.

`node_action` turns one `NodeCommand` into a ``launch_ros`` ``Node`` (``LifecycleNode`` for a
driver) with the same executable, node name, parameter files (in order) and parameters as the
front doors pass on the command line. The graph's guarantees hold under launch too: the drivers
are activated by the ``activate`` process once the recorder and the estimator listen
(`activator_actions`); a graph node that exits is started again as the supervisor of
``./bacal run`` would restart it (`NodeCommand.restarts_after`: the recorder and the estimator,
with their ``restart_parameters``, at most ``max_restarts`` times), and any other exit ends the
launch; the recorder gets the longest SIGINT-to-SIGTERM time, and itself keeps recording after
a stop request until the data publishers have left (its ``stop_grace_s``).

launch's own ``respawn`` is not used: it starts the command prepared for the first start again
(the same ``--params-file``), so it cannot add ``resume: true``, and it does not look at the
exit status (a recorder whose disk is full must not come back). Each restart is a new action
returned by the dead one's ``on_exit``.

``launch`` and ``launch_ros`` are imported inside the functions: they exist only where
``ros2 launch`` runs, and the rest of the package (and its tests) must not need them.
"""

import os
from pathlib import Path
import time
from typing import Any, Callable, Iterable

from bacal_bringup.graph import live_view, NodeCommand, STOP_LAST

#: Seconds from launch's SIGINT to its SIGTERM, and on to SIGKILL, for the recorder (its
#: ``stop_grace_s`` and the recording's finish must fit) and for every other node.
RECORDER_SIGTERM_S, RECORDER_SIGKILL_S = 20.0, 10.0
NODE_SIGTERM_S, NODE_SIGKILL_S = 5.0, 5.0
#: Wall seconds a demo launch waits for the virtual stand's ptys and stand file.
FILES_TIMEOUT_S = 60.0
FILES_POLL_S = 0.2


class LaunchArgumentError(RuntimeError):
    """A launch argument is missing or wrong; launch prints the message as one line."""


def share(package: str) -> Path:
    """Return a package's installed share directory (the ament index)."""
    from ament_index_python.packages import get_package_share_directory
    return Path(get_package_share_directory(package))


def argument(context: Any, name: str) -> str:
    """Return the value of launch argument ``name`` in ``context``."""
    from launch.substitutions import LaunchConfiguration
    return LaunchConfiguration(name).perform(context)


def flag(context: Any, name: str) -> bool:
    """Return a ``true``/``false`` launch argument; LaunchArgumentError for anything else."""
    text = argument(context, name).strip().lower()
    if text not in ('true', 'false'):
        raise LaunchArgumentError(f'{name}:={text} must be true or false')
    return text == 'true'


def stand_file(context: Any, launch_file: str, name: str = 'params_file') -> Path:
    """Return the stand parameter file of argument ``name``; refuse a launch without one."""
    text = argument(context, name).strip()
    if not text:
        raise LaunchArgumentError(f'{launch_file}: no stand file: give {name}:=STAND.yaml, the '
                                  "stand's attested delta_arcsec, g_local_mps2, level_arcsec")
    path = Path(text).expanduser().resolve()
    if not path.is_file():
        raise LaunchArgumentError(f'{launch_file}: {name}:={text}: no such file')
    return path


def _shutdown(reason: str) -> list[Any]:
    """Return the actions that end the launch: one line with ``reason``, then a Shutdown.

    launch itself does not print a Shutdown's reason.
    """
    from launch.actions import EmitEvent, LogInfo
    from launch.events import Shutdown
    return [LogInfo(msg=f'error: {reason}; ending the launch'),
            EmitEvent(event=Shutdown(reason=reason))]


def _end_launch(reason: Callable[[int], str | None]) -> Callable[[Any, Any], list[Any]]:
    """Return an ``on_exit`` handler: shut the launch down with ``reason(returncode)``.

    Nothing when ``reason`` gives None or when launch is shutting down already (a second
    Shutdown event makes launch_ros log an error).
    """
    def on_exit(event: Any, context: Any) -> list[Any]:
        text = reason(event.returncode)
        return [] if text is None or context.is_shutdown else _shutdown(text)

    return on_exit


def _restart_or_end(command: NodeCommand, restarts: int) -> Callable[[Any, Any], list[Any]]:
    """Return a graph node's ``on_exit``: its restart (``restarts`` done so far), or the end.

    The restart is the action of ``command`` with its restart parameters, announced with one
    line as the supervisor does; an exit that is not restarted shuts the launch down. Nothing
    when launch is shutting down already.
    """
    def on_exit(event: Any, context: Any) -> list[Any]:
        if context.is_shutdown:
            return []
        code = event.returncode
        if command.restarts_after(code, restarts):
            from launch.actions import LogInfo
            return [LogInfo(msg=f'warning: {command.name} exited with status {code}; restarted '
                                f'({restarts + 1} of {command.max_restarts})'),
                    node_action(command, restarts=restarts + 1)]
        again = f' (restarted {restarts} of {command.max_restarts} times)' if restarts else ''
        return _shutdown(f'{command.name} exited with status {code}{again}')

    return on_exit


def node_action(command: NodeCommand, end_launch_on_exit: bool = True,
                restarts: int = 0) -> Any:
    """Return the ``launch_ros`` action that starts ``command`` as ``ros2 run`` would.

    Parameters
    ----------
    command : NodeCommand
        One process of the graph.
    end_launch_on_exit : bool
        Act on this process's exit: restart it if the graph restarts it, else shut the whole
        launch down (a graph node that dies ends the run, as under ``./bacal run``).
    restarts : int
        How often the process was restarted before (0: its first start; more: a restart, with
        its ``restart_parameters``).
    """
    from launch_ros.actions import LifecycleNode, Node
    last = command.stop_rank == STOP_LAST
    parameters = command.run_parameters(restart=restarts > 0)
    options: dict[str, Any] = {
        'package': command.package, 'executable': command.executable, 'output': 'screen',
        'parameters': [*(str(p) for p in command.params_files),
                       *([parameters] if parameters else [])],
        'arguments': list(command.extra_args),
        'sigterm_timeout': str(RECORDER_SIGTERM_S if last else NODE_SIGTERM_S),
        'sigkill_timeout': str(RECORDER_SIGKILL_S if last else NODE_SIGKILL_S)}
    if end_launch_on_exit:
        options['on_exit'] = _restart_or_end(command, restarts)
    if command.lifecycle:
        return LifecycleNode(name=command.node_name, namespace='', **options)
    if command.node_name:
        # a named node in a namespace gets its parameters under its full name, which beats the
        # stand file's ``bacal_estimator:`` section (``/**`` would lose to it, whatever the
        # order): as ``-p`` does on the command line of the front doors
        options.update(name=command.node_name, namespace='')
    return Node(**options)


def activator_actions(command: NodeCommand) -> list[Any]:
    """Return the activator's action and the handler that ends the launch if it fails."""
    from launch.actions import RegisterEventHandler
    from launch.event_handlers import OnProcessExit
    action = node_action(command, end_launch_on_exit=False)
    on_exit = _end_launch(
        lambda code: None if code == 0 else f'{command.name} exited with status {code}')
    return [action, RegisterEventHandler(OnProcessExit(target_action=action, on_exit=on_exit))]


def run_dir(context: Any, name: str, parent: str) -> str:
    """Return the run directory argument ``name``, else a new ``parent/<UTC date-time>``."""
    given = argument(context, name)
    if given:
        return os.path.abspath(given)
    return os.path.join(os.getcwd(), parent, time.strftime('%Y%m%dT%H%M%SZ', time.gmtime()))


def live_view_of(context: Any, use_sim_time: bool) -> list[NodeCommand]:
    """Return the Foxglove server of ``foxglove:=[HOST:]PORT`` (none when it is empty)."""
    address = argument(context, 'foxglove').strip()
    if not address:
        return []
    from bacal_recording.foxglove_server import parse_address
    try:
        parse_address(address)
    except ValueError as exc:
        raise LaunchArgumentError(f'foxglove:={address}: {exc}') from None
    return [live_view(address, use_sim_time)]


def graph_actions(commands: Iterable[NodeCommand], activate: NodeCommand) -> list[Any]:
    """Return the actions of a run graph and of its activator."""
    return [*(node_action(c) for c in commands), *activator_actions(activate)]


def when_files_exist(paths: dict[str, Path], then: Callable[[], list[Any]],
                     timeout_s: float = FILES_TIMEOUT_S) -> Any:
    """Return an action that runs ``then()``'s actions once every path exists.

    Polls every `FILES_POLL_S` seconds without blocking launch; ends the launch with one line
    naming the missing files after ``timeout_s``.
    """
    from launch.actions import OpaqueFunction, TimerAction
    polls = max(1, int(timeout_s / FILES_POLL_S))

    def poll(context: Any, left: int) -> list[Any]:
        missing = [k for k, p in paths.items() if not Path(p).exists()]
        if not missing:
            return then()
        if left <= 0:
            return _shutdown(f'{", ".join(missing)} did not appear within {timeout_s:g} s')
        return [TimerAction(period=FILES_POLL_S, actions=[
            OpaqueFunction(function=poll, args=[left - 1])])]

    return OpaqueFunction(function=poll, args=[polls])
