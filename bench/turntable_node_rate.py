"""Benchmark the poll rate the installed turntable_driver holds, against a pty responder.

Run: ``./bacal bench turntable_node_rate [--seconds S]``; it writes
bench/turntable_node_rate.md and .json (``benchlib``). Under ``use_sim_time`` the driver polls at
``poll_rate_hz`` per simulated second, i.e. ``speed × poll_rate_hz`` per wall second, so this
table says how far the virtual stand's speed can go before readings come slower than asked.
"""

import argparse
import os
from pathlib import Path
import select
import signal
import subprocess
import sys
import threading
import time
import tty

import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from sensor_msgs.msg import JointState

from bacal_turntable import scpi
from bacal_turntable.codec import Identity, Measurement, Status

sys.path.insert(0, str(Path(__file__).resolve().parent))
import benchlib  # noqa: E402, I100

NOTE = ('Under `use_sim_time` the driver polls `poll_rate_hz` per simulated second, so the wall '
        'rate is `speed × poll_rate_hz`: at the demo\N{RIGHT SINGLE QUOTATION MARK}s speed 40 '
        'the default 20 Hz asks for 800 polls per wall second, more than one Python executor '
        'holds here (the timer then fires as fast as it can; no reading is wrong, only fewer). '
        'A `poll_rate_hz` of 5 (200 /s wall at speed 40) keeps up and still gives 1000 readings '
        'per 200 s dwell. The upper rows are noisy by ±30 % between runs on this shared machine.')
IDENTITY = Identity('BENCH', 'responder', '0', '0')


def responder(master: int, stop: threading.Event) -> None:
    """Answer *IDN?, STAT? and MEAS? on the pty master."""
    splitter = scpi.LineSplitter(scpi.MAX_LINE)
    replies = {scpi.Request.IDENTIFY: scpi.format_identity(IDENTITY),
               scpi.Request.STATUS: scpi.format_status(Status()),
               scpi.Request.MEASURE: scpi.format_measurement(
                   Measurement(45.0, 0.0, Status()))}
    while not stop.is_set():
        readable, _, _ = select.select([master], [], [], 0.05)
        if readable:
            splitter.feed(os.read(master, 4096))
            while (line := splitter.pop()) is not None:
                os.write(master, replies[scpi.parse_command(line).request])


def achieved_rate(exe: str, rate_hz: float, seconds: float, domain: int) -> float:
    """Return readings per wall second received from a driver asked for ``rate_hz``."""
    master, slave = os.openpty()
    tty.setraw(slave)
    stop = threading.Event()
    thread = threading.Thread(target=responder, args=(master, stop), daemon=True)
    thread.start()
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain))
    driver = subprocess.Popen([exe, '--ros-args', '-p', f'port:={os.ttyname(slave)}',
                               '-p', 'autostart:=true', '-p', f'poll_rate_hz:={rate_hz!r}'],
                              env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                              start_new_session=True)
    context = Context()
    rclpy.init(context=context, domain_id=domain)
    node = rclpy.create_node('bench_turntable', context=context)
    stamps: list[float] = []
    node.create_subscription(JointState, '/bacal/turntable/angle',
                             lambda msg: stamps.append(time.monotonic()), 1000)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    try:
        deadline = time.monotonic() + 30.0
        while len(stamps) < 10 and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        start = len(stamps)
        t0 = time.monotonic()
        while time.monotonic() - t0 < seconds:
            executor.spin_once(timeout_sec=0.05)
        return (len(stamps) - start) / (time.monotonic() - t0)
    finally:
        os.killpg(driver.pid, signal.SIGINT)
        driver.wait(10)
        executor.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=context)
        stop.set()
        thread.join()
        os.close(master)
        os.close(slave)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--seconds', type=float, default=3.0)
    parser.add_argument('--domain', type=int, default=201,
                        help='ROS_DOMAIN_ID, outside the tests (1..100) and runs (101..199)')
    args = parser.parse_args()
    from ament_index_python.packages import get_package_prefix
    exe = os.path.join(get_package_prefix('bacal_turntable'), 'lib', 'bacal_turntable',
                       'turntable_driver')
    rates = {rate: achieved_rate(exe, rate, args.seconds, args.domain)
             for rate in (20.0, 100.0, 400.0, 800.0, 1000.0)}
    lines = [f'Wall clock, no sim time, {args.seconds:g} s per rate; responder on a pty in the '
             'bench process.', '', '| poll_rate_hz asked (wall) | readings received per s |',
             '|---|---|']
    lines += [f'| {rate:g} | {got:.0f} |' for rate, got in rates.items()]
    lines += ['', NOTE]
    benchlib.write_results('turntable_node_rate', {'seconds': args.seconds, 'received_per_s': {
        f'{rate:g}': got for rate, got in rates.items()}}, '\n'.join(lines),
        title='Poll rate the turntable driver node holds')


if __name__ == '__main__':
    main()
