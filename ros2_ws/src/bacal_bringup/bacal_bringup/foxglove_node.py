"""Foxglove WebSocket server node: the live run in the Foxglove app, as foxglove_bridge serves it.

``ros2 run bacal_bringup foxglove --ros-args -p address:="'[HOST:]PORT'"`` (``./bacal demo`` and
``run`` start it with ``--foxglove [HOST:]PORT``; ``play`` serves a recording itself through the
same `bacal_recording.foxglove_server`). Every ``/bacal`` topic, ``/diagnostics`` and
``/rosout`` (the recorder's selection) is advertised as a channel once it has a publisher
(topics are discovered periodically), with its ROS 2 schema the way rosbag2 and foxglove_bridge
give it (``ros2msg`` schema, ``cdr`` encoding). A topic is subscribed only while a client
subscribes to its channel, raw, and its CDR bytes are forwarded unchanged, stamped with the node
clock (simulated time under ``use_sim_time``; the server also broadcasts that time). A client
that subscribes to a transient-local topic gets its latched messages: the subscription is made
again for it. With no client connected the node subscribes to nothing.

A channel that appears while a client is connected can be subscribed by the client before the
SDK server has registered it for that client (foxglove-sdk sends the advertisement first): the
server then refuses the subscription (``Unknown channel ID``) and that panel would stay empty.
The node watches the SDK's log for that refusal and advertises the channel anew (a new id; the
client subscribes again), at most `MAX_READVERTISE` times per topic, with a warning in its log.

It listens on loopback (127.0.0.1) unless the address names a host; an empty host (``:8765``)
is refused (one line, status 2) — to serve beyond this machine give ``0.0.0.0:PORT`` or the
address of one interface; a port in use ends it the same way. Clients may not publish (the
``clientPublish`` capability is not advertised) unless ``allow_publish`` is true: then a
client's channel with ``cdr`` encoding and an installed ``pkg/msg/Type`` schema name is
published on its topic.
"""

from collections import deque
import functools
import logging
import re
import sys
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray
import foxglove
from foxglove.websocket import ChannelView, Client, ClientChannel
import rclpy
from rclpy.clock import Clock, ClockType
from rclpy.node import Node

from bacal_core.recording import selection
from bacal_core.run import topics
from bacal_core.spec import ParameterSpec
from bacal_recording import foxglove_server
from bacal_recording.recorder_node import matching_qos, qos_to_dict
from bacal_ros import diagnostics, params, qos
from bacal_ros import main as ros_main
from bacal_ros.msgtypes import message_class

#: The node's parameters (read-only: set them at start).
PARAMETERS = (
    ParameterSpec('address', 'string',
                  f'{foxglove_server.DEFAULT_HOST}:{foxglove_server.DEFAULT_PORT}',
                  '[HOST:]PORT to listen on; without HOST: 127.0.0.1 (loopback only); PORT 0: '
                  'a free port'),
    ParameterSpec('allow_publish', 'bool', False, 'let clients publish (advertise the '
                  'clientPublish capability); false: the server accepts no client data'),
    ParameterSpec('topics', 'string_array', list(selection.DEFAULT_TOPICS), 'topic names '
                  'served, with every topic under them (absolute names)'),
    ParameterSpec('discovery_period_s', 'double', 0.5, 'how often the graph is searched for '
                  'new topics, s', 's', 0.05, 10.0),
    ParameterSpec('queue_depth', 'integer', 100, 'subscription queue depth per topic, '
                  'messages', 'messages', 1, 100000),
)
#: Wall period of applying client requests and broadcasting the server time, s.
SERVICE_PERIOD_S = 0.1
#: The SDK's log line for a refused subscription (logger ``foxglove.websocket.connected_client``).
UNKNOWN_CHANNEL = re.compile(r'^Client (\S+) attempted to subscribe to unknown channel: (\d+)$')
#: Fresh advertisements of one topic after refused subscriptions, at most.
MAX_READVERTISE = 20


class RefusedSubscriptions(logging.Handler):
    """Queue the SDK's refusals of a subscription; pass every other SDK record on unchanged.

    Runs on the SDK's threads: it only appends ``('refused', client address, channel id)`` to
    ``requests``. Other records go where they went without it (`logging.lastResort`: stderr).
    """

    def __init__(self, requests: deque) -> None:
        super().__init__()
        self.requests = requests

    def emit(self, record: logging.LogRecord) -> None:
        found = UNKNOWN_CHANNEL.match(record.getMessage())
        if found:
            self.requests.append(('refused', found.group(1), int(found.group(2))))
        elif logging.lastResort is not None and record.levelno >= logging.lastResort.level:
            logging.lastResort.handle(record)


class FoxgloveNode(Node):
    """Serve the bacal graph over the Foxglove WebSocket protocol."""

    def __init__(self) -> None:
        super().__init__('bacal_foxglove')
        settings = params.declare(self, PARAMETERS)
        self.prefixes = selection.check_topics(settings['topics'])
        self.depth = settings['queue_depth']
        self.allow_publish = settings['allow_publish']
        self.sinks = foxglove.Context()
        self.channels: dict[str, foxglove.Channel] = {}
        self.topic_of_channel: dict[int, str] = {}
        self.types: dict[str, str] = {}
        self.skipped: dict[str, str] = {}
        self.clients_of_topic: dict[str, set[int]] = {}
        self.subscriptions_by_topic: dict[str, Any] = {}
        self.client_publishers: dict[tuple[int, int], Any] = {}
        self.requests: deque[tuple[str, Any, Any]] = deque()
        self.readvertised: dict[str, int] = {}
        self.forwarded = 0
        self.client_messages = 0
        self.refusals = RefusedSubscriptions(self.requests)
        logging.getLogger('foxglove').addHandler(self.refusals)
        self.server = foxglove_server.start(settings['address'], self.sinks, self,
                                            self.allow_publish)
        host, _ = foxglove_server.parse_address(settings['address'])
        self.address = f'{host}:{self.server.port}'
        self.diag_pub = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, qos.DIAGNOSTICS)
        wall = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(settings['discovery_period_s'], self.discover, clock=wall)
        self.create_timer(SERVICE_PERIOD_S, self.service, clock=wall)
        self.create_timer(1.0, self.publish_diagnostics, clock=wall)
        self.get_logger().info(f'Foxglove WebSocket server on ws://{self.address} serving '
                               f'{", ".join(self.prefixes)}; client publishing '
                               f'{"allowed" if self.allow_publish else "refused"}')
        self.discover()

    # ------------------------------------------------------------------ graph → channels

    def discover(self) -> None:
        """Advertise a channel for every new wanted topic that has a publisher."""
        own = {(self.get_name(), self.get_namespace())}
        for name, types in self.get_topic_names_and_types():
            if (name in self.channels or name in self.skipped
                    or not selection.wanted(name, self.prefixes)):
                continue
            if len(types) != 1:
                self._skip(name, f'published with several types {types}; not served')
                continue
            if not any((p.node_name, p.node_namespace) not in own
                       for p in self.get_publishers_info_by_topic(name)):
                continue
            try:
                message_class(types[0])
                channel = foxglove_server.ros2_channel(name, types[0], self.sinks)
            except ValueError as exc:
                self._skip(name, str(exc))
                continue
            self.channels[name] = channel
            self.topic_of_channel[channel.id()] = name
            self.types[name] = types[0]
            self.get_logger().info(f'serving {name} ({types[0]})')

    def _skip(self, name: str, reason: str) -> None:
        self.skipped[name] = reason
        self.get_logger().warning(f'{name}: {reason}')

    # ------------------------------------------------------------------ server listener
    # Called on the server's thread: only queue the request; `service` acts on the node's.

    def on_subscribe(self, client: Client, channel: ChannelView) -> None:
        self.requests.append(('subscribe', client.id, channel.id))

    def on_unsubscribe(self, client: Client, channel: ChannelView) -> None:
        self.requests.append(('unsubscribe', client.id, channel.id))

    def on_client_advertise(self, client: Client, channel: ClientChannel) -> None:
        self.requests.append(('advertise', client.id, channel))

    def on_client_unadvertise(self, client: Client, client_channel_id: int) -> None:
        self.requests.append(('unadvertise', client.id, client_channel_id))

    def on_message_data(self, client: Client, client_channel_id: int, data: bytes) -> None:
        publisher = self.client_publishers.get((client.id, client_channel_id))
        if publisher is not None:
            publisher.publish(data)
            self.client_messages += 1

    # ------------------------------------------------------------------ node thread

    def service(self) -> None:
        """Apply the queued client requests; broadcast the node clock as the server time."""
        while self.requests:
            kind, client, item = self.requests.popleft()
            if kind == 'subscribe':
                self._client_subscribes(client, self.topic_of_channel.get(item))
            elif kind == 'unsubscribe':
                self._client_unsubscribes(client, self.topic_of_channel.get(item))
            elif kind == 'advertise':
                self._client_advertises(client, item)
            elif kind == 'refused':
                self._readvertise(client, item)
            else:
                publisher = self.client_publishers.pop((client, item), None)
                if publisher is not None:
                    self.destroy_publisher(publisher)
        now = self.get_clock().now().nanoseconds
        if now:
            self.server.broadcast_time(now)

    def _client_subscribes(self, client: int, topic: str | None) -> None:
        """Subscribe to ``topic`` for a client; anew for a latched topic, to deliver its latch."""
        if topic is None:
            return
        clients = self.clients_of_topic.setdefault(topic, set())
        clients.add(client)
        offered = [qos_to_dict(p.qos_profile) for p in self.get_publishers_info_by_topic(topic)
                   if p.node_name != self.get_name()]
        profile = matching_qos(offered, self.depth)
        current = self.subscriptions_by_topic.get(topic)
        if current is not None and profile.durability == qos.LATCHED.durability:
            self.destroy_subscription(current)
            current = None
        if current is None:
            self.subscriptions_by_topic[topic] = self.create_subscription(
                message_class(self.types[topic]), topic,
                functools.partial(self.forward, topic), profile, raw=True)

    def _readvertise(self, address: str, channel_id: int) -> None:
        """Advertise a served topic anew after the server refused a client's subscription."""
        topic = self.topic_of_channel.get(channel_id)
        if topic is None or self.channels[topic].id() != channel_id:
            return  # not a channel served now: the client's own mistake, or already replaced
        count = self.readvertised.get(topic, 0) + 1
        if count > MAX_READVERTISE:
            self.get_logger().error(
                f'{topic}: the server refused the subscription of {address} to channel '
                f'{channel_id} again; advertised {MAX_READVERTISE} times already, not again '
                f'(reconnect the client)')
            return
        self.readvertised[topic] = count
        self.channels[topic].close()
        channel = foxglove_server.ros2_channel(topic, self.types[topic], self.sinks)
        self.channels[topic] = channel
        self.topic_of_channel[channel.id()] = topic
        self.get_logger().warning(
            f'{topic}: {address} subscribed to channel {channel_id} before the server had '
            f'registered it; advertised anew as channel {channel.id()} ({count} of at most '
            f'{MAX_READVERTISE})')

    def _client_unsubscribes(self, client: int, topic: str | None) -> None:
        """Drop the subscription to ``topic`` when its last client has gone."""
        clients = self.clients_of_topic.get(topic or '', set())
        clients.discard(client)
        if not clients and topic in self.subscriptions_by_topic:
            self.destroy_subscription(self.subscriptions_by_topic.pop(topic))

    def _client_advertises(self, client: int, channel: ClientChannel) -> None:
        """Publish a client's channel on its topic (only with ``allow_publish``)."""
        if not self.allow_publish:
            return
        if channel.encoding != 'cdr':
            self.get_logger().warning(f'client channel {channel.topic}: encoding '
                                      f'{channel.encoding!r} is not cdr; not published')
            return
        try:
            cls = message_class(channel.schema_name)
        except ValueError as exc:
            self.get_logger().warning(f'client channel {channel.topic}: {exc}; not published')
            return
        self.client_publishers[(client, channel.id)] = self.create_publisher(
            cls, channel.topic, qos.EVENTS)
        self.get_logger().info(f'client {client} publishes {channel.topic} '
                               f'({channel.schema_name})')

    def forward(self, topic: str, data: bytes) -> None:
        """Forward one message's CDR bytes to the topic's channel, stamped with the node clock."""
        now = self.get_clock().now().nanoseconds
        self.channels[topic].log(data, log_time=now or None)
        self.forwarded += 1

    def publish_diagnostics(self) -> None:
        if not rclpy.ok():
            return
        level = diagnostics.WARN if self.skipped else diagnostics.OK
        message = f'{len(self.skipped)} topics not served' if self.skipped else 'serving'
        self.diag_pub.publish(diagnostics.array(self, diagnostics.status(
            'bacal_foxglove', level, message,
            {'address': f'ws://{self.address}', 'channels': len(self.channels),
             'subscribed_topics': len(self.subscriptions_by_topic),
             'messages_forwarded': self.forwarded, 'client_publish': self.allow_publish,
             'channels_readvertised': sum(self.readvertised.values()),
             'client_messages': self.client_messages},
            hardware_id=self.address)))

    def close(self) -> None:
        """Stop the server (clients see the connection close)."""
        self.server.stop()
        logging.getLogger('foxglove').removeHandler(self.refusals)


def main(args: list[str] | None = None) -> int:
    return ros_main.run_node('foxglove', FoxgloveNode, args,
                             errors=(ValueError, foxglove_server.ServeError),
                             close=FoxgloveNode.close)


if __name__ == '__main__':
    sys.exit(main())
