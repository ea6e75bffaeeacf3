"""Benchmark of bacal_core.recording: can a replay read a long run quickly enough.

    ./bacal bench bag_io [--hours 1]

Writes a synthetic recording the size of a run (table readings at 10 Hz, accelerometer windows
at 1 Hz, diagnostics at 1 Hz, the recorder's 1 s flush), then times: writing, reading raw
messages, reading decoded messages, reading the same file cut in the middle, no summary (the
recovery path of a killed recorder) and the rosbags reader on the same directory for
comparison. Writes bench/bag_io.md and bench/bag_io.json (``benchlib``).
"""

import argparse
import math
from pathlib import Path
import sys
import tempfile
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.serialization import serialize_message
from rosbags.rosbag2 import Reader as RosbagsReader
from rosbags.typesys import get_typestore, Stores
from sensor_msgs.msg import Imu, JointState

from bacal_core.recording.metadata import INFINITE_DURATION
from bacal_core.recording.reader import Bag
from bacal_core.recording.writer import BagWriter

sys.path.insert(0, str(Path(__file__).resolve().parent))
import benchlib  # noqa: E402, I100

VOLATILE = {'history': 'keep_last', 'depth': 10, 'reliability': 'reliable',
            'durability': 'volatile', 'deadline': INFINITE_DURATION,
            'lifespan': INFINITE_DURATION, 'liveliness': 'automatic',
            'liveliness_lease_duration': INFINITE_DURATION,
            'avoid_ros_namespace_conventions': False}


NOTE = ('Goal: a replay reads a whole run in seconds. `Bag.messages` decodes with rosbags; raw '
        'reads (what `play` uses) skip the decoding. Timings vary by about 2x between runs on '
        'this shared 2-core machine.')


def write(directory: Path, seconds: int) -> int:
    angle = JointState(name=['turntable'], position=[0.1], velocity=[0.0], effort=[0.0])
    window = Imu()
    window.linear_acceleration.z = 9.80665
    window.linear_acceleration_covariance = [1e-10] * 9
    diag = DiagnosticArray(status=[DiagnosticStatus(name='accel', message='ok', values=[
        KeyValue(key='frames', value='100')])])
    blobs = {'/bacal/turntable/angle': serialize_message(angle),
             '/bacal/accel/specific_force': serialize_message(window),
             '/diagnostics': serialize_message(diag)}
    writer = BagWriter(directory)
    writer.add_topic('/bacal/turntable/angle', 'sensor_msgs/msg/JointState', [VOLATILE])
    writer.add_topic('/bacal/accel/specific_force', 'sensor_msgs/msg/Imu', [VOLATILE])
    writer.add_topic('/diagnostics', 'diagnostic_msgs/msg/DiagnosticArray', [VOLATILE])
    t0 = 1_700_000_000 * 1_000_000_000
    for s in range(seconds):
        for k in range(10):
            writer.write('/bacal/turntable/angle', t0 + s * 10**9 + k * 10**8,
                         blobs['/bacal/turntable/angle'])
        writer.write('/bacal/accel/specific_force', t0 + s * 10**9, blobs[
            '/bacal/accel/specific_force'])
        writer.write('/diagnostics', t0 + s * 10**9, blobs['/diagnostics'])
        writer.flush()
    writer.close()
    return writer.message_count


def timed(fn) -> tuple[float, int]:
    start = time.perf_counter()
    n = fn()
    return time.perf_counter() - start, n


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument('--hours', type=float, default=1.0)
    args = parser.parse_args()
    seconds = int(math.ceil(args.hours * 3600))
    typestore = get_typestore(Stores.ROS2_JAZZY)
    with tempfile.TemporaryDirectory() as tmp:
        directory = Path(tmp) / 'run'
        rows = []
        dt, n = timed(lambda: write(directory, seconds))
        rows.append(('write (BagWriter, 1 chunk per second)', dt, n))
        mcap = directory / 'run_0.mcap'
        size = mcap.stat().st_size
        rows.append(('read raw (Bag.raw_messages)', *timed(
            lambda: sum(1 for _ in Bag(directory).raw_messages()))))
        rows.append(('read decoded (Bag.messages)', *timed(
            lambda: sum(1 for _ in Bag(directory).messages()))))
        cut = Path(tmp) / 'cut.mcap'
        cut.write_bytes(mcap.read_bytes()[:size // 2])
        rows.append(('read decoded, file cut at half its size', *timed(
            lambda: sum(1 for _ in Bag(cut).messages()))))

        def rosbags_read() -> int:
            with RosbagsReader(directory) as reader:
                return sum(1 for c, _, raw in reader.messages()
                           if typestore.deserialize_cdr(raw, c.msgtype) is not None)
        rows.append(('rosbags Reader + deserialize_cdr (reference)', *timed(rosbags_read)))
    lines = [f'Recording of {args.hours:g} h: {n} messages, file {size / 1e6:.1f} MB.', '',
             '| step | messages | seconds | messages/s |', '|---|---:|---:|---:|']
    lines += [f'| {name} | {count} | {dt:.2f} | {count / dt:,.0f} |' for name, dt, count in rows]
    lines += ['', NOTE]
    figures = {'hours': args.hours, 'messages': n, 'file_mb': round(size / 1e6, 2),
               'steps': [{'step': name, 'messages': count, 'seconds': dt}
                         for name, dt, count in rows]}
    benchlib.write_results('bag_io', figures, '\n'.join(lines),
                           title='bag_io: recording write/read throughput')


if __name__ == '__main__':
    main()
