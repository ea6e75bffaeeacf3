"""Estimator node as a process: synthetic topics on simulated time, status, services, result."""

import math
import os
from pathlib import Path
import signal
import sys
import time

from diagnostic_msgs.msg import DiagnosticArray
import pytest
from rcl_interfaces.msg import SetParametersResult
from rcl_interfaces.srv import SetParameters
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import Float64, String, UInt8
from std_srvs.srv import Trigger
import yaml

from bacal_core.run import monitoring

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / 'bacal_core' / 'test'))
from run_streams import NS, synthetic_run, TRUTH  # noqa: E402, I100

pytestmark = pytest.mark.ros

LATCHED = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL,
                     reliability=ReliabilityPolicy.RELIABLE)
RELIABLE = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
HISTORY = QoSProfile(depth=1000, durability=DurabilityPolicy.TRANSIENT_LOCAL,
                     reliability=ReliabilityPolicy.RELIABLE)
#: The monitoring topics (JointState) and the QoS they are published with.
MONITORING = {'progress': ('/bacal/run/progress', LATCHED),
              'dwell_stats': ('/bacal/estimator/dwell_stats', HISTORY),
              'fit': ('/bacal/estimator/fit', HISTORY),
              'parameters': ('/bacal/estimator/parameters', HISTORY),
              'residuals_x': ('/bacal/estimator/residuals/x', HISTORY),
              'residuals_y': ('/bacal/estimator/residuals/y', HISTORY),
              'residuals_z': ('/bacal/estimator/residuals/z', HISTORY)}
#: The estimator's default frame_id: the block frame its windows must carry.
BLOCK_FRAME = 'accel_block'


def params_file(tmp_path: Path, **extra) -> Path:
    params = {'delta_arcsec': 25.0, 'g_local_mps2': 9.8192, 'level_arcsec': [0.0, 0.0],
              'settle_s': 1.0, 'dwell_s': 4.0, 'min_windows': 4, 'min_coverage': 0.75,
              'plan_step_deg': 45.0,
              'max_angle_gap_s': 1.0, 'reorder_horizon_s': 0.5, 'status_period_s': 0.2,
              'output_dir': str(tmp_path / 'run'), 'use_sim_time': True, **extra}
    path = tmp_path / 'stand.yaml'
    path.write_text(yaml.safe_dump({'bacal_estimator': {'ros__parameters': params}}))
    return path


class Feeder:
    """In-test ROS node that publishes the synthetic streams on simulated time."""

    def __init__(self, domain_id: int) -> None:
        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = rclpy.create_node('test_feeder', context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        n = self.node
        self.clock = n.create_publisher(Clock, '/clock', 10)
        self.angle = n.create_publisher(JointState, '/bacal/turntable/angle', RELIABLE)
        self.accel = n.create_publisher(Imu, '/bacal/accel/specific_force', RELIABLE)
        self.face = n.create_publisher(UInt8, '/bacal/run/face', LATCHED)
        self.received: dict[str, list] = {'status': [], 'dwells': [], 'result': [], 'next': [],
                                          'request': []}
        n.create_subscription(String, '/bacal/run/status',
                              lambda m: self.received['status'].append(yaml.safe_load(m.data)),
                              LATCHED)
        n.create_subscription(String, '/bacal/estimator/dwells',
                              lambda m: self.received['dwells'].append(yaml.safe_load(m.data)),
                              QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE))
        n.create_subscription(String, '/bacal/estimator/result',
                              lambda m: self.received['result'].append(m.data), LATCHED)
        n.create_subscription(Float64, '/bacal/run/next_angle',
                              lambda m: self.received['next'].append(m.data), LATCHED)
        n.create_subscription(UInt8, '/bacal/run/face_request',
                              lambda m: self.received['request'].append(m.data), LATCHED)
        for key, (topic, qos) in MONITORING.items():
            self.received[key] = []
            n.create_subscription(JointState, topic,
                                  lambda m, key=key: self.received[key].append(m), qos)

    def spin(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.01)

    def wait(self, predicate, timeout: float, what: str):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            value = predicate()
            if value:
                return value
            self.executor.spin_once(timeout_sec=0.05)
        pytest.fail(f'timed out after {timeout:g} s waiting for {what}')

    def stamp(self, t_ns: int):
        msg = Clock()
        msg.clock.sec, msg.clock.nanosec = divmod(t_ns, NS)
        return msg.clock

    def publish(self, events: list[tuple], frame_id: str = BLOCK_FRAME) -> None:
        for i, (kind, stamp, *payload) in enumerate(events):
            self.clock.publish(Clock(clock=self.stamp(stamp)))
            if kind == 'angle':
                msg = JointState(name=['turntable'], position=[payload[0]],
                                 velocity=[payload[1]])
                msg.header.stamp = self.stamp(stamp)
                self.angle.publish(msg)
            elif kind == 'accel':
                msg = Imu()
                msg.header.stamp = self.stamp(stamp)
                msg.header.frame_id = frame_id
                y = payload[0]
                msg.linear_acceleration.x, msg.linear_acceleration.y = y[0], y[1]
                msg.linear_acceleration.z = y[2]
                msg.linear_acceleration_covariance = [float(v) for v in payload[1].ravel()]
                msg.orientation_covariance[0] = -1.0
                msg.angular_velocity_covariance[0] = -1.0
                self.accel.publish(msg)
            else:
                self.spin(0.2)     # let /clock reach the node before the face
                self.face.publish(UInt8(data=payload[0]))
                self.spin(0.2)
            if i % 20 == 0:
                self.executor.spin_once(timeout_sec=0.0)
                time.sleep(0.002)

    def call(self, service: str, timeout: float = 30.0) -> Trigger.Response:
        client = self.node.create_client(Trigger, service)
        assert client.wait_for_service(timeout_sec=timeout), f'no service {service}'
        future = client.call_async(Trigger.Request())
        self.executor.spin_until_future_complete(future, timeout_sec=timeout)
        assert future.done(), f'{service} did not answer'
        return future.result()

    def close(self) -> None:
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


@pytest.fixture
def feeder(ros_domain_id):
    f = Feeder(ros_domain_id)
    yield f
    f.close()


def start_estimator(processes, executable, path: Path):
    return processes.start('estimator', [str(executable('bacal_estimator', 'estimator')),
                                         '--ros-args', '--params-file', str(path)])


def test_full_run_publishes_progress_dwells_and_the_calibration(processes, executable, feeder,
                                                                tmp_path):
    start_estimator(processes, executable, params_file(tmp_path))
    first = feeder.wait(lambda: feeder.received['status'], 30.0, 'the first status')[0]
    assert first['state'] == 'waiting_for_data'
    assert first['positions_total'] == {1: 6, 2: 6}
    feeder.publish(synthetic_run().events('stamp'))
    result = feeder.wait(lambda: feeder.received['result'], 60.0, 'the result')[0]
    doc = yaml.safe_load(result)
    assert doc['format'] == 'bacal-calibration/1'
    for name in ('b_x', 'm_z', 'eta_xy', 'e_z', 'chi'):
        truth = TRUTH.report()[name]
        value, sigma = doc['parameters'][name]['value'], doc['parameters'][name]['sigma']
        assert abs(value - truth) < 6 * sigma + 1e-6, (name, value, truth, sigma)
    assert (tmp_path / 'run' / 'calibration.yaml').read_text() == result
    assert doc['provenance']['frame_id'] == BLOCK_FRAME
    # the calibration and the run journal a restarted estimator resumes from; no temporary file
    written = sorted(p.name for p in (tmp_path / 'run').iterdir())
    assert written == ['calibration.yaml', 'run_journal.yaml']
    dwells = feeder.received['dwells']
    assert len(dwells) == 12 and all(d['accepted'] for d in dwells)
    assert [round(d['phi_deg']) for d in dwells[:6]] == [-45, 0, 45, 135, 180, 225]
    feeder.wait(lambda: any(s['state'] == 'complete' and s['estimates'] == 1
                            for s in feeder.received['status']), 10.0, 'status complete')
    feeder.wait(lambda: feeder.received['request'][-1] == 0, 10.0, 'face request 0')
    feeder.wait(lambda: math.isnan(feeder.received['next'][-1]), 10.0, 'next angle NaN')
    assert 2 in feeder.received['request']

    reset = feeder.call('/bacal_estimator/reset')
    assert reset.success and reset.message == 'run reset: 12 dwell record(s) forgotten'
    again = feeder.call('/bacal_estimator/estimate')
    assert not again.success
    assert 'estimate failed (requested)' in again.message


def test_estimate_on_request_with_one_face_names_the_missing_face(
        processes, executable, feeder, tmp_path):
    start_estimator(processes, executable, params_file(tmp_path, estimate_on_complete=False))
    feeder.wait(lambda: feeder.received['status'], 30.0, 'the first status')
    feeder.publish(synthetic_run(faces=(1,)).events('stamp'))
    feeder.wait(lambda: len(feeder.received['dwells']) == 6, 30.0, 'six dwells')
    response = feeder.call('/bacal_estimator/estimate')
    assert not response.success
    assert 'face 2' in response.message
    assert feeder.received['result'] == []


def test_missing_stand_parameters_stop_the_node_with_their_names(processes, executable,
                                                                 tmp_path):
    path = tmp_path / 'bad.yaml'
    path.write_text(yaml.safe_dump({'bacal_estimator': {'ros__parameters': {'dwell_s': 10.0}}}))
    result = processes.run('estimator', [str(executable('bacal_estimator', 'estimator')),
                                         '--ros-args', '--params-file', str(path)])
    assert result.returncode == 2
    assert ('estimator: required stand parameter(s) not set: delta_arcsec, g_local_mps2, '
            'level_arcsec') in result.stderr
    assert 'Traceback' not in result.stderr


def test_a_window_in_another_frame_is_rejected_naming_both_frames_and_counted(
        processes, executable, feeder, tmp_path):
    start_estimator(processes, executable, params_file(tmp_path))
    diagnostics = []
    feeder.node.create_subscription(DiagnosticArray, '/diagnostics',
                                    lambda m: diagnostics.extend(m.status), 10)
    feeder.wait(lambda: feeder.received['status'], 30.0, 'the first status')
    events = synthetic_run().events('stamp')
    # the windows before the table first turns come in another frame, the first dwell's in the
    # block frame
    turn = next(i for i, e in enumerate(events) if e[0] == 'face')
    wrong = sum(1 for e in events[:turn] if e[0] == 'accel')
    first_dwell_done = next(i for i, e in enumerate(events) if e[1] > 9 * NS)
    assert wrong >= 2
    feeder.publish(events[:turn], frame_id='base_link')
    feeder.publish(events[turn:first_dwell_done])
    # a status may fall between the rejected windows and the first good one: wait for one after
    feeder.wait(lambda: [s for s in feeder.received['status']
                         if s['warnings'].get('rejected accel inputs') == wrong
                         and s['state'] != 'waiting_for_data'],
                30.0, f'{wrong} rejected accel inputs in the status of a run that goes on')
    feeder.wait(lambda: len(feeder.received['dwells']) == 1, 30.0, 'the first dwell')
    assert feeder.received['dwells'][0]['accepted'], feeder.received['dwells'][0]
    run = feeder.wait(lambda: [d for d in diagnostics if d.name == 'bacal_estimator: run' and
                               {v.key: v.value for v in d.values}.get('rejected accel inputs')
                               == str(wrong)], 30.0, 'the count in /diagnostics')
    assert run
    line = ("accel input rejected: Imu header.frame_id 'base_link' is not the block frame "
            "'accel_block'")
    log = feeder.wait(lambda: line in processes.log('estimator') and processes.log('estimator'),
                      10.0, 'the rejection in the log')
    assert "block frame 'accel_block', output_dir" in log


def set_parameter(feeder: Feeder, name: str, value) -> SetParametersResult:
    client = feeder.node.create_client(SetParameters, '/bacal_estimator/set_parameters')
    assert client.wait_for_service(timeout_sec=30.0)
    request = SetParameters.Request(parameters=[Parameter(name, value=value).to_parameter_msg()])
    future = client.call_async(request)
    feeder.executor.spin_until_future_complete(future, timeout_sec=30.0)
    return future.result().results[0]


def test_level_set_during_the_run_is_used_and_read_only_parameters_are_refused(
        processes, executable, feeder, tmp_path):
    start_estimator(processes, executable, params_file(tmp_path, drive_table=True))
    targets = []
    feeder.node.create_subscription(Float64, '/bacal/turntable/target',
                                    lambda m: targets.append(m.data),
                                    QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
    diagnostics = []
    feeder.node.create_subscription(DiagnosticArray, '/diagnostics',
                                    lambda m: diagnostics.extend(m.status), 10)
    feeder.wait(lambda: feeder.received['status'], 30.0, 'the first status')
    refused = set_parameter(feeder, 'dwell_s', 10.0)
    assert not refused.successful and 'read-only' in refused.reason
    bad = set_parameter(feeder, 'level_arcsec', [1.0])
    assert not bad.successful and 'level_arcsec must hold 2 values, got 1' in bad.reason
    streams = synthetic_run()
    events = streams.events('stamp')
    second = next(i for i, e in enumerate(events) if e[0] == 'face' and e[2] == 2)
    feeder.publish(events[:second])
    assert set_parameter(feeder, 'level_arcsec', [0.4, -0.3]).successful
    feeder.publish(events[second:])
    result = yaml.safe_load(feeder.wait(lambda: feeder.received['result'], 60.0, 'result')[0])
    assert result['provenance']['level_arcsec'] == [0.4, -0.3]
    assert result['provenance']['level_history'][-1]['level_arcsec'] == [0.4, -0.3]
    status = feeder.wait(lambda: [s for s in feeder.received['status']
                                  if s['level_arcsec'] == [0.4, -0.3]], 10.0, 'status level')
    assert status
    # the motorised table was driven through the plan, first to -45 deg
    feeder.wait(lambda: len(targets) >= 11, 10.0, 'table targets')
    assert math.degrees(targets[0]) == pytest.approx(-45.0)
    feeder.wait(lambda: any(d.name == 'bacal_estimator: run' for d in diagnostics), 10.0,
                'estimator diagnostics')


def flood(feeder: Feeder, seconds: float, on_the_way=None, at: float = 0.0) -> None:
    """Publish table readings and windows as fast as possible; call ``on_the_way`` at ``at`` s."""
    cov = [4e-10, 0.0, 0.0, 0.0, 4e-10, 0.0, 0.0, 0.0, 4e-10]
    start = time.monotonic()
    k = 0
    while time.monotonic() - start < seconds:
        k += 1
        stamp = feeder.stamp(k * NS // 100)
        angle = JointState(name=['turntable'], position=[0.0], velocity=[0.0])
        angle.header.stamp = stamp
        feeder.angle.publish(angle)
        imu = Imu()
        imu.header.stamp = stamp
        imu.linear_acceleration.z = 9.8
        imu.linear_acceleration_covariance = cov
        feeder.accel.publish(imu)
        if on_the_way is not None and time.monotonic() - start >= at:
            on_the_way()
            on_the_way = None


@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM])
def test_a_signal_while_messages_arrive_ends_the_node_cleanly(processes, executable, feeder,
                                                              tmp_path, sig):
    # A KeyboardInterrupt raised inside rclpy's message conversion used to surface as
    # "RuntimeError: Unable to convert call argument '0'" from take_message (status 1); the
    # race is likely while the node takes messages as fast as they come, so try a few times.
    path = params_file(tmp_path)
    for attempt in range(4):
        feeder.received['status'].clear()
        proc = start_estimator(processes, executable, path)
        feeder.wait(lambda: feeder.received['status'], 30.0, 'the first status')
        flood(feeder, 1.5, lambda: os.killpg(proc.pid, sig), at=0.5 + 0.1 * attempt)
        code = proc.wait(timeout=20.0)
        log = processes.log('estimator')
        assert code == 0, f'attempt {attempt}: status {code}\n{log[-3000:]}'
        assert 'Traceback' not in log, f'attempt {attempt}:\n{log[-3000:]}'


def named(msg: JointState) -> dict[str, float]:
    return dict(zip(msg.name, msg.position))


def test_monitoring_topics_follow_the_run_and_interim_estimates_appear_on_face_2(
        processes, executable, feeder, tmp_path):
    start_estimator(processes, executable, params_file(tmp_path))
    feeder.wait(lambda: feeder.received['progress'], 30.0, 'the first progress')
    events = synthetic_run().events('stamp')
    # up to the sixth position of face 2: its dwell ends 0.5 s before face 0 is set
    end = next(e[1] for e in reversed(events) if e[0] == 'face' and e[2] == 2)
    end = next(e[1] for e in events if e[0] == 'face' and e[2] == 0 and e[1] > end)
    split = next(i for i, e in enumerate(events) if e[1] >= end - 3 * NS)
    feeder.publish(events[:split])
    fits = feeder.wait(lambda: feeder.received['fit'], 60.0, 'an interim estimate')
    interim = named(fits[0])
    assert list(fits[0].name) == list(monitoring.FIT_NAMES)
    assert (interim['final'], interim['dwells_face1'], interim['dwells_face2']) == (0.0, 6.0, 5.0)
    assert interim['dof'] > 0 and interim['chi2'] > 0 and interim['compute_s'] > 0
    assert feeder.received['result'] == []
    params = feeder.wait(lambda: feeder.received['parameters'], 10.0, 'interim parameters')[0]
    assert list(params.name[:3]) == ['b_x', 'b_y', 'b_z'] and len(params.name) == 24
    assert len(params.effort) == 24 and all(s > 0 for s in params.effort)
    assert len(params.position) == 24 and list(params.velocity) == []

    feeder.publish(events[split:])
    feeder.wait(lambda: feeder.received['result'], 60.0, 'the result')
    final = feeder.wait(lambda: [m for m in feeder.received['fit'] if named(m)['final'] == 1.0],
                        10.0, 'the final fit')
    assert named(final[-1])['dwells'] == 12.0
    assert named(feeder.received['fit'][-1])['final'] == 1.0
    doc = yaml.safe_load(feeder.received['result'][0])
    last = feeder.wait(lambda: len(feeder.received['parameters']) >= 2 and
                       feeder.received['parameters'], 10.0, 'the final parameters')[-1]
    for name, value, sigma in zip(last.name, last.position, last.effort):
        assert value == doc['parameters'][name]['value'], name
        assert sigma == doc['parameters'][name]['sigma'], name
    feeder.wait(lambda: all(len(feeder.received[f'residuals_{ch}']) >= 2 for ch in 'xyz'),
                10.0, 'the final residuals')
    for ch in 'xyz':
        residuals = feeder.received[f'residuals_{ch}']
        assert [len(m.name) for m in residuals] == [11, 12], ch
        assert residuals[-1].name[0] == 'face1 -45.000deg'
        assert residuals[-1].header.frame_id == 'accel_block'
    last_z = feeder.received['residuals_z'][-1]
    assert [r['ug'][2] for r in doc['residuals']] == list(last_z.position)
    stats = feeder.received['dwell_stats']
    assert len(stats) == 12 and all(list(m.name) == ['x', 'y', 'z'] for m in stats)
    assert all(0 < s < 1e-4 for m in stats for s in m.effort)
    assert stats[0].position[2] == pytest.approx(feeder.received['dwells'][0]['y_mps2'][2])
    progress = feeder.wait(lambda: [named(m) for m in feeder.received['progress']
                                    if named(m)['estimates'] == 1.0], 10.0, 'progress done')
    assert list(feeder.received['progress'][0].name) == list(monitoring.PROGRESS_NAMES)
    assert progress[-1]['positions_done'] == progress[-1]['positions_total'] == 12.0
    countdowns = [named(m)['settling_left_s'] for m in feeder.received['progress']]
    assert any(math.isfinite(c) for c in countdowns)
