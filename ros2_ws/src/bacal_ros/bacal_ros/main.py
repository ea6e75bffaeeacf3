"""Main loop of the bacal nodes: SIGINT and SIGTERM end the spin loop between callbacks.

The handlers ``rclpy.init`` installs raise KeyboardInterrupt in whatever Python code runs at
that moment -- inside rclpy's message conversion it surfaces from ``take_message`` as
``RuntimeError: Unable to convert call argument '0'`` -- and shut the context down from another
thread while the executor or a publisher still uses it (``RCLError``: context is not valid).
`init` installs handlers that only record the request instead; `spin_until_stopped` waits at
most ``SPIN_TIMEOUT_S`` at a time and returns once a signal came, so a callback in progress
always finishes and the node can be closed and destroyed before ``rclpy.try_shutdown()``.

`run_node` is the ``main()`` of every bacal node: exit status 0 after a signal (or the node's
``signal_status``), 2 with one line on stderr for a bad parameter, 1 when an autostarted
lifecycle transition fails; a node that ends on its own tells its status through ``status``.
"""

import signal
import sys
from typing import Any, Callable, TypeVar

import rclpy
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.lifecycle import LifecycleNode, TransitionCallbackReturn
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from bacal_core.spec import ParameterError

SPIN_TIMEOUT_S = 0.1
EXIT_BAD_PARAMETER = 2
EXIT_TRANSITION_FAILED = 1

N = TypeVar('N', bound=Node)


class StopRequest:
    """SIGINT and SIGTERM handler that only records the request (true once one came)."""

    def __init__(self) -> None:
        self.signum = 0

    def install(self) -> None:
        """Handle SIGINT and SIGTERM from now on."""
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, self._handler)

    def __bool__(self) -> bool:
        return bool(self.signum)

    @property
    def name(self) -> str:
        """Return the name of the signal received (``SIGINT``), empty before one came."""
        return signal.Signals(self.signum).name if self.signum else ''

    def _handler(self, signum: int, frame: Any) -> None:
        self.signum = signum


def init(args: list[str] | None = None) -> StopRequest:
    """Install a `StopRequest`, then initialise rclpy without its own signal handlers."""
    stop = StopRequest()
    stop.install()
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    return stop


def spin_until_stopped(node: Node, stop: StopRequest,
                       done: Callable[[], bool] | None = None,
                       timeout_sec: float = SPIN_TIMEOUT_S) -> bool:
    """Spin ``node`` until a signal came or ``done()`` is true; tell whether a signal came.

    The signal handler runs between Python bytecodes, so each wait lasts at most
    ``timeout_sec``.
    """
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    try:
        while not stop and not (done is not None and done()):
            executor.spin_once(timeout_sec=timeout_sec)
    finally:
        executor.remove_node(node)
        executor.shutdown(timeout_sec=0)
    return bool(stop)


def autostart(node: LifecycleNode) -> bool:
    """Configure and activate ``node`` now; log and tell False when a transition fails."""
    for name, trigger in (('configure', node.trigger_configure),
                          ('activate', node.trigger_activate)):
        if trigger() != TransitionCallbackReturn.SUCCESS:
            node.get_logger().error(f'autostart: {name} failed, see above')
            return False
    return True


def run_node(name: str, factory: Callable[[], N], args: list[str] | None = None, *,
             errors: tuple[type[Exception], ...] = (),
             start: Callable[[N], bool] | None = None,
             close: Callable[[N], None] | None = None,
             done: Callable[[N], bool] | None = None,
             status: Callable[[N], int] | None = None,
             signal_status: int = 0) -> int:
    """
    Run one node from creation to a clean exit; the ``main()`` of every bacal node.

    Parameters
    ----------
    name : str
        Executable name, the prefix of the one line printed on a bad parameter.
    factory : callable
        Creates the node (after ``rclpy.init``); `ParameterError`, rclpy's
        ``ParameterException`` and ``errors`` raised here are bad configuration.
    args : list of str, optional
        Command-line arguments for ``rclpy.init`` (``--ros-args ...``).
    errors : tuple of exception types
        Further configuration errors of this node.
    start : callable, optional
        Called once before spinning (e.g. `autostart` when the node's parameter asks for it);
        False ends the node with status 1.
    close : callable, optional
        Called after the spin loop, before the node is destroyed (close ports, finish files).
    done : callable, optional
        Ends the spin loop when it returns True (a node that finishes on its own).
    status : callable, optional
        The exit status once the spin loop ended without a signal (default 0); it may print
        the one line that explains a non-zero status.
    signal_status : int
        The exit status after SIGINT or SIGTERM (130 for a tool whose work a signal cut short).

    Returns
    -------
    int
        The exit status.
    """
    stop = init(args)
    node: N | None = None
    try:
        try:
            node = factory()
        except (ParameterError, ParameterException) + errors as exc:
            print(f'{name}: {exc}', file=sys.stderr)
            return EXIT_BAD_PARAMETER
        if start is not None and not start(node):
            return EXIT_TRANSITION_FAILED
        current = node
        spin_until_stopped(node, stop, None if done is None else (lambda: done(current)))
        if stop:
            node.get_logger().info(f'{stop.name} received: stopping')
            return signal_status
        return 0 if status is None else status(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        return signal_status
    finally:
        if node is not None:
            if close is not None:
                close(node)
            node.destroy_node()
        rclpy.try_shutdown()
