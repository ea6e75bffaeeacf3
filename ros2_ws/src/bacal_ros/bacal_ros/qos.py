"""QoS profiles of the bacal topics (docs/DESIGN.md §5), defined once for every node."""

from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

#: Latched state (face, status, result, next angle, face request): late joiners get the last.
LATCHED = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL,
                     reliability=ReliabilityPolicy.RELIABLE)
#: Latched history (run inputs, dwell records): a late joiner or a restarted node (the
#: recorder) gets every message.
HISTORY = QoSProfile(depth=1000, durability=DurabilityPolicy.TRANSIENT_LOCAL,
                     reliability=ReliabilityPolicy.RELIABLE)
#: Data (angle readings; the subscriptions of both data topics): reliable and deep, because a
#: message the estimator lost but the recorder kept would make a replay decide on other data.
DATA = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
#: Event streams (specific-force windows): reliable, a hundred deep.
EVENTS = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
#: Commands (table target): reliable, only the newest matters.
COMMAND = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE)
#: Views (the stand drawing) listening to the data topics: best effort, a few deep; a reading
#: they miss only delays a picture and costs the reliable publisher nothing.
VIEW = QoSProfile(depth=5, reliability=ReliabilityPolicy.BEST_EFFORT)
#: /diagnostics, as diagnostic_aggregator expects it.
DIAGNOSTICS = QoSProfile(depth=10)
