"""Main loop of the bacal nodes: SIGINT and SIGTERM end the spin loop between callbacks.

The handlers ``rclpy.init`` installs raise KeyboardInterrupt in whatever Python code runs at
that moment -- inside rclpy's message conversion it surfaces from ``take_message`` as
``RuntimeError: Unable to convert call argument '0'`` -- and shut the context down from another
thread while the executor or a publisher still uses it (``RCLError``: context is not valid).
`init` installs handlers that only record the request instead; `spin_until_stopped` waits at
most ``SPIN_TIMEOUT_S`` at a time and returns once a signal came, so a callback in progress
always finishes and the node can be closed and destroyed before ``rclpy.try_shutdown()``.
"""

import signal
from typing import Any, Callable, Optional

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

SPIN_TIMEOUT_S = 0.1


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


def init(args: Optional[list[str]] = None) -> StopRequest:
    """Install a `StopRequest`, then initialise rclpy without its own signal handlers."""
    stop = StopRequest()
    stop.install()
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    return stop


def spin_until_stopped(node: Node, stop: StopRequest,
                       done: Optional[Callable[[], bool]] = None,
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
