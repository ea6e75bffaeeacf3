"""Tests of the graph commands shared by demo, run and the launch files (one runs rclpy)."""

from pathlib import Path
import subprocess
import sys

import pytest

from bacal_accel.accel_node import PARAMETERS as ACCEL_PARAMETERS
from bacal_bringup.graph import (activator, DATA_LISTENERS, demo_graph, DRIVER_NODES,
                                 MAX_RESTARTS, NodeCommand, ros_value, stand_graph, STOP_LAST,
                                 virtual_stand, VirtualStandFiles)
from bacal_core.recording.writer import DISK_FULL_EXIT
from bacal_core.run.config import SPECS


def lookup(package: str, executable: str) -> Path:
    return Path('/opt') / package / executable


def test_recorder_is_started_first_and_stopped_last():
    nodes = stand_graph(Path('/s.yaml'), Path('/run'), '/dev/ttyA', '/dev/ttyB', True)
    assert [n.name for n in nodes] == ['recorder', 'face', 'turntable', 'accel', 'estimator',
                                       'stand_view']
    assert [n.stop_rank for n in nodes] == [STOP_LAST, 0, 0, 0, 0, 0]


def test_command_lines_are_those_ros2_run_would_get():
    nodes = {n.name: n for n in stand_graph(Path('/s.yaml'), Path('/run'), '/dev/ttyA', None,
                                            False, {'drive_table': True},
                                            {'turntable': Path('/share/turntable.yaml')})}
    assert nodes['turntable'].argv(lookup) == [
        '/opt/bacal_turntable/turntable_driver', '--ros-args',
        '--params-file', '/share/turntable.yaml', '--params-file', '/s.yaml',
        '-p', 'turntable_driver:use_sim_time:=false', '-p', 'turntable_driver:port:=/dev/ttyA',
        '-p', 'turntable_driver:autostart:=false']
    assert 'port:=' not in ' '.join(nodes['accel'].argv(lookup))
    estimator = nodes['estimator'].argv(lookup)
    assert 'bacal_estimator:output_dir:=/run' in estimator
    assert 'bacal_estimator:drive_table:=true' in estimator
    assert 'bacal_recorder:output_dir:=/run/recording' in nodes['recorder'].argv(lookup)
    # the recorder stores this file, whatever else launch passes with --params-file
    assert 'bacal_recorder:stand_params_file:=/s.yaml' in nodes['recorder'].argv(lookup)
    assert nodes['face'].argv(lookup) == ['/opt/bacal_bringup/face', '--ros-args',
                                          '-p', 'bacal_face:use_sim_time:=false']


def test_only_the_recorder_and_the_estimator_are_restarted_and_they_resume():
    nodes = stand_graph(Path('/s.yaml'), Path('/run'), '/dev/ttyA', '/dev/ttyB', True)
    restarted = {n.name: n for n in nodes if n.restart_parameters is not None}
    assert sorted(restarted) == ['estimator', 'recorder']
    for node in restarted.values():
        first, again = node.argv(lookup), node.argv(lookup, restart=True)
        assert again == [*first, '-p', f'{node.node_name}:resume:=true']


def test_a_restarted_node_comes_back_up_to_max_restarts_times_but_never_after_a_full_disk():
    nodes = {n.name: n for n in stand_graph(Path('/s.yaml'), Path('/run'), None, None, False)}
    for name in ('recorder', 'estimator'):
        assert [nodes[name].restarts_after(-9, done) for done in range(MAX_RESTARTS + 1)] == [
            True] * MAX_RESTARTS + [False]
        assert nodes[name].restarts_after(0, 0) and nodes[name].restarts_after(2, 0)
        assert not nodes[name].restarts_after(DISK_FULL_EXIT, 0)
    for name in ('face', 'turntable', 'accel', 'stand_view'):
        assert not nodes[name].restarts_after(-9, 0)


def test_parameter_values_use_yaml_syntax():
    assert ros_value([0.1, -0.2]) == '[0.1, -0.2]'
    assert ros_value('socket://host:5000') == "'socket://host:5000'"
    assert ros_value(3) == '3'


def test_drivers_are_lifecycle_nodes_activated_by_the_activator():
    nodes = {n.name: n for n in stand_graph(Path('/s.yaml'), Path('/run'), None, None, False)}
    drivers = [n for n in nodes.values() if n.lifecycle]
    assert tuple(n.node_name for n in drivers) == DRIVER_NODES
    assert all(n.parameters['autostart'] is False for n in drivers)
    assert activator(12.0).argv(lookup) == ['/opt/bacal_bringup/activate', '--timeout', '12.0']
    listeners = {n for names in DATA_LISTENERS.values() for n in names}
    assert listeners <= {n.node_name for n in nodes.values()}


def test_demo_graph_reads_the_one_stand_file_the_virtual_stand_writes_from_its_own():
    out = Path('/demo')
    files = VirtualStandFiles.of(out)
    sim = virtual_stand(Path('/s/short.yaml'), 100, out, Path('/share/virtual_stand.yaml'))
    argv = sim.argv(lookup)
    for path in (files.turntable_port.parent, files.truth, files.stand_file):
        assert str(path) in argv
    assert argv[argv.index('--params-base') + 1] == '/share/virtual_stand.yaml'
    nodes = {n.name: n for n in demo_graph(out)}
    assert nodes['estimator'].params_files == (files.stand_file,)
    assert nodes['recorder'].parameters['stand_params_file'] == str(files.stand_file)
    assert nodes['turntable'].parameters['port'] == str(files.turntable_port)
    assert all(n.parameters['use_sim_time'] is True for n in nodes.values())


def test_the_accel_driver_and_the_estimator_read_one_block_frame_id():
    # Both read the stand file, the driver after its shipped config: the stand file's '/**'
    # frame_id (where virtual_stand.yaml and format_parameter_file put it) is the one value, and
    # without it both defaults agree.
    configs = {'accel': Path('/share/accel.yaml')}
    for graph in (stand_graph(Path('/s.yaml'), Path('/run'), None, None, False,
                              driver_configs=configs),
                  demo_graph(Path('/demo'), configs)):
        nodes = {n.name: n for n in graph}
        assert nodes['accel'].params_files[0] == configs['accel']
        assert nodes['accel'].params_files[-1] == nodes['estimator'].params_files[-1]
        assert 'frame_id' not in {**nodes['accel'].parameters, **nodes['estimator'].parameters}
    driver = {p.name: p for p in ACCEL_PARAMETERS}['frame_id']
    assert driver.default == SPECS['frame_id'].default == 'accel_block'


PROBE = """
import sys
import rclpy
rclpy.init(args=sys.argv)
node = rclpy.create_node('bacal_probe', automatically_declare_parameters_from_overrides=True)
print(node.get_parameter('output_dir').value, node.get_parameter('frame_id').value)
"""


@pytest.mark.ros
def test_the_command_parameters_beat_the_stand_file_whatever_its_section_order(
        tmp_path, ros_env):
    # rclpy applies a file's sections in the order they first appear: a bare -p (under /**)
    # lost to the node's own section of a stand file that begins with /**
    stand = tmp_path / 'stand.yaml'
    stand.write_text('/**:\n  ros__parameters:\n    frame_id: foo\n'
                     "bacal_probe:\n  ros__parameters:\n    output_dir: ''\n")
    command = NodeCommand('probe', 'pkg', 'exe', parameters={'output_dir': '/run'},
                          params_files=(stand,), node_name='bacal_probe')
    args = command.argv(lambda package, exe: Path(exe))[1:]
    out = subprocess.run([sys.executable, '-c', PROBE, *args], env=ros_env, capture_output=True,
                         text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ['/run', 'foo']
