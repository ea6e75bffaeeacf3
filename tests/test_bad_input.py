"""Bad configuration and bad input at every boundary: refused by name, or counted as rejected.

One table per boundary: the stand file, the scenario file, the run-logic inputs made of
messages (NaN, inf, a wrong joint or frame), the commands (exit status and one stderr line,
through the installed executables) and a parameter set at run time on a running estimator.
Each row is an input and the words the refusal must contain: the value and what is valid.
The table of docs/reliability.md is the same rows.
"""

import math
import os
from pathlib import Path
import re
import subprocess
import sys
from types import SimpleNamespace

import pytest

from bacal_core.run.config import load_parameter_file, StandConfig, StandConfigError
from bacal_core.run.inputs import add_imu, add_joint_state
from bacal_core.run.logic import InputRejected, RunLogic
from bacal_core.run.plan import Plan
from bacal_core.run.settings import RunSettings
from bacal_sim.scenario import load_scenario, ScenarioError

REPO = Path(__file__).resolve().parents[1]
SHORT = (REPO / 'ros2_ws/src/bacal_sim/scenarios/short.yaml').read_text()
REQUIRED = ('    gamma_deg: 45.0\n    delta_arcsec: 25.3\n    g_local_mps2: 9.81921\n'
            '    level_arcsec: [0.1, -0.2]\n')


def stand(extra: str = '', required: str = REQUIRED) -> str:
    return 'bacal_estimator:\n  ros__parameters:\n' + required + extra


STAND_CASES = [
    (stand('    settle_s: 60\n'), r'settle_s must be a float \(s\), got 60 \(write 60.0\)'),
    (stand('    dwell_s: .nan\n'), r'dwell_s must be finite, got nan'),
    (stand('    min_coverage: .inf\n'), r'min_coverage must be finite, got inf'),
    (stand(required=REQUIRED.replace('45.0', '95.0')),
     r'gamma_deg=95.0 is outside \[1, 89\] deg'),
    (stand('    dwel_s: 200.0\n'),
     r"unknown parameter\(s\) dwel_s in the 'bacal_estimator' section"),
    (stand(required=REQUIRED.replace('    delta_arcsec: 25.3\n', '')),
     r'required stand parameter\(s\) not set: delta_arcsec'),
    (stand('    chi_mode: fixed\n'),
     r"required stand parameter\(s\) not set: chi_arcsec \(chi_mode is 'fixed'\)"),
    (stand('    plan: zigzag\n'), r"plan must be one of thesis, time_symmetric, got 'zigzag'"),
    (stand(required=REQUIRED.replace('[0.1, -0.2]', '[0.1]')),
     r'level_arcsec must hold 2 values, got 1: \[0.1\]'),
    (stand('    min_windows: ' + '9' * 200 + '\n'),
     r'min_windows=<integer of 665 bits> is outside \[2, 1e\+06\]'),
    (stand('    drift: "yes"\n'), r"drift must be true or false, got 'yes'"),
    (stand('    plan_step_deg: 50.0\n'), r'plan parameters: '),
    ('- 1\n- 2\n', r'a ROS 2 parameter file is a mapping of node names .* got list'),
    ('other_node:\n  ros__parameters: {a: 1}\n',
     r"no 'bacal_estimator' or '/\*\*' section with ros__parameters"),
    ('bacal_estimator: [1, 2]\n', r"section 'bacal_estimator' must hold a ros__parameters"),
    ('bacal_estimator:\n  ros__parameters: {gamma_deg: [1.0,\n',
     r'parameter text: not valid YAML'),
    ('a: ' + '[' * 100 + ']' * 100 + '\n',
     r'not valid YAML: flow collections nested deeper than 64 levels'),
]


@pytest.mark.parametrize('text, message', STAND_CASES)
def test_a_bad_stand_file_is_refused_naming_the_value(text, message):
    with pytest.raises(StandConfigError, match=message):
        StandConfig.from_values(load_parameter_file(text))


def test_a_missing_stand_file_is_named(tmp_path):
    with pytest.raises(StandConfigError, match=r'nope.yaml: no such parameter file'):
        load_parameter_file(tmp_path / 'nope.yaml')


SCENARIO_CASES = [
    (SHORT.replace('b_x: 450.0', 'b_x: .nan'), r'b_x'),
    (SHORT.replace('b_x: 450.0', 'b_x: "450"'), r'b_x'),
    (SHORT.replace('name: short', 'name: short\nnmae: typo'), r'nmae'),
    (SHORT.replace('format: bacal-scenario/1', 'format: bacal-scenario/9'),
     r"scenario.format: expected 'bacal-scenario/1', got 'bacal-scenario/9'"),
    (SHORT.replace('    b_x: 450.0                      # bias X, ug\n', ''), r'b_x'),
    ('- just a list\n', r'scenario'),
]


@pytest.mark.parametrize('text, message', SCENARIO_CASES)
def test_a_bad_scenario_is_refused_naming_the_key(text, message):
    with pytest.raises(ScenarioError, match=message):
        load_scenario(text)


def ns(**fields):
    return SimpleNamespace(**fields)


def header(frame_id: str = 'accel_block') -> SimpleNamespace:
    return ns(stamp=ns(sec=10, nanosec=0), frame_id=frame_id)


def joint(position, velocity=(0.0,), name=('turntable',)):
    return ns(header=header(''), name=list(name), position=list(position),
              velocity=list(velocity))


def imu(y=(0.0, 0.0, 9.8), cov=(1e-10, 0, 0, 0, 1e-10, 0, 0, 0, 1e-10), frame='accel_block'):
    return ns(header=header(frame), linear_acceleration=ns(x=y[0], y=y[1], z=y[2]),
              linear_acceleration_covariance=list(cov))


INPUT_CASES = [
    ('angle', lambda lg: add_joint_state(lg, joint([math.nan])), r'phi=nan is not finite'),
    ('angle', lambda lg: add_joint_state(lg, joint([math.inf])), r'phi=inf is not finite'),
    ('angle', lambda lg: add_joint_state(lg, joint([0.1], [math.inf])),
     r'table velocity=inf is not finite'),
    ('angle', lambda lg: add_joint_state(lg, joint([0.1], name=['table'])),
     r"JointState has no 'turntable' joint \(names \['table'\]\)"),
    ('angle', lambda lg: add_joint_state(lg, joint([])), r"JointState 'turntable' has no "),
    ('accel', lambda lg: add_imu(lg, imu(y=(math.nan, 0.0, 9.8))),
     r'window mean y=\[nan, 0.0, 9.8\] is not 3 finite values'),
    ('accel', lambda lg: add_imu(lg, imu(y=(0.0, -math.inf, 9.8))), r'is not 3 finite values'),
    ('accel', lambda lg: add_imu(lg, imu(cov=(math.inf,) + (0.0,) * 8)),
     r'window covariance .* is not a finite 3x3 matrix'),
    ('accel', lambda lg: add_imu(lg, imu(cov=(-1.0,) + (0.0,) * 8)),
     r'diagonal \[-1.0, 0.0, 0.0\] is not > 0'),
    ('accel', lambda lg: add_imu(lg, imu(frame='base_link'), frame_id='accel_block'),
     r"Imu header.frame_id 'base_link' is not the block frame 'accel_block'"),
    ('face', lambda lg: lg.add_face(0, 3), r'face=3 is not 0, 1 or 2'),
]


@pytest.mark.parametrize('stream, add, message', INPUT_CASES)
def test_a_bad_message_is_counted_and_rejected_naming_the_field(stream, add, message):
    logic = RunLogic(RunSettings(), Plan.build())
    events = add(logic)
    assert len(events) == 1 and isinstance(events[0], InputRejected), events
    assert events[0].stream == stream
    assert re.search(message, events[0].reason), events[0].reason
    assert logic.counters[f'rejected {stream} inputs'] == 1


def test_a_window_in_the_block_frame_is_taken():
    logic = RunLogic(RunSettings(), Plan.build())
    assert add_imu(logic, imu(), frame_id='accel_block') == []


def executable(package: str, name: str) -> Path:
    from bacal_ros.host import installed_executable
    return installed_executable(package, name)


CLI_CASES = [
    (('bacal_estimator', 'replay'), ['--bogus', 'x'], 2,
     r'^replay: error: unrecognized arguments: --bogus \(see replay --help\)$'),
    (('bacal_estimator', 'replay'), ['bag', '--chi-arcsec', 'nan'], 2,
     r"^replay: error: argument --chi-arcsec: 'nan' is not a finite number"),
    (('bacal_estimator', 'replay'), ['bag', '--chi', 'maybe'], 2,
     r"^replay: error: argument --chi: invalid choice: 'maybe'"),
    (('bacal_estimator', 'design'), ['--step-deg', 'inf'], 2,
     r"^design: error: argument --step-deg: 'inf' is not a finite number"),
    (('bacal_estimator', 'design'), ['--averaging-s', '-5'], 1,
     r'^design: averaging_s must be > 0, got -5.0$'),
    (('bacal_estimator', 'report'), ['missing.yaml'], 2,
     r'^report: error: the following arguments are required: -o/--output'),
    (('bacal_estimator', 'report'), ['missing.yaml', '-o', 'r.html'], 1,
     r'^report: calibration file missing.yaml does not exist$'),
    (('bacal_recording', 'info'), ['missing'], 3, r'^info: missing: no such file or directory$'),
    (('bacal_recording', 'play'), ['missing', '--speed', '0'], 2,
     r'^play: error: --speed must be > 0, got 0.0'),
    (('bacal_bringup', 'demo'), ['--speed', 'nan'], 2, r'^demo: error: --speed must be > 0, got '
     'nan'),
    (('bacal_bringup', 'demo'), ['--scenario', 'missing.yaml'], 1,
     r'^demo: scenario .*missing.yaml does not exist$'),
    (('bacal_bringup', 'set_face'), ['3'], 2,
     r'^set_face: error: argument face: invalid choice: 3 \(choose from 0, 1, 2\)'),
    (('bacal_bringup', 'run'), ['--config', 'missing.yaml'], 1,
     r'^run: stand configuration missing.yaml does not exist$'),
]


@pytest.mark.parametrize('command, args, status, line', CLI_CASES,
                         ids=[f'{c[0][1]} {" ".join(c[1])}' for c in CLI_CASES])
def test_a_bad_command_line_exits_with_its_status_and_one_line(command, args, status, line,
                                                               tmp_path):
    proc = subprocess.run([str(executable(*command)), *args], capture_output=True, text=True,
                          timeout=60, cwd=tmp_path, env=dict(os.environ))
    err = proc.stderr.strip().splitlines()
    assert proc.returncode == status, proc.stderr
    assert len(err) == 1, proc.stderr
    assert re.search(line, err[0]), err[0]


def test_replay_names_a_bad_stand_file_value_with_status_2(tmp_path):
    (tmp_path / 'stand.yaml').write_text(stand('    dwell_s: -1.0\n'))
    (tmp_path / 'bag.mcap').write_bytes(b'')
    proc = subprocess.run([str(executable('bacal_estimator', 'replay')), 'bag.mcap',
                           '--params-file', 'stand.yaml'], capture_output=True, text=True,
                          timeout=60, cwd=tmp_path)
    assert proc.returncode == 2, proc.stderr
    # the reader's warning about the empty recording is logged first; the refusal is one line
    assert proc.stderr.strip().splitlines()[-1] == 'replay: dwell_s=-1.0 is outside [1, 36000] s'


SET_PARAMETER = """
import sys
import rclpy
from rcl_interfaces.srv import GetParameters, SetParameters
from rclpy.parameter import Parameter
rclpy.init()
node = rclpy.create_node('bad_input_client')
def call(kind, request):
    client = node.create_client(kind, '/bacal_estimator/' + kind.__name__.replace(
        'SetParameters', 'set_parameters').replace('GetParameters', 'get_parameters'))
    assert client.wait_for_service(timeout_sec=30.0)
    future = client.call_async(request)
    rclpy.spin_until_future_complete(node, future, timeout_sec=30.0)
    return future.result()
for value in ([float('nan'), 0.0], [0.1], [4000.0, 0.0]):
    request = SetParameters.Request(
        parameters=[Parameter('level_arcsec', value=value).to_parameter_msg()])
    result = call(SetParameters, request).results[0]
    print(result.successful, result.reason)
got = call(GetParameters, GetParameters.Request(names=['level_arcsec']))
print('now', list(got.values[0].double_array_value))
"""


@pytest.mark.ros
def test_a_bad_parameter_set_at_run_time_is_refused_and_the_old_value_kept(
        processes, executable, wait_for, tmp_path):
    params = tmp_path / 'stand.yaml'
    params.write_text(stand())
    processes.start('estimator', [str(executable('bacal_estimator', 'estimator')),
                                  '--ros-args', '--params-file', str(params)])
    wait_for(lambda: 'estimator ready' in processes.log('estimator'), 60.0, what='estimator')
    out = processes.run('client', [sys.executable, '-c', SET_PARAMETER], timeout=120.0)
    lines = out.stdout.splitlines()
    assert lines == ['False level_arcsec must be finite, got nan',
                     'False level_arcsec must hold 2 values, got 1: [0.1]',
                     'False level_arcsec=4000.0 is outside [-3600, 3600] arcsec',
                     'now [0.1, -0.2]'], out.stdout + out.stderr
