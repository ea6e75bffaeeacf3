"""The recorder stops last, in every workflow: after a stop request it records on a little.

``ros2 launch``, a terminal's Ctrl-C and ``docker stop`` signal every process at once, while
the recording must hold every message the drivers and the estimator published until they
stopped (the front doors' supervisor stops the recorder last anyway). So on SIGINT or SIGTERM
the recorder keeps spinning — recording, flushing — until no other node publishes on any of
`DATA_TOPICS` (the drivers, the estimator and a player have left the graph) or the recorder's
``stop_grace_s`` has passed, and only then finishes the recording.
"""

import time
from typing import Iterable

from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node

from bacal_core.run import topics

#: What the drivers and the estimator publish: the recorder outlasts every publisher of these.
DATA_TOPICS = (topics.ANGLE, topics.SPECIFIC_FORCE, topics.ACCEL_RAW, topics.STATUS,
               topics.FACE_REQUEST, topics.NEXT_ANGLE, topics.RESULT, topics.DWELLS,
               topics.RUN_INPUTS)
#: Wall seconds spun after the last publisher left, for messages already on their way.
DRAIN_S = 0.3
POLL_S = 0.05


def other_publishers(node: Node, names: Iterable[str]) -> set[str]:
    """Return the nodes other than ``node`` that publish on any of ``names`` (``ns/name``)."""
    own = (node.get_name(), node.get_namespace())
    found = set()
    for topic in names:
        for info in node.get_publishers_info_by_topic(topic):
            if (info.node_name, info.node_namespace) != own:
                found.add(f'{info.node_namespace.rstrip("/")}/{info.node_name}')
    return found


def linger(node: Node, grace_s: float, names: Iterable[str] = DATA_TOPICS) -> set[str]:
    """Spin ``node`` until no other node publishes on ``names``, at most ``grace_s`` seconds.

    Parameters
    ----------
    node : rclpy.node.Node
        The recorder, still subscribed and with its timers.
    grace_s : float
        Longest wait, wall seconds (0: none).
    names : iterable of str
        Topics whose publishers are waited for.

    Returns
    -------
    set of str
        The publishers still in the graph when the wait ended (empty: all had left).
    """
    names = tuple(names)
    if grace_s <= 0 or not node.context.ok():
        return set()
    executor = SingleThreadedExecutor(context=node.context)
    executor.add_node(node)
    try:
        deadline = time.monotonic() + grace_s
        left = other_publishers(node, names)
        if left:
            node.get_logger().info(f'stop requested: recording until {", ".join(sorted(left))} '
                                   f'left (at most {grace_s:g} s)')
        while left and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=POLL_S)
            left = other_publishers(node, names)
        drain = time.monotonic() + DRAIN_S
        while time.monotonic() < drain:
            executor.spin_once(timeout_sec=POLL_S)
    finally:
        executor.remove_node(node)
        executor.shutdown(timeout_sec=0)
    if left:
        node.get_logger().warning(f'stop_grace_s ({grace_s:g} s) passed with '
                                  f'{", ".join(sorted(left))} still publishing')
    return left
