"""Cross-process ROS 2 checks: installed executables talk over Fast DDS on localhost."""

from dataclasses import replace
from pathlib import Path

import pytest
from sensor_msgs.msg import Imu
import yaml

from bacal_bringup.echo import to_plain
from bacal_bringup.graph import NodeCommand, stand_graph
from bacal_core.recording.reader import Bag
from bacal_core.run import topics
from bacal_ros.host import installed_executable

pytestmark = pytest.mark.ros


def test_face_reaches_a_subscriber_in_another_process(processes, executable, wait_for):
    processes.start('face', [str(executable('bacal_bringup', 'face'))])
    echo = processes.start('echo', [str(executable('bacal_bringup', 'echo')),
                                    '/bacal/run/face', '--once', '--timeout', '30'])
    result = processes.run('set_face', [str(executable('bacal_bringup', 'set_face')), '2',
                                        '--wait', '30'], timeout=60)
    assert result.returncode == 0, result.stderr
    assert result.stdout.startswith('face 2 set on /bacal_face: published on /bacal/run/face')
    echo.wait(30)
    assert echo.returncode == 0, processes.log('echo')
    assert yaml.safe_load(processes.log('echo').split('---')[0]) == {'data': 2}
    # the face node keeps the face after set_face exited: a late joiner gets it
    late = processes.run('late', [str(executable('bacal_bringup', 'echo')), '/bacal/run/face',
                                  '--once', '--timeout', '30'], timeout=60)
    assert late.returncode == 0, late.stderr
    assert yaml.safe_load(late.stdout.split('---')[0]) == {'data': 2}


def test_set_face_without_a_face_node_fails_with_a_clear_line(processes, executable):
    result = processes.run('set_face', [str(executable('bacal_bringup', 'set_face')), '1',
                                        '--wait', '1'])
    assert result.returncode == 1
    assert result.stderr == ('set_face: no face node: /bacal_face/set_parameters not available '
                             'within 1 s; is the graph running on this ROS_DOMAIN_ID?\n')


def launch_style(command: NodeCommand, tmp_path: Path) -> list[str]:
    """Return the command line ``launch_ros`` gives a node of the graph.

    The parameter files as paths, the parameters as a temporary ``launch_params_*`` file after
    them.
    """
    argv = [str(installed_executable(command.package, command.executable)),
            *command.extra_args, '--ros-args', '-r', f'__node:={command.node_name}']
    for path in command.params_files:
        argv += ['--params-file', str(path)]
    if command.parameters:
        temporary = tmp_path / f'launch_params_{command.name}'
        temporary.write_text(yaml.safe_dump({'/**': {'ros__parameters': command.parameters}}))
        argv += ['--params-file', str(temporary)]
    return argv


def test_under_launch_the_face_outlives_set_face_and_the_real_stand_file_is_recorded(
        processes, wait_for, tmp_path):
    stand = tmp_path / 'stand.yaml'
    stand.write_text(yaml.safe_dump({'bacal_estimator': {'ros__parameters': {
        'delta_arcsec': 25.0, 'g_local_mps2': 9.8192, 'level_arcsec': [0.0, 0.0]}}}))
    out = tmp_path / 'run'
    graph = {c.name: c for c in stand_graph(stand, out, None, None, use_sim_time=False)}
    # the graph as launch_ros starts it, without the drivers (no devices here); the recorder
    # without its stand_params_file, so it must tell the stand file from launch's temporary
    graph['recorder'] = replace(graph['recorder'], parameters={
        k: v for k, v in graph['recorder'].parameters.items() if k != 'stand_params_file'})
    for name in ('recorder', 'face', 'estimator'):
        processes.start(name, launch_style(graph[name], tmp_path))
    wait_for(lambda: 'recording /bacal/run/face' in processes.log('recorder'), 30,
             what='the recorder')
    result = processes.run('set_face', [str(executable_of('set_face')), '2', '--wait', '30'],
                           timeout=60)
    assert result.returncode == 0, result.stderr
    wait_for(lambda: 'face 2 received' in processes.log('estimator'), 30, what='the face')
    late = processes.run('late', [str(executable_of('echo')), '/bacal/run/face', '--once',
                                  '--timeout', '30'], timeout=60)
    assert yaml.safe_load(late.stdout.split('---')[0]) == {'data': 2}, late.stderr
    # a restarted estimator learns the face from the face node
    estimator = next(proc for name, proc in processes.procs if name == 'estimator')
    assert processes.stop(estimator) == 0, processes.log('estimator')
    processes.start('estimator_again', launch_style(graph['estimator'], tmp_path))
    wait_for(lambda: 'face 2 received' in processes.log('estimator_again'), 30,
             what='the restarted estimator to learn the face')
    for name, proc in reversed(processes.procs):
        assert processes.stop(proc) in (0, None), f'{name}:\n{processes.log(name)}'
    with Bag(out / 'recording') as bag:
        faces = [m.data for _, _, m in bag.messages([topics.FACE])]
        logs = [m for _, _, m in bag.messages(['/rosout'])]
        assert bag.metadata['stand_parameters'] == stand.read_text()
        assert bag.metadata['stand_params_file'] == str(stand.resolve())
        assert bag.topics['/rosout'].type_name == 'rcl_interfaces/msg/Log'
    assert faces == [2]
    assert any(m.name == 'bacal_face' and 'face 2 published' in m.msg for m in logs), \
        [(m.name, m.msg) for m in logs]
    assert any(m.name == 'bacal_estimator' for m in logs)


def executable_of(name: str) -> Path:
    return installed_executable('bacal_bringup', name)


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
