"""Replay wall time against the MCAP read of the same long recording (the I/O floor), with RSS.

    ./bacal bench replay_speed [--hours 8] [--recording DIR] [--keep DIR] [--repeat 3]

Writes (or reuses, ``--recording``) a synthetic recording of a two-face thesis-plan run as the
recorder writes it: one chunk per second; the table at 20 Hz (``poll_rate_hz``), accelerometer
windows at 1 Hz, every accelerometer frame on ``/bacal/accel/raw`` at 100 Hz
(``sample_rate_hz``, ``publish_raw``), ``/diagnostics`` at 1 Hz, the face on
``/bacal/run/face`` and the stand parameters in the metadata. Dwells are stretched so the run
lasts ``--hours``. Then, each as a subprocess (the page cache warm, best of ``--repeat``):

- ``./bacal replay REC --output CAL``, start-up and the front door included;
- ``./bacal replay --help``: the start-up alone;
- the I/O floor: every message read with the ``mcap`` reader, no decoding;
- the ``rosbags`` reader with ``deserialize_cdr`` of every message, a second reference.

Reported: wall time, peak RSS of each, and the ratio replay / floor (goal ≤ 2).
"""

import argparse
import math
import os
from pathlib import Path
import resource
import shutil
import struct
import subprocess
import sys
import tempfile
import time

import numpy as np
import yaml

sys.path.insert(0, str(Path(__file__).resolve().parent))
import benchlib  # noqa: E402, I100

REPO = Path(__file__).resolve().parents[1]
NS = 1_000_000_000
ANGLE_HZ, RAW_HZ = 20, 100
#: Stand parameters stored in the recording (the estimator's defaults otherwise).
STAND = {'delta_arcsec': 25.0, 'g_local_mps2': 9.8192, 'level_arcsec': [0.0, 0.0],
         'settle_s': 60.0}
REMOUNT_S = 900.0
HOLD_MARGIN_S = 20.0

FLOOR = """
import sys
from mcap.reader import make_reader
n = 0
for path in sys.argv[1:]:
    with open(path, 'rb') as f:
        for _ in make_reader(f).iter_messages():
            n += 1
print(n)
"""
ROSBAGS = """
import sys
from rosbags.rosbag2 import Reader
from rosbags.typesys import get_typestore, Stores
store = get_typestore(Stores.ROS2_JAZZY)
n = 0
with Reader(sys.argv[1]) as reader:
    for c, _, raw in reader.messages():
        store.deserialize_cdr(raw, c.msgtype)
        n += 1
print(n)
"""
#: Runs a command and prints its exit status and the peak RSS (kB) of it and its children.
MEASURE = """
import resource, subprocess, sys
code = subprocess.run(sys.argv[1:], stdout=subprocess.DEVNULL).returncode
print(code, resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss)
"""


class Template:
    """A CDR message serialized once, whose stamp and float64 fields are patched in place."""

    def __init__(self, msg, doubles: dict[str, float]) -> None:
        from rclpy.serialization import serialize_message
        self.blob = bytes(serialize_message(msg))
        self.offsets = {}
        for name, marker in doubles.items():
            at = self.blob.find(struct.pack('<d', marker))
            assert at > 0 and self.blob.count(struct.pack('<d', marker)) == 1, name
            self.offsets[name] = at
        self.stamp = 4  # after the encapsulation header: header.stamp sec, nanosec

    def make(self, stamp_ns: int, **values: float) -> bytes:
        out = bytearray(self.blob)
        struct.pack_into('<iI', out, self.stamp, *divmod(stamp_ns, NS))
        for name, value in values.items():
            struct.pack_into('<d', out, self.offsets[name], value)
        return bytes(out)


def templates() -> dict[str, Template]:
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    from geometry_msgs.msg import Vector3Stamped
    from sensor_msgs.msg import Imu, JointState
    markers = {k: 1000.0 + i + 0.125 for i, k in enumerate(
        ('x', 'y', 'z', 'phi', 'vel', 'cxx', 'cyy', 'czz'))}
    angle = JointState(name=['turntable'], position=[markers['phi']],
                       velocity=[markers['vel']], effort=[0.0])
    angle.header.frame_id = 'turntable'
    window = Imu()
    window.header.frame_id = 'accel'
    window.linear_acceleration.x = markers['x']
    window.linear_acceleration.y = markers['y']
    window.linear_acceleration.z = markers['z']
    cov = [0.0] * 9
    cov[0], cov[4], cov[8] = markers['cxx'], markers['cyy'], markers['czz']
    window.linear_acceleration_covariance = cov
    raw = Vector3Stamped()
    raw.header.frame_id = 'accel'
    raw.vector.x, raw.vector.y, raw.vector.z = markers['x'], markers['y'], markers['z']
    diag = DiagnosticArray(status=[DiagnosticStatus(name='accel_driver: accel', message='ok',
                                                    values=[KeyValue(key='frames_ok',
                                                                     value='100')])])
    return {'angle': Template(angle, {k: markers[k] for k in ('phi', 'vel')}),
            'accel': Template(window, {k: markers[k] for k in ('x', 'y', 'z', 'cxx', 'cyy',
                                                               'czz')}),
            'raw': Template(raw, {k: markers[k] for k in ('x', 'y', 'z')}),
            'diag': Template(diag, {})}


def write_recording(directory: Path, hours: float, seed: int = 7) -> dict:
    """Write the synthetic run (module docstring); return its plan and message counts."""
    from bacal_core.model import predict, Stand
    from bacal_core.recording.writer import BagWriter
    from bacal_core.run import topics
    from bacal_core.run.plan import Plan
    from bacal_core.units import G0
    from std_msgs.msg import UInt8
    from rclpy.serialization import serialize_message
    sys.path.insert(0, str(REPO / 'ros2_ws' / 'src' / 'bacal_core' / 'test'))
    from run_streams import TRUTH

    plan = Plan.build('thesis')
    n = len(plan.positions)
    dwell_s = math.floor((hours * 3600 - REMOUNT_S - n * (STAND['settle_s'] + HOLD_MARGIN_S + 5))
                         / n)
    stand_values = {**STAND, 'dwell_s': float(dwell_s)}
    stand = Stand.from_report(gamma_deg=45.0, delta_arcsec=STAND['delta_arcsec'],
                              level_arcsec=(0.0, 0.0), g_local_mps2=STAND['g_local_mps2'])
    text = yaml.safe_dump({'bacal_estimator': {'ros__parameters': stand_values}})
    rng = np.random.default_rng(seed)
    tpl = templates()
    writer = BagWriter(directory, custom_data={'stand_parameters': text})
    for name in (topics.ANGLE, topics.SPECIFIC_FORCE, topics.ACCEL_RAW, topics.FACE,
                 topics.DIAGNOSTICS):
        from bacal_core.recording.selection import KNOWN_TOPICS
        writer.add_topic(name, KNOWN_TOPICS[name][0])
    # segments: (duration s, face or None (re-mount), phi start, phi end)
    segments = []
    phi = 0.0
    face_now = 1
    for pos in plan.positions:
        if pos.face != face_now:
            segments.append((REMOUNT_S, None, phi, phi))
            face_now = pos.face
        move = max(1.0, abs(pos.phi - phi) / math.radians(10.0))
        segments.append((move, face_now, phi, pos.phi))
        segments.append((STAND['settle_s'] + dwell_s + HOLD_MARGIN_S, face_now, pos.phi,
                         pos.phi))
        phi = pos.phi
    t0 = 1_700_000_000 * NS
    sigma_window, sigma_raw = 1e-5, 1e-4
    t = 0.0
    face_set = None
    for duration, face, start, end in segments:
        if face != face_set:
            writer.write(topics.FACE, t0 + int(t * NS), serialize_message(
                UInt8(data=face or 0)))
            face_set = face
        seconds = int(round(duration))
        y_face = predict(np.array([end]), face or 1, TRUTH, stand)[0] * G0
        for s in range(seconds):
            base = t0 + int((t + s) * NS)
            items = []
            for k in range(ANGLE_HZ):
                frac = (s + k / ANGLE_HZ) / duration
                p = start + min(frac, 1.0) * (end - start)
                v = 0.0 if start == end else (end - start) / duration
                items.append((base + k * NS // ANGLE_HZ, topics.ANGLE, tpl['angle'].make(
                    base + k * NS // ANGLE_HZ - 1_000_000, phi=p + rng.normal(0, 1e-6),
                    vel=v)))
            raw = y_face + rng.normal(0.0, sigma_raw, (RAW_HZ, 3))
            for k in range(RAW_HZ):
                stamp = base + k * NS // RAW_HZ
                items.append((stamp + 1_000_000, topics.ACCEL_RAW, tpl['raw'].make(
                    stamp, x=raw[k, 0], y=raw[k, 1], z=raw[k, 2])))
            if face is not None:
                y = y_face + rng.normal(0.0, sigma_window, 3)
                items.append((base + 1_000_000, topics.SPECIFIC_FORCE, tpl['accel'].make(
                    base, x=y[0], y=y[1], z=y[2], cxx=sigma_window ** 2,
                    cyy=sigma_window ** 2, czz=sigma_window ** 2)))
            items.append((base + 2_000_000, topics.DIAGNOSTICS, tpl['diag'].make(base)))
            items.sort(key=lambda e: e[0])
            for log_time, topic, data in items:
                writer.write(topic, log_time, data)
            writer.flush()
        t += seconds
    writer.close()
    return {'positions': n, 'dwell_s': dwell_s, 'hours': t / 3600,
            'messages': writer.message_count,
            'by_topic': {k: v.message_count for k, v in writer.topics.items()}}


def measure(command: list[str], repeat: int) -> dict:
    """Run ``command`` ``repeat`` times; return the best wall time [s] and its peak RSS [MB]."""
    best = None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = subprocess.run([sys.executable, '-c', MEASURE, *command], capture_output=True,
                             text=True, check=True).stdout.split()
        wall = time.perf_counter() - t0
        if out[0] != '0':
            raise SystemExit(f'replay_speed: {command} exited with {out[0]}')
        if best is None or wall < best['wall_s']:
            best = {'wall_s': wall, 'rss_mb': int(out[1]) / 1024}
    assert best is not None
    return best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--hours', type=float, default=8.0)
    parser.add_argument('--recording', type=Path, help='reuse a recording written before')
    parser.add_argument('--keep', type=Path, help='write the recording here and keep it')
    parser.add_argument('--repeat', type=int, default=3)
    args = parser.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix='bacal-replay-speed-'))
    try:
        made = None
        rec = args.recording
        if rec is None:
            rec = args.keep or tmp / 'recording'
            t0 = time.perf_counter()
            made = write_recording(rec, args.hours)
            made['write_s'] = time.perf_counter() - t0
        files = sorted(str(p) for p in rec.glob('*.mcap'))
        size_mb = sum(os.path.getsize(f) for f in files) / 1e6
        bacal = str(REPO / 'bacal')
        subprocess.run([bacal, 'replay', '--help'], capture_output=True, check=True)  # warm
        rows = {
            'replay': measure([bacal, 'replay', str(rec), '--output', str(tmp / 'cal.yaml')],
                              args.repeat),
            'startup': measure([bacal, 'replay', '--help'], args.repeat),
            'floor': measure([sys.executable, '-c', FLOOR, *files], args.repeat),
            'rosbags': measure([sys.executable, '-c', ROSBAGS, str(rec)], args.repeat),
            'python': measure([sys.executable, '-c', 'pass'], args.repeat),
        }
        messages = int(subprocess.run([sys.executable, '-c', FLOOR, *files],
                                      capture_output=True, text=True,
                                      check=True).stdout)
    finally:
        shutil.rmtree(tmp)
    floor_read = rows['floor']['wall_s'] - rows['python']['wall_s']
    ratio = rows['replay']['wall_s'] / floor_read
    ratio_wall = rows['replay']['wall_s'] / rows['floor']['wall_s']
    figures = {'hours': args.hours, 'recording': str(args.recording or 'synthetic'),
               'messages': messages, 'file_mb': round(size_mb, 1), 'made': made,
               'runs': rows, 'floor_read_s': floor_read, 'ratio_replay_to_floor': ratio,
               'ratio_replay_to_floor_process': ratio_wall, 'goal_ratio': 2.0,
               'max_rss_kb_self': resource.getrusage(resource.RUSAGE_SELF).ru_maxrss}
    label = {'replay': '`./bacal replay REC --output CAL` (start-up included)',
             'startup': '`./bacal replay --help` (start-up alone)',
             'floor': 'I/O floor: `mcap` reader, every message, no decoding (python process)',
             'rosbags': '`rosbags` Reader + `deserialize_cdr` of every message (python process)',
             'python': '`python -c pass` (interpreter start-up)'}
    lines = [f'Recording: {args.hours:g} h, {messages:,} messages, {size_mb:.0f} MB '
             '(synthetic, one chunk per second; table 20 Hz, windows 1 Hz, '
             '`/bacal/accel/raw` 100 Hz, diagnostics 1 Hz).', '',
             '| command | wall s | peak RSS MB |', '|---|---:|---:|']
    lines += [f'| {label[k]} | {r["wall_s"]:.2f} | {r["rss_mb"]:.0f} |' for k, r in rows.items()]
    lines += ['', f'Replay / I/O floor: **{ratio:.2f}×** (floor = the mcap read without the '
              f'interpreter start-up, {floor_read:.2f} s; against the whole floor process '
              f'{ratio_wall:.2f}×). Goal ≤ 2×, start-up included. Best of {args.repeat} runs '
              'each, page cache warm; the machine is a shared 2-core VM, load average '
              f'{os.getloadavg()[0]:.1f} at the end.', '',
              'The replay can be below the floor: its reader (`bacal_core.recording.recovery`) '
              'decompresses every chunk but builds a message only for the topics asked for '
              '(table angle and windows), where the `mcap` reader builds a Python object for '
              'every record, the raw samples included.']
    benchlib.write_results('replay_speed', figures, '\n'.join(lines),
                           title='Replay speed against the I/O floor')


if __name__ == '__main__':
    main()
