"""System test: the live Foxglove view of a demo, seen through Foxglove's own protocol client.

``./bacal demo --foxglove 127.0.0.1:PORT`` runs the short scenario while the npm client of
``tests/foxglove_client`` (``@foxglove/ws-protocol`` over ``ws``) subscribes to every channel and
decodes the CDR bytes with the advertised ``ros2msg`` schema (``@foxglove/rosmsg2-serialization``):
the table angle, the specific force, the status, the diagnostics and the plottable monitoring
topics must arrive with the schemas rosbag2 writes; ``./bacal play --foxglove`` serves the
demo's recording the same way. The server refuses to listen beyond loopback
unless a host is written out, and advertises no client publishing.
"""

import json
import math
import os
from pathlib import Path
import shutil
import signal
import socket
import subprocess
import sys
import time

import pytest

from bacal_bringup.foxglove_node import MAX_READVERTISE
from bacal_core.recording.schema import message_definition
from bacal_core.run import monitoring, topics
from bacal_core.run.status import RunStatus

sys.path.insert(0, str(Path(__file__).resolve().parent))
from run_checks import assert_calibrated  # noqa: E402, I100

pytestmark = [pytest.mark.ros, pytest.mark.slow]

REPO = Path(__file__).resolve().parents[1]
CLIENT = REPO / 'tests' / 'foxglove_client'
#: Half the demo's usual 60x: the test is about serving, and a loaded CI machine starves a 60x
#: graph with a Foxglove server and a client beside it (data then lost at the ptys).
SPEED = 30
#: Channel → ROS 2 type the server must advertise.
SERVED = {
    topics.ANGLE: 'sensor_msgs/msg/JointState',
    topics.SPECIFIC_FORCE: 'sensor_msgs/msg/Imu',
    topics.STATUS: 'std_msgs/msg/String',
    topics.DIAGNOSTICS: 'diagnostic_msgs/msg/DiagnosticArray',
}
#: The plottable monitoring topics (``sensor_msgs/JointState`` of named values).
PLOTTABLE = (topics.PROGRESS, topics.DWELL_STATS, topics.FIT, topics.ESTIMATE_PARAMETERS,
             topics.RESIDUALS_X, topics.RESIDUALS_Y, topics.RESIDUALS_Z)


@pytest.fixture(scope='module')
def client_script() -> Path:
    """Return the protocol client, installing its npm packages from the lock if missing."""
    if shutil.which('node') is None or shutil.which('npm') is None:
        pytest.skip('node and npm are needed for the Foxglove protocol client')
    if not (CLIENT / 'node_modules').is_dir():
        subprocess.run(['npm', 'ci', '--no-audit', '--no-fund'], cwd=CLIENT, check=True,
                       capture_output=True, timeout=300)
    return CLIENT / 'client.js'


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(('127.0.0.1', 0))
        return sock.getsockname()[1]


def listening_addresses(port: int) -> set[str]:
    """Return the local addresses (hex, as /proc/net/tcp* shows them) listening on ``port``."""
    found = set()
    for table in ('/proc/net/tcp', '/proc/net/tcp6'):
        for line in Path(table).read_text().splitlines()[1:]:
            local, state = line.split()[1], line.split()[3]
            address, hex_port = local.split(':')
            if state == '0A' and int(hex_port, 16) == port:
                found.add(address)
    return found


def wait_listening(port: int, proc: subprocess.Popen, timeout: float) -> set[str]:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and proc.poll() is None:
        addresses = listening_addresses(port)
        if addresses:
            return addresses
        time.sleep(0.2)
    raise AssertionError(f'nothing listened on port {port} within {timeout:g} s')


def stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGINT)
        proc.wait(30)


def test_demo_serves_every_topic_to_a_foxglove_client(tmp_path, ros_env, client_script):
    port = free_port()
    demo = subprocess.Popen([str(REPO / 'bacal'), 'demo', '--output', str(tmp_path / 'demo'),
                             '--scenario', 'short', '--speed', str(SPEED), '--timeout', '700',
                             '--foxglove', f'127.0.0.1:{port}'],
                            env=ros_env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, start_new_session=True)
    client = subprocess.Popen(['node', str(client_script), f'ws://127.0.0.1:{port}',
                               '--duration', '900', '--connect-timeout', '200'],
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                              start_new_session=True)
    try:
        assert wait_listening(port, demo, 200) == {'0100007F'}  # 127.0.0.1 only
        stdout, stderr = demo.communicate(timeout=780)
        seen, client_err = client.communicate(timeout=60)
    finally:
        stop(demo)
        stop(client)
    assert_calibrated(demo.returncode, tmp_path / 'demo' / 'calibration.yaml', stderr + stdout)
    assert f'Foxglove: open ws://127.0.0.1:{port}' in stdout
    assert client.returncode == 0, client_err
    report = json.loads(seen)
    assert report['connected']
    capabilities = report['serverInfo']['capabilities']
    assert 'clientPublish' not in capabilities and 'time' in capabilities
    channels, received = report['channels'], report['topics']
    for topic, type_name in SERVED.items():
        channel = channels[topic]
        assert (channel['encoding'], channel['schemaEncoding'], channel['schemaName']) == \
            ('cdr', 'ros2msg', type_name), topic
        assert channel['schema'] == message_definition(type_name), topic
        assert received[topic]['count'] > 0 and received[topic]['errors'] == 0, topic
    angle = received[topics.ANGLE]['last']
    assert len(angle['position']) == 1 and abs(angle['position'][0]) <= 2 * math.pi
    force = received[topics.SPECIFIC_FORCE]['last']['linear_acceleration']
    assert 0.9 * 9.80665 < math.hypot(force['x'], force['y'], force['z']) < 1.1 * 9.80665
    status = RunStatus.parse(received[topics.STATUS]['last']['data'])
    assert status.face in (0, 1, 2)
    for topic in PLOTTABLE:
        assert channels[topic]['schemaName'] == 'sensor_msgs/msg/JointState', topic
        assert received[topic]['count'] > 0 and received[topic]['errors'] == 0, topic
        last = received[topic]['last']
        assert len(last['name']) == len(last['position']) > 0, topic
    assert received[topics.PROGRESS]['last']['name'] == list(monitoring.PROGRESS_NAMES)
    assert received[topics.FIT]['last']['name'] == list(monitoring.FIT_NAMES)
    assert received[topics.ESTIMATE_PARAMETERS]['last']['name'][:3] == ['b_x', 'b_y', 'b_z']

    # the recording, played back and served by the player itself
    port = free_port()
    client = subprocess.Popen(['node', str(client_script), f'ws://127.0.0.1:{port}',
                               '--duration', '300', '--connect-timeout', '120'],
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                              start_new_session=True)
    try:
        play = subprocess.run([str(REPO / 'bacal'), 'play', str(tmp_path / 'demo' / 'recording'),
                               '--speed', '400', '--delay', '5', '--linger', '0',
                               '--foxglove', str(port)], env=ros_env, capture_output=True,
                              text=True, timeout=300)
        seen, client_err = client.communicate(timeout=60)
    finally:
        stop(client)
    assert play.returncode == 0, play.stderr
    report = json.loads(seen)
    assert 'clientPublish' not in report['serverInfo']['capabilities']
    for topic, type_name in SERVED.items():
        assert report['channels'][topic]['schema'] == message_definition(type_name), topic
        assert report['topics'][topic]['count'] > 0, topic
        assert report['topics'][topic]['errors'] == 0, topic


def foxglove_node(address: str, env: dict[str, str]) -> subprocess.Popen:
    from bacal_ros.host import installed_executable
    return subprocess.Popen([str(installed_executable('bacal_bringup', 'foxglove')),
                             '--ros-args', '-p', f"address:='{address}'"], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)


def test_the_server_listens_on_loopback_unless_a_host_is_written_out(ros_env):
    port = free_port()
    node = foxglove_node(str(port), ros_env)
    try:
        assert wait_listening(port, node, 60) == {'0100007F'}
    finally:
        stop(node)
    assert node.returncode == 0, node.stderr.read()
    for address in (f':{port}', f'*:{port}'):
        refused = foxglove_node(address, ros_env)
        _, stderr = refused.communicate(timeout=60)
        assert refused.returncode == 2, stderr
        assert stderr.strip().splitlines() == [
            f'foxglove: {address!r}: refusing to listen beyond loopback without an explicit '
            f'host; write 0.0.0.0:{port} (every interface) or the address of one interface, '
            f'or {port} alone for loopback']
        assert not listening_addresses(port)
    demo = subprocess.run([str(REPO / 'bacal'), 'demo', '--foxglove', f':{port}'], env=ros_env,
                          capture_output=True, text=True, timeout=120)
    assert demo.returncode == 2
    assert 'refusing to listen beyond loopback without an explicit host' in demo.stderr


REFUSAL_PROBE = """
import json, logging, sys, time
import rclpy
from rclpy.executors import SingleThreadedExecutor
from std_msgs.msg import String
from bacal_bringup.foxglove_node import MAX_READVERTISE, FoxgloveNode
from bacal_ros import qos
TOPIC = '/bacal/run/status'
rclpy.init(args=['--ros-args', '-p', "address:='127.0.0.1:%s'" % sys.argv[1]])
fox = FoxgloveNode()
talker = rclpy.create_node('talker')
pub = talker.create_publisher(String, TOPIC, qos.EVENTS)
talker.create_timer(0.05, lambda: pub.publish(String(data='x')))
executor = SingleThreadedExecutor()
executor.add_node(fox)
executor.add_node(talker)
def spin(seconds, until=lambda: False):
    end = time.monotonic() + seconds
    while time.monotonic() < end and not until():
        executor.spin_once(timeout_sec=0.05)
spin(60.0, lambda: TOPIC in fox.subscriptions_by_topic)
spin(1.0)
sdk = logging.getLogger('foxglove.websocket.connected_client')
refuse = 'Client 127.0.0.1:40000 attempted to subscribe to unknown channel: %d'
ids = [fox.channels[TOPIC].id()]
sdk.error(refuse, 999999)  # not a served channel: nothing to do
sdk.error('some other SDK complaint')
for _ in range(3):
    sdk.error(refuse, fox.channels[TOPIC].id())
    spin(1.0)
    ids.append(fox.channels[TOPIC].id())
spin(1.0)
repaired = fox.readvertised[TOPIC]
fox.readvertised[TOPIC] = MAX_READVERTISE
capped = fox.channels[TOPIC].id()
sdk.error(refuse, capped)
spin(1.0)
print(json.dumps({'ids': ids, 'repaired': repaired, 'capped': capped,
                  'after': fox.channels[TOPIC].id()}), flush=True)
fox.close()
"""


def test_a_subscription_the_server_refused_is_advertised_anew(tmp_path, ros_env, client_script):
    # foxglove-sdk advertises a new channel before it registers it for the client: a client
    # quick enough is refused ('Unknown channel ID'), which the node must repair
    port = free_port()
    probe = subprocess.Popen([sys.executable, '-c', REFUSAL_PROBE, str(port)], env=ros_env,
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                             start_new_session=True)
    client = subprocess.Popen(['node', str(client_script), f'ws://127.0.0.1:{port}',
                               '--duration', '120', '--connect-timeout', '60'],
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                              start_new_session=True)
    try:
        out, err = probe.communicate(timeout=120)
        seen, client_err = client.communicate(timeout=60)
    finally:
        stop(probe)
        stop(client)
    assert probe.returncode == 0, err
    result = json.loads(out)
    ids = result['ids']
    # each refusal advertised the topic anew under a new id; a real refusal (the client quicker
    # than the server's registration: it happens here) may add some between the injected ones
    assert len(set(ids)) == 4 and ids == sorted(ids), ids
    assert 3 <= result['repaired'] <= MAX_READVERTISE, result
    assert 'some other SDK complaint' in err
    assert err.count(f'{topics.STATUS}: 127.0.0.1:') == result['repaired'], err
    # past the limit the refusal is only reported
    assert result['after'] == result['capped'], result
    assert f'{topics.STATUS}: the server refused the subscription of 127.0.0.1:40000 to ' \
           f'channel {result["capped"]} again; advertised {MAX_READVERTISE} times already' in err
    status = json.loads(seen)['topics'][topics.STATUS]
    assert client.returncode == 0, client_err
    # the client followed every advertisement and receives under the last one
    assert set(ids) <= set(status['ids']) and status['ids'][-1] == ids[-1], (status, ids)
    assert status['counts'][-1] > 0, status
