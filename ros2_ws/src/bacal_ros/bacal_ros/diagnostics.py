"""`/diagnostics` messages of the bacal nodes, built one way."""

from typing import Mapping

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.node import Node

OK = DiagnosticStatus.OK
WARN = DiagnosticStatus.WARN
ERROR = DiagnosticStatus.ERROR
STALE = DiagnosticStatus.STALE


def status(name: str, level: bytes, message: str, values: Mapping[str, object],
           hardware_id: str = '') -> DiagnosticStatus:
    """Return one status; every value is shown as text (booleans as ``true``/``false``)."""
    pairs = [KeyValue(key=str(k), value=str(v).lower() if isinstance(v, bool) else str(v))
             for k, v in values.items()]
    return DiagnosticStatus(level=level, name=name, message=message, hardware_id=hardware_id,
                            values=pairs)


def array(node: Node, *statuses: DiagnosticStatus) -> DiagnosticArray:
    """Return a `DiagnosticArray` of ``statuses`` stamped with the node clock."""
    msg = DiagnosticArray(status=list(statuses))
    msg.header.stamp = node.get_clock().now().to_msg()
    return msg
