"""The recorder stops last even when every process gets the stop signal at once (launch)."""

from pathlib import Path
import re
import signal
import sys

from ament_index_python.packages import get_package_share_directory
import pytest

from bacal_core.recording.reader import Bag
from bacal_core.run import topics

pytestmark = pytest.mark.ros

#: A driver that is slow to stop: publishing once the recorder listens, on for 1.5 s after
#: SIGINT, then it says how many it sent.
SLOW_DRIVER = f"""
import signal, sys, time
import rclpy
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import JointState
from bacal_ros import qos
stop = []
signal.signal(signal.SIGINT, lambda *a: stop.append(time.monotonic()))
rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
node = rclpy.create_node('turntable_driver')
pub = node.create_publisher(JointState, {topics.ANGLE!r}, qos.DATA)
while pub.get_subscription_count() == 0:
    rclpy.spin_once(node, timeout_sec=0.05)
time.sleep(0.5)
sent = 0
while not stop or time.monotonic() < stop[0] + 1.5:
    pub.publish(JointState(name=['table'], position=[float(sent)]))
    sent += 1
    print('sent', sent, flush=True)
    time.sleep(0.02)
node.destroy_node()
rclpy.shutdown()
print('stopped after', sent, flush=True)
"""


def test_recorder_records_until_the_data_publishers_left(processes, executable, wait_for,
                                                         tmp_path):
    out = tmp_path / 'rec'
    shipped = Path(get_package_share_directory('bacal_recording')) / 'config' / 'recorder.yaml'
    recorder = processes.start('recorder', [
        str(executable('bacal_recording', 'recorder')), '--ros-args', '--params-file',
        str(shipped), '-p', f'output_dir:={out}', '-p', 'discovery_period_s:=0.1'])
    driver = processes.start('driver', [sys.executable, '-c', SLOW_DRIVER])
    wait_for(lambda: f'recording {topics.ANGLE}' in processes.log('recorder')
             and 'sent 50' in processes.log('driver'), 30, what='recorder and driver')
    for proc in (recorder, driver):  # as launch and a terminal's Ctrl-C do: all at once
        proc.send_signal(signal.SIGINT)
    assert driver.wait(20) == 0 and recorder.wait(20) == 0
    sent = int(re.search(r'stopped after (\d+)', processes.log('driver')).group(1))
    assert 'until /turntable_driver left' in processes.log('recorder')
    assert 'still publishing' not in processes.log('recorder')
    recorded = Bag(out).topics[topics.ANGLE].message_count
    assert recorded >= sent - 3, f'{sent} sent after the stop request, {recorded} recorded'


def test_recorder_gives_up_after_stop_grace_s(processes, executable, wait_for, tmp_path):
    out = tmp_path / 'rec'
    recorder = processes.start('recorder', [
        str(executable('bacal_recording', 'recorder')), '--ros-args', '-p', f'output_dir:={out}',
        '-p', 'discovery_period_s:=0.1', '-p', 'stop_grace_s:=0.5'])
    driver = processes.start('driver', [sys.executable, '-c', SLOW_DRIVER])
    wait_for(lambda: f'recording {topics.ANGLE}' in processes.log('recorder')
             and 'sent 20' in processes.log('driver'), 30, what='recorder and driver')
    recorder.send_signal(signal.SIGINT)
    assert recorder.wait(10) == 0
    assert 'stop_grace_s (0.5 s) passed with /turntable_driver still publishing' in (
        processes.log('recorder'))
    assert (out / 'metadata.yaml').is_file()
    driver.send_signal(signal.SIGINT)
    driver.wait(10)
