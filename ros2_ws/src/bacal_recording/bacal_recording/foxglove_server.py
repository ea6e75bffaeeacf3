"""The Foxglove WebSocket server of the live view: its address rule, its start, its channels.

Shared by ``bacal_bringup``'s ``foxglove`` node (the live graph) and ``play --foxglove`` (a
recording, served in-process as it is played). The server (``foxglove-sdk``) listens on loopback
(127.0.0.1) unless the address names a host; an empty host (``:8765``, ``*:8765``) is refused
rather than taken for every interface. It offers ``clientPublish`` only when asked. Each channel
carries a ROS 2 type as foxglove_bridge and rosbag2 give it: ``schemaEncoding: ros2msg``, the full
concatenated ``.msg`` text (``bacal_core.recording.schema``), ``encoding: cdr``.
"""

import argparse
from typing import Any

import foxglove
from foxglove.websocket import Capability, WebSocketServer

from bacal_core.recording.schema import message_definition

DEFAULT_HOST = '127.0.0.1'
DEFAULT_PORT = 8765


class ServeError(RuntimeError):
    """The server cannot start on the address (port in use, unknown host); says which."""


def parse_address(text: str) -> tuple[str, int]:
    """
    Return ``(host, port)`` of ``[HOST:]PORT``; without HOST the loopback address.

    ``[::1]:8765`` names an IPv6 host. Raises ValueError, with what is wrong and what to write,
    for a port that is not 0…65535 and for an empty or wildcard host (``:8765``, ``*:8765``):
    listening beyond loopback needs the host written out.
    """
    text = text.strip()
    host, sep, port_text = text.rpartition(':')
    if not sep:
        host = DEFAULT_HOST
    elif host.startswith('[') and host.endswith(']'):
        host = host[1:-1]
    elif ':' in host:
        raise ValueError(f'{text!r}: write an IPv6 host in brackets, [HOST]:PORT')
    try:
        port = int(port_text)
    except ValueError:
        raise ValueError(f'{text!r} is not [HOST:]PORT (PORT a number)') from None
    if not 0 <= port <= 65535:
        raise ValueError(f'{text!r}: port {port} is not 0…65535')
    if host in ('', '*'):
        raise ValueError(f'{text!r}: refusing to listen beyond loopback without an explicit '
                         f'host; write 0.0.0.0:{port} (every interface) or the address of one '
                         f'interface, or {port} alone for loopback')
    return host, port


def add_option(parser: argparse.ArgumentParser, what: str = 'the run') -> None:
    """Add ``--foxglove [[HOST:]PORT]`` (the checked ``host:port``; None when absent)."""
    def address(text: str) -> str:
        try:
            host, port = parse_address(text)
        except ValueError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None
        return f'[{host}]:{port}' if ':' in host else f'{host}:{port}'

    parser.add_argument('--foxglove', nargs='?', const=f'{DEFAULT_HOST}:{DEFAULT_PORT}',
                        default=None, type=address, metavar='[HOST:]PORT',
                        help=f'serve {what} live to the Foxglove app on a WebSocket (default '
                             f'{DEFAULT_HOST}:{DEFAULT_PORT}; without HOST loopback only)')


def start(address: str, context: foxglove.Context, listener: Any = None,
          allow_publish: bool = False) -> WebSocketServer:
    """
    Start the server on ``address`` (``[HOST:]PORT``, checked by `parse_address`).

    Parameters
    ----------
    address : str
        Where to listen; PORT 0: a free port (``server.port``).
    context : foxglove.Context
        The channels it serves; keep a reference for as long as it serves (a collected context
        closes its channels).
    listener : object, optional
        ``foxglove.websocket.ServerListener`` (subscriptions, client channels).
    allow_publish : bool
        Offer ``clientPublish`` (``cdr``); otherwise the server accepts no client data.

    Raises
    ------
    ValueError
        For a refused address.
    ServeError
        When the server cannot listen there.
    """
    host, port = parse_address(address)
    capabilities = [Capability.Time] + ([Capability.ClientPublish] if allow_publish else [])
    try:
        return foxglove.start_server(name='bacal', host=host, port=port,
                                     capabilities=capabilities, server_listener=listener,
                                     supported_encodings=['cdr'] if allow_publish else None,
                                     context=context)
    except RuntimeError as exc:  # the SDK's FoxgloveError
        raise ServeError(f'cannot serve Foxglove on {address}: {exc}') from None


def ros2_channel(topic: str, type_name: str, context: foxglove.Context) -> foxglove.Channel:
    """Return the channel of a ROS 2 topic: its ``ros2msg`` schema, ``cdr`` messages.

    Raises ValueError when the type is not installed.
    """
    schema = foxglove.Schema(name=type_name, encoding='ros2msg',
                             data=message_definition(type_name).encode())
    return foxglove.Channel(topic, schema=schema, message_encoding='cdr', context=context)
