"""Cross-process ROS 2 checks: installed executables talk over Fast DDS on localhost."""

import pytest
from sensor_msgs.msg import Imu
import yaml

from bacal_bringup.echo import to_plain

pytestmark = pytest.mark.ros


def test_face_reaches_a_subscriber_in_another_process(processes, executable, wait_for):
    echo = processes.start('echo', [str(executable('bacal_bringup', 'echo')),
                                    '/bacal/run/face', '--once', '--timeout', '30'])
    result = processes.run('set_face', [str(executable('bacal_bringup', 'set_face')), '2',
                                        '--wait', '30'], timeout=60)
    assert result.returncode == 0, result.stderr
    assert 'delivered to 1 subscriber' in result.stdout
    echo.wait(30)
    assert echo.returncode == 0, processes.log('echo')
    assert yaml.safe_load(processes.log('echo').split('---')[0]) == {'data': 2}


def test_set_face_without_subscriber_fails_with_a_clear_line(processes, executable):
    result = processes.run('set_face', [str(executable('bacal_bringup', 'set_face')), '1',
                                        '--wait', '1'])
    assert result.returncode == 1
    assert 'no subscriber on /bacal/run/face within 1 s' in result.stderr
    assert 'Traceback' not in result.stderr


def test_set_face_rejects_an_unknown_face(processes, executable):
    result = processes.run('set_face', [str(executable('bacal_bringup', 'set_face')), '3'])
    assert result.returncode == 2
    assert 'invalid choice: 3' in result.stderr


def test_echo_prints_fixed_size_float_arrays_as_plain_yaml():
    msg = Imu()
    msg.linear_acceleration_covariance[0] = 2.5
    plain = to_plain(msg)
    assert type(plain['linear_acceleration_covariance'][0]) is float
    assert yaml.safe_load(yaml.safe_dump(plain))['linear_acceleration_covariance'][:2] == [2.5, 0]
