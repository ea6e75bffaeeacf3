"""Bring the lifecycle drivers to active once the data topics' listeners have subscribed.

The one implementation of the graph's activation order, used in-process by ``./bacal run`` and
``./bacal demo`` (``RunSession.activate_drivers``) and, under ``ros2 launch``, by the one-shot
``ros2 run bacal_bringup activate``: wait for the drivers' lifecycle services, configure every
driver (opens the ports), wait until the recorder and the estimator subscribe to the data topics
(``bacal_bringup.graph.DATA_LISTENERS``), then activate every driver. Whoever calls it supplies
``spin``: how to process callbacks for a while (and to notice a stop request or a dead child).
"""

import time
from typing import Any, Callable, Mapping

from lifecycle_msgs.msg import State, Transition
from lifecycle_msgs.srv import ChangeState, GetState
from rclpy.client import Client
from rclpy.node import Node

STEP_NAMES = {Transition.TRANSITION_CONFIGURE: 'configure',
              Transition.TRANSITION_ACTIVATE: 'activate'}


class ActivationError(RuntimeError):
    """A driver did not come up, a listener did not subscribe, or a transition failed.

    ``driver`` names the driver whose transition failed (empty for a time-out).
    """

    def __init__(self, message: str, driver: str = '') -> None:
        super().__init__(message)
        self.driver = driver


def activate_drivers(node: Node, spin: Callable[[float], None], names: tuple[str, ...],
                     timeout: float, listeners: Mapping[str, tuple[str, ...]] | None = None,
                     on_active: Callable[[str], None] | None = None) -> None:
    """Bring lifecycle nodes to active: configure all (opens the ports), then activate.

    Parameters
    ----------
    node : rclpy.node.Node
        The node that calls the lifecycle services and looks at the graph.
    spin : callable
        ``spin(seconds)`` processes ``node``'s callbacks for about that long.
    names : tuple of str
        Lifecycle node names.
    timeout : float
        Wall seconds for each step.
    listeners : dict, optional
        Topic → node names that must have subscribed to it before the drivers go active,
        so that the recorder holds every message the estimator decides on (a replay of
        the recording then reproduces the live run).
    on_active : callable, optional
        Called with each node name once it is active.

    Raises
    ------
    ActivationError
        Naming the node, topic or transition that failed.
    """
    clients: dict[str, tuple[Client, Client]] = {}
    try:
        deadline = time.monotonic() + timeout
        for name in names:
            get = node.create_client(GetState, f'/{name}/get_state')
            change = node.create_client(ChangeState, f'/{name}/change_state')
            clients[name] = (get, change)
            while not (get.service_is_ready() and change.service_is_ready()):
                if time.monotonic() > deadline:
                    raise ActivationError(f'lifecycle node /{name} did not come up within '
                                          f'{timeout:g} s')
                spin(0.1)
        for name in names:
            _transition(node, spin, name, *clients[name], Transition.TRANSITION_CONFIGURE,
                        State.PRIMARY_STATE_INACTIVE, timeout)
        wait_for_listeners(node, spin, listeners or {}, timeout)
        for name in names:
            _transition(node, spin, name, *clients[name], Transition.TRANSITION_ACTIVATE,
                        State.PRIMARY_STATE_ACTIVE, timeout)
            if on_active is not None:
                on_active(name)
    finally:
        for get, change in clients.values():
            node.destroy_client(get)
            node.destroy_client(change)


def wait_for_listeners(node: Node, spin: Callable[[float], None],
                       listeners: Mapping[str, tuple[str, ...]], timeout: float) -> None:
    """Wait until every topic's listed nodes subscribe to it; ActivationError after timeout."""
    deadline = time.monotonic() + timeout
    for topic, nodes in listeners.items():
        while True:
            subscribed = {i.node_name for i in node.get_subscriptions_info_by_topic(topic)}
            missing = [n for n in nodes if n not in subscribed]
            if not missing:
                break
            if time.monotonic() > deadline:
                raise ActivationError(f'{", ".join(missing)} did not subscribe to {topic} '
                                      f'within {timeout:g} s')
            spin(0.1)


def _transition(node: Node, spin: Callable[[float], None], name: str, get: Client,
                change: Client, transition: int, goal: int, timeout: float) -> None:
    state = _call(spin, get, GetState.Request(), time.monotonic() + timeout, name
                  ).current_state.id
    if state == goal or (goal == State.PRIMARY_STATE_INACTIVE
                         and state == State.PRIMARY_STATE_ACTIVE):
        return
    request = ChangeState.Request()
    request.transition.id = transition
    if not _call(spin, change, request, time.monotonic() + timeout, name).success:
        raise ActivationError(f'/{name} failed to {STEP_NAMES[transition]}', driver=name)


def _call(spin: Callable[[float], None], client: Client, request: Any, deadline: float,
          name: str) -> Any:
    started = time.monotonic()
    future = client.call_async(request)
    while not future.done():
        if time.monotonic() > deadline:
            raise ActivationError(f'/{name}: no answer from {client.srv_name} within '
                                  f'{deadline - started:.0f} s')
        spin(0.05)
    return future.result()
