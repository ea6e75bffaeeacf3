"""Lifecycle shape of the device drivers: cleanup, shutdown and error release the device.

A driver opens its port in configure; whichever way it leaves the configured states — cleanup,
shutdown, or an error in a transition — `DriverNode.release` closes the port and removes what
configure made, so no path leaves a device open.
"""

from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn


class DriverNode(LifecycleNode):
    """A lifecycle node that owns a device link; subclasses implement `release`."""

    def release(self) -> None:
        """Close the device and remove the publishers and timers made in configure."""
        raise NotImplementedError

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.release()
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.release()
        return TransitionCallbackReturn.SUCCESS

    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.release()
        return TransitionCallbackReturn.SUCCESS
