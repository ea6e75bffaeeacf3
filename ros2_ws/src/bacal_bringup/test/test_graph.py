"""Tests of the graph commands shared by demo, run and the launch files (no ROS)."""

from pathlib import Path

from bacal_bringup.graph import ros_value, stand_graph, STOP_LAST


def lookup(package: str, executable: str) -> Path:
    return Path('/opt') / package / executable


def test_recorder_is_started_first_and_stopped_last():
    nodes = stand_graph(Path('/s.yaml'), Path('/run'), '/dev/ttyA', '/dev/ttyB', True)
    assert [n.name for n in nodes] == ['recorder', 'turntable', 'accel', 'estimator']
    assert [n.stop_rank for n in nodes] == [STOP_LAST, 0, 0, 0]


def test_command_lines_are_those_ros2_run_would_get():
    nodes = {n.name: n for n in stand_graph(Path('/s.yaml'), Path('/run'), '/dev/ttyA', None,
                                            False, {'drive_table': True},
                                            {'turntable': Path('/share/turntable.yaml')})}
    assert nodes['turntable'].argv(lookup) == [
        '/opt/bacal_turntable/turntable_driver', '--ros-args',
        '--params-file', '/share/turntable.yaml', '--params-file', '/s.yaml',
        '-p', 'use_sim_time:=false', '-p', 'port:=/dev/ttyA', '-p', 'autostart:=false']
    assert 'port:=' not in ' '.join(nodes['accel'].argv(lookup))
    estimator = nodes['estimator'].argv(lookup)
    assert 'output_dir:=/run' in estimator and 'drive_table:=true' in estimator
    assert 'output_dir:=/run/recording' in nodes['recorder'].argv(lookup)


def test_parameter_values_use_yaml_syntax():
    assert ros_value([0.1, -0.2]) == '[0.1, -0.2]'
    assert ros_value('socket://host:5000') == "'socket://host:5000'"
    assert ros_value(3) == '3'
