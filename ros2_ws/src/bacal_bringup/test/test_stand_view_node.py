"""Stand view node as a process: the stand drawn from the table angle and the mounted face."""

import math
import time

import numpy as np
import pytest
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import UInt8
from visualization_msgs.msg import Marker, MarkerArray
import yaml

from bacal_core.model import Stand
from bacal_core.run.stand_view import block_attitude, SHAPE_KEYS

pytestmark = pytest.mark.ros

LATCHED = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL,
                     reliability=ReliabilityPolicy.RELIABLE)
RELIABLE = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)


@pytest.fixture
def graph(ros_domain_id):
    context = Context()
    rclpy.init(context=context, domain_id=ros_domain_id)
    node = rclpy.create_node('test_stand_view', context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    pictures: list[MarkerArray] = []
    node.create_subscription(MarkerArray, '/bacal/view/stand', pictures.append, LATCHED)
    pubs = {'angle': node.create_publisher(JointState, '/bacal/turntable/angle', RELIABLE),
            'face': node.create_publisher(UInt8, '/bacal/run/face', LATCHED)}

    def wait(predicate, timeout: float, what: str):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            executor.spin_once(timeout_sec=0.05)
            value = predicate()
            if value:
                return value
        pytest.fail(f'timed out after {timeout:g} s waiting for {what}')

    yield pubs, pictures, wait
    node.destroy_node()
    rclpy.try_shutdown(context=context)


def by_ns(picture: MarkerArray) -> dict[str, Marker]:
    return {m.ns: m for m in picture.markers}


def stand_file(tmp_path, **values) -> str:
    path = tmp_path / 'stand.yaml'
    path.write_text(yaml.safe_dump({'bacal_estimator': {'ros__parameters': values}}))
    return str(path)


def test_the_stand_is_drawn_at_the_table_angle_with_the_block_on_its_face(
        processes, executable, graph, tmp_path):
    pubs, pictures, wait = graph
    path = stand_file(tmp_path, gamma_deg=30.0, delta_arcsec=20.0, level_arcsec=[1.0, -1.0],
                      g_local_mps2=9.8192)
    processes.start('stand_view', [str(executable('bacal_bringup', 'stand_view')),
                                   '--ros-args', '-p', 'min_period_s:=0.05',
                                   '-p', f'stand_params_files:=[{path}]'])
    first = wait(lambda: pictures, 30.0, 'the first picture')[0]
    drawn = by_ns(first)
    assert drawn['title'].text == 'no table reading yet, no face mounted'
    assert all(m.header.frame_id == 'stand' for m in first.markers)
    assert drawn['block'].action == Marker.DELETE
    assert {ns for ns, m in drawn.items() if m.action == Marker.ADD} == \
        set(SHAPE_KEYS) - {'block', 'block_x', 'block_y', 'block_z'}

    pubs['face'].publish(UInt8(data=2))
    phi = math.radians(30.0)

    def turned():
        msg = JointState(name=['turntable'], position=[phi], velocity=[0.0])
        pubs['angle'].publish(msg)
        return [p for p in pictures if by_ns(p)['block'].action == Marker.ADD
                and '30.0000' in by_ns(p)['title'].text]
    picture = by_ns(wait(turned, 30.0, 'the block on face 2 at 30 deg')[-1])
    assert picture['title'].text == 'φ = 30.0000°, face 2 mounted'
    assert picture['face2'].color.r > picture['face1'].color.r   # the mounted face is orange
    C = block_attitude(phi, 2, Stand.from_report(gamma_deg=30.0, delta_arcsec=20.0,
                                                 level_arcsec=(1.0, -1.0), g_local_mps2=9.8))
    for k, axis in enumerate('xyz'):
        arrow = picture[f'block_{axis}']
        assert arrow.type == Marker.ARROW and len(arrow.points) == 2
        direction = np.array([arrow.points[1].x, arrow.points[1].y, arrow.points[1].z])
        np.testing.assert_allclose(direction / np.linalg.norm(direction), C[:, k], atol=1e-9)
    assert picture['bracket'].type == Marker.TRIANGLE_LIST
    assert len(picture['bracket'].points) % 3 == 0

    count = len(pictures)
    pubs['angle'].publish(JointState(name=['turntable'], position=[phi + 1e-6],
                                     velocity=[0.0]))
    later = time.monotonic() + 0.8
    wait(lambda: time.monotonic() > later, 5.0, 'a moment')
    assert len(pictures) == count, 'a turn below min_change_deg made a new picture'
    pubs['face'].publish(UInt8(data=0))
    gone = wait(lambda: [p for p in pictures[count:]
                         if by_ns(p)['block'].action == Marker.DELETE], 30.0, 'the block gone')
    assert by_ns(gone[-1])['title'].text == 'φ = 30.0001°, no face mounted'   # the latest


def test_a_bad_stand_file_ends_the_node_in_one_line(processes, executable, tmp_path):
    path = stand_file(tmp_path, gamma=30.0)
    result = processes.run('stand_view', [str(executable('bacal_bringup', 'stand_view')),
                                          '--ros-args', '-p', f'stand_params_files:=[{path}]'])
    assert result.returncode == 2
    assert 'stand_view: ' in result.stderr and 'unknown parameter(s) gamma' in result.stderr
    assert 'Traceback' not in result.stderr
