"""Replay ignores the monitoring topics: a recording with them gives the same calibration."""

from pathlib import Path
import sys

from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState
from visualization_msgs.msg import Marker, MarkerArray

from bacal_core.recording.writer import BagWriter
from bacal_core.run import monitoring, topics
from bacal_core.run.config import StandConfig
from bacal_core.run.logic import DwellClosed, RunLogic
from bacal_core.run.stand_view import FRAME, stand_shapes
from bacal_core.tools.replay import main

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bag_checks import run_items, RUN_TOPICS, STAND, write_bag  # noqa: E402, I100
from run_streams import feed, NS, synthetic_run  # noqa: E402, I100

JOINT_STATE = 'sensor_msgs/msg/JointState'
MONITORING_TOPICS = {topics.PROGRESS: JOINT_STATE, topics.DWELL_STATS: JOINT_STATE,
                     topics.FIT: JOINT_STATE, topics.ESTIMATE_PARAMETERS: JOINT_STATE,
                     topics.RESIDUALS_X: JOINT_STATE, topics.RESIDUALS_Y: JOINT_STATE,
                     topics.RESIDUALS_Z: JOINT_STATE,
                     topics.STAND_VIEW: 'visualization_msgs/msg/MarkerArray'}
SERIES_TOPICS = {'fit': topics.FIT, 'parameters': topics.ESTIMATE_PARAMETERS,
                 'residuals_x': topics.RESIDUALS_X, 'residuals_y': topics.RESIDUALS_Y,
                 'residuals_z': topics.RESIDUALS_Z}


def joint_state(series: monitoring.Series) -> JointState:
    msg = JointState(name=list(series.names), position=list(series.values),
                     effort=list(series.sigmas))
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(series.stamp_ns, NS)
    msg.header.frame_id = series.frame_id
    return msg


def picture(phi: float, face: int, config: StandConfig) -> MarkerArray:
    out = MarkerArray()
    for shape in stand_shapes(phi, face, config.stand()):
        m = Marker(ns=shape.key, id=0, type=Marker.CUBE, text=shape.text)
        m.header.frame_id = FRAME
        m.pose.position.x, m.pose.position.y, m.pose.position.z = map(float, shape.position)
        out.markers.append(m)
    return out


def monitoring_items(config: StandConfig, events: list[tuple]) -> list[tuple]:
    """Return what the estimator and the stand view publish along the run, as log items."""
    logic = RunLogic(config.run_settings(), config.plan())
    face, items = 0, []
    for i, (kind, t, *payload) in enumerate(events):
        face = payload[0] if kind == 'face' else face
        for event in feed(logic, [(kind, t, *payload)], flush=False):
            if isinstance(event, DwellClosed) and event.record.accepted:
                stats = monitoring.dwell_stats(event.record, config['frame_id'])
                assert stats is not None
                items.append((t + 2_000_000, topics.DWELL_STATS, joint_state(stats)))
                if monitoring.interim_due(logic.accepted):
                    result = monitoring.interim_estimate(config, logic.accepted)
                    for key, series in monitoring.estimate_series(
                            result, False, 0.1, t, config['frame_id']).items():
                        items.append((t + 3_000_000, SERIES_TOPICS[key], joint_state(series)))
        if i % 25 == 0:
            items.append((t + 500_000, topics.PROGRESS,
                          joint_state(monitoring.progress(logic.status(), t))))
        if kind == 'angle' and i % 50 == 0:
            items.append((t + 700_000, topics.STAND_VIEW, picture(payload[0], face, config)))
    return items


def replay(bag: Path, out: Path) -> str:
    assert main([str(bag), '--output', str(out)]) == 0
    return out.read_text().replace(str(bag), 'RECORDING').split('checksum:')[0]


def test_a_recording_with_the_monitoring_topics_replays_identically(tmp_path):
    events = synthetic_run().events()
    run_inputs = [(0, {'kind': 'parameters', 'stamp_ns': 0, 'parameters': dict(STAND)}),
                  (90 * NS, {'kind': 'estimate', 'stamp_ns': 90 * NS,
                             'dwells': list(range(12))})]
    plain = write_bag(tmp_path / 'plain', events, run_inputs)
    extra = monitoring_items(StandConfig.from_values(STAND), events)
    assert {topic for _, topic, _ in extra} == set(MONITORING_TOPICS)
    writer = BagWriter(tmp_path / 'monitored')
    for name, kind in {**RUN_TOPICS, **MONITORING_TOPICS}.items():
        writer.add_topic(name, kind)
    for t, topic, msg in sorted(run_items(events, run_inputs) + extra, key=lambda e: e[0]):
        writer.write(topic, t, serialize_message(msg))
    writer.close()
    assert replay(tmp_path / 'monitored', tmp_path / 'b.yaml') == \
        replay(plain, tmp_path / 'a.yaml')
