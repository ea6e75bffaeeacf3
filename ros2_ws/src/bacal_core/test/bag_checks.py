"""Recording helpers shared by the bag, recorder and system recording tests.

Imported by path (``sys.path``), as ``run_streams`` is: the package tests and ``tests/`` both
use it, and pytest's importlib mode puts no test directory on the path by itself.
"""

from pathlib import Path

from mcap.reader import make_reader
from rosbags.rosbag2 import Reader as RosbagsReader
from rosbags.typesys import get_typestore, Stores

from bacal_core.recording import bag

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
#: Offered QoS of a latched topic (face, result) in the rosbag2 metadata form.
LATCHED = {'history': 'keep_last', 'depth': 1, 'reliability': 'reliable',
           'durability': 'transient_local', 'deadline': bag.INFINITE_DURATION,
           'lifespan': bag.INFINITE_DURATION, 'liveliness': 'automatic',
           'liveliness_lease_duration': bag.INFINITE_DURATION,
           'avoid_ros_namespace_conventions': False}
#: Offered QoS of a data topic (angles, windows, diagnostics), depth 10.
VOLATILE = dict(LATCHED, depth=10, durability='volatile')


def check_with_outside_readers(directory: Path) -> dict[str, int]:
    """Decode every message with rosbags and read every one with MCAP CRC validation.

    Returns the message count per topic; fails when the two readers count differently.
    """
    counts: dict[str, int] = {}
    with RosbagsReader(directory) as reader:
        for connection, _, raw in reader.messages():
            TYPESTORE.deserialize_cdr(raw, connection.msgtype)
            counts[connection.topic] = counts.get(connection.topic, 0) + 1
    n = 0
    for path in directory.glob('*.mcap'):
        with open(path, 'rb') as f:
            n += sum(1 for _ in make_reader(f, validate_crcs=True).iter_messages())
    assert n == sum(counts.values())
    return counts
