"""The installed ``turntable_driver`` as a process against a table emulator on a pty.

The emulator is the device side of :mod:`bacal_turntable.scpi` in a thread of the test
process, behind a symlink that stands for the stand's serial port (so a "new" port can appear
at the same path). Topics are read by an rclpy node of the test's own context.
"""

import ast
import math
import os
from pathlib import Path
import re
import select
import signal
import threading
import time
import tty

from ament_index_python.packages import get_package_share_directory
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray
from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState, GetState
import pytest
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64
import yaml

from bacal_turntable import scpi
from bacal_turntable.turntable_node import PARAMETERS

pytestmark = pytest.mark.ros

IDENTITY = scpi.Identity('BACAL', 'VT-1 emulator', 'SN-0042', '1.0')
HALF_LSB_DEG = scpi.ANGLE_RESOLUTION_DEG / 2 * 1.001


class TableEmulator:
    """A rotary table speaking ``bacal-scpi/1`` on a pty whose slave ``link`` points to."""

    def __init__(self, link: Path, *, motorised: bool, angle_deg: float,
                 rate_deg_s: float = 30.0) -> None:
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)
        staged = link.with_name(link.name + '.new')
        staged.unlink(missing_ok=True)
        staged.symlink_to(os.ttyname(self.slave))
        os.replace(staged, link)
        self.motorised = motorised
        self.angle_deg = angle_deg
        self.target_deg = angle_deg
        self.rate_deg_s = rate_deg_s
        self.silent = False
        self.refuse_moves = False
        self.injected: list[bytes | None] = []
        self.commands: list[scpi.Command] = []
        self.lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def set_angle(self, angle_deg: float) -> None:
        with self.lock:
            self.angle_deg = self.target_deg = angle_deg

    def requests(self) -> list[scpi.Request]:
        with self.lock:
            return [c.request for c in self.commands]

    def close(self) -> None:
        self._stop.set()
        self._thread.join(5)
        os.close(self.master)
        os.close(self.slave)

    def _velocity(self) -> float:
        if self.target_deg == self.angle_deg:
            return 0.0
        return math.copysign(self.rate_deg_s, self.target_deg - self.angle_deg)

    def _advance(self, dt: float) -> None:
        with self.lock:
            step = self.target_deg - self.angle_deg
            if abs(step) <= self.rate_deg_s * dt:
                self.angle_deg = self.target_deg
            else:
                self.angle_deg += math.copysign(self.rate_deg_s * dt, step)

    def _status(self) -> scpi.Status:
        return scpi.Status(moving=self._velocity() != 0.0, motorised=self.motorised,
                           remote=self.motorised)

    def _reply(self, line: bytes) -> bytes:
        try:
            command = scpi.parse_command(line)
        except scpi.CommandError as exc:
            return scpi.format_error(exc.code, exc.text)
        R = scpi.Request
        with self.lock:
            self.commands.append(command)
            if command.request is R.IDENTIFY:
                return scpi.format_identity(IDENTITY)
            if command.request is R.MEASURE and self.injected:
                injected = self.injected.pop(0)
                if injected is not None:
                    return injected
            if command.request is R.MEASURE:
                return scpi.format_measurement(scpi.Measurement(
                    self.angle_deg, self._velocity(), self._status()))
            if command.request is R.STATUS:
                return scpi.format_status(self._status())
            if command.request is R.MOVE and self.refuse_moves:
                return scpi.format_error(scpi.SETTINGS_CONFLICT,
                                         'Settings conflict; drive interlock open')
            if command.request is R.MOVE and not self.motorised:
                return scpi.format_error(scpi.SETTINGS_CONFLICT,
                                         'Settings conflict; manual table')
            if command.request is R.MOVE:
                self.target_deg = command.angle_deg
            elif command.request in (R.STOP, R.RESET):
                self.target_deg = self.angle_deg
            else:
                return scpi.format_error(scpi.UNDEFINED_HEADER, 'Undefined header')
            return scpi.format_ack()

    def _run(self) -> None:
        splitter = scpi.LineSplitter(scpi.MAX_LINE)
        last = time.monotonic()
        while not self._stop.is_set():
            readable, _, _ = select.select([self.master], [], [], 0.01)
            now = time.monotonic()
            self._advance(now - last)
            last = now
            if not readable:
                continue
            splitter.feed(os.read(self.master, 4096))
            while (line := splitter.pop()) is not None:
                reply = self._reply(line)
                if not self.silent:
                    os.write(self.master, reply)


class Graph:
    """Subscriber to the driver's topics and publisher of targets, in the test process."""

    def __init__(self, domain_id: int) -> None:
        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = rclpy.create_node('turntable_test', context=self.context)
        self.angles: list[JointState] = []
        self.diagnostics: dict[str, str] = {}
        self.diagnostic_level = b''
        self.node.create_subscription(JointState, '/bacal/turntable/angle',
                                      self.angles.append, 10)
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self._on_diag, 10)
        self.target = self.node.create_publisher(
            Float64, '/bacal/turntable/target',
            QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE))
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._thread = threading.Thread(target=self.executor.spin, daemon=True)
        self._thread.start()

    def _on_diag(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            if status.name == 'turntable_driver: turntable link':
                self.diagnostics = {kv.key: kv.value for kv in status.values}
                self.diagnostic_level = status.level

    def latest_deg(self) -> float:
        """Return the last angle received, deg; NaN (never near a value) before the first."""
        return math.degrees(self.angles[-1].position[0]) if self.angles else math.nan

    def call(self, srv_type, name: str, request, timeout: float = 10.0):
        client = self.node.create_client(srv_type, name)
        assert client.wait_for_service(timeout_sec=timeout), f'no service {name}'
        future = client.call_async(request)
        deadline = time.monotonic() + timeout
        while not future.done():
            assert time.monotonic() < deadline, f'no reply from {name}'
            time.sleep(0.02)
        return future.result()

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)
        self._thread.join(5)


@pytest.fixture
def graph(ros_domain_id):
    g = Graph(ros_domain_id)
    yield g
    g.close()


@pytest.fixture
def port_link(tmp_path):
    return tmp_path / 'ttyTABLE'


@pytest.fixture
def emulators():
    made: list[TableEmulator] = []

    def make(link: Path, **kwargs) -> TableEmulator:
        emulator = TableEmulator(link, **kwargs)
        made.append(emulator)
        return emulator

    yield make
    for emulator in made:
        if not emulator._stop.is_set():
            emulator.close()


def start_driver(processes, executable, port: Path | str, *extra: str, autostart: bool = True):
    argv = [str(executable('bacal_turntable', 'turntable_driver')), '--ros-args',
            '-p', f'port:={port}', '-p', f'autostart:={str(autostart).lower()}',
            '-p', 'poll_rate_hz:=25.0', '-p', 'reconnect_min_s:=0.2',
            '-p', 'reconnect_max_s:=1.0', '-p', 'diagnostics_period_s:=0.2']
    for item in extra:
        argv += ['-p', item]
    return processes.start('turntable_driver', argv)


def test_published_angle_tracks_the_table_within_its_resolution(
        processes, executable, wait_for, graph, port_link, emulators):
    table = emulators(port_link, motorised=False, angle_deg=12.3456789012)
    start_driver(processes, executable, port_link)
    wait_for(lambda: graph.angles, 20, what='a first angle')
    first = graph.angles[-1]
    assert list(first.name) == ['turntable']
    assert abs(math.degrees(first.position[0]) - 12.3456789012) <= HALF_LSB_DEG
    assert first.velocity[0] == 0.0
    assert first.header.stamp.sec > 0
    for angle in (-33.3333333333, 0.0000000049, 179.9999999951):
        table.set_angle(angle)
        wait_for(lambda: abs(graph.latest_deg() - angle) <= HALF_LSB_DEG, 5,
                 what=f'the published angle to reach {angle} deg')
    wait_for(lambda: graph.diagnostics.get('readings', '0') != '0', 5, what='diagnostics')
    diag = graph.diagnostics
    assert (diag['maker'], diag['model'], diag['serial'], diag['firmware']) == (
        'BACAL', 'VT-1 emulator', 'SN-0042', '1.0')
    assert diag['state'] == 'connected' and diag['motorised'] == 'false'
    assert graph.diagnostic_level == b'\x00'
    assert float(diag['angle_resolution_arcsec']) <= 0.01


def test_move_drives_a_motorised_table_to_the_target(
        processes, executable, wait_for, graph, port_link, emulators):
    table = emulators(port_link, motorised=True, angle_deg=0.0, rate_deg_s=40.0)
    start_driver(processes, executable, port_link)
    wait_for(lambda: graph.diagnostics.get('motorised') == 'true', 20, what='a motorised link')
    wait_for(lambda: graph.node.count_subscribers('/bacal/turntable/target'), 5,
             what='the target subscription')
    target_rad = math.radians(-15.0)
    graph.target.publish(Float64(data=target_rad))
    wait_for(lambda: any(abs(m.velocity[0]) > 0 for m in graph.angles), 5, what='motion')
    moving = next(m for m in graph.angles if abs(m.velocity[0]) > 0)
    assert moving.velocity[0] == pytest.approx(math.radians(-40.0))
    wait_for(lambda: abs(graph.latest_deg() + 15.0) <= HALF_LSB_DEG
             and graph.angles[-1].velocity[0] == 0.0, 5, what='arrival at -15 deg')
    assert scpi.Request.MOVE in table.requests()
    wait_for(lambda: graph.diagnostics.get('targets_accepted') == '1', 5, what='the count')
    assert graph.diagnostics['targets_rejected'] == '0'


def test_move_is_refused_for_a_manual_table_and_counted(
        processes, executable, wait_for, graph, port_link, emulators):
    table = emulators(port_link, motorised=False, angle_deg=5.0)
    start_driver(processes, executable, port_link)
    wait_for(lambda: graph.diagnostics.get('motorised') == 'false', 20, what='a manual link')
    wait_for(lambda: graph.node.count_subscribers('/bacal/turntable/target'), 5,
             what='the target subscription')
    graph.target.publish(Float64(data=0.5))
    wait_for(lambda: graph.diagnostics.get('targets_rejected') == '1', 5, what='the rejection')
    assert 'the table is manual' in graph.diagnostics['last_rejection']
    assert scpi.Request.MOVE not in table.requests()
    assert abs(graph.latest_deg() - 5.0) <= HALF_LSB_DEG
    graph.target.publish(Float64(data=math.nan))
    wait_for(lambda: graph.diagnostics.get('targets_rejected') == '2', 5, what='the NaN')
    assert 'nan rad is not a finite angle' in graph.diagnostics['last_rejection']


@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM])
def test_a_signal_while_targets_pour_in_ends_the_driver_cleanly(
        processes, executable, wait_for, graph, port_link, emulators, sig):
    # rclpy.init's handlers raised KeyboardInterrupt inside take_message or shut the context
    # down under a poll; the race is likeliest while messages arrive, so flood the target topic
    # (refused: manual table) and signal a fresh driver at another moment each time.
    emulators(port_link, motorised=False, angle_deg=5.0)
    flooding = threading.Event()

    def flood() -> None:
        while not flooding.is_set():
            graph.target.publish(Float64(data=0.25))
            time.sleep(0.0005)

    flooder = threading.Thread(target=flood, daemon=True)
    flooder.start()
    try:
        for attempt in range(3):
            graph.diagnostics = {}
            proc = start_driver(processes, executable, port_link, 'poll_rate_hz:=200.0')
            wait_for(lambda: int(graph.diagnostics.get('targets_rejected', '0')) > 10, 20,
                     what=f'attempt {attempt}: rejected targets')
            time.sleep(0.2 + 0.15 * attempt)
            os.killpg(proc.pid, sig)
            code = proc.wait(20)
            log = processes.log('turntable_driver')
            assert code == 0, f'attempt {attempt}: status {code}\n{log[-3000:]}'
            assert 'Traceback' not in log, f'attempt {attempt}:\n{log[-3000:]}'
    finally:
        flooding.set()
        flooder.join(5)


def test_a_move_the_device_refuses_is_counted_with_its_error(
        processes, executable, wait_for, graph, port_link, emulators):
    table = emulators(port_link, motorised=True, angle_deg=0.0)
    table.refuse_moves = True
    start_driver(processes, executable, port_link)
    wait_for(lambda: graph.diagnostics.get('motorised') == 'true', 20, what='a motorised link')
    wait_for(lambda: graph.node.count_subscribers('/bacal/turntable/target'), 5,
             what='the target subscription')
    graph.target.publish(Float64(data=0.25))
    wait_for(lambda: graph.diagnostics.get('targets_rejected') == '1', 5, what='the rejection')
    assert ('the table refused MOVE: device error -221: Settings conflict; drive interlock open'
            in graph.diagnostics['last_rejection'])
    assert graph.diagnostics['state'] == 'connected'
    assert graph.diagnostics['targets_accepted'] == '0'


def test_a_closed_port_is_reopened_with_backoff_and_counted(
        processes, executable, wait_for, graph, port_link, emulators):
    first = emulators(port_link, motorised=False, angle_deg=10.0)
    start_driver(processes, executable, port_link)
    wait_for(lambda: graph.diagnostics.get('readings', '0') != '0', 20, what='a first link')
    first.close()
    wait_for(lambda: graph.diagnostics.get('state') == 'down', 5, what='the link to drop')
    assert graph.diagnostic_level == b'\x02'
    time.sleep(1.0)
    assert int(graph.diagnostics['open_failures']) >= 1
    emulators(port_link, motorised=False, angle_deg=-20.0)
    wait_for(lambda: abs(graph.latest_deg() + 20.0) <= HALF_LSB_DEG, 10,
             what='readings from the new port')
    wait_for(lambda: graph.diagnostics.get('reconnects') == '1', 5, what='the reconnect count')
    diag = graph.diagnostics
    assert diag['state'] == 'connected' and diag['link_drops'] == '1'
    assert int(diag['errors_port']) >= 1
    assert processes.procs[0][1].poll() is None


def test_a_silent_device_times_out_drops_and_comes_back(
        processes, executable, wait_for, graph, port_link, emulators):
    table = emulators(port_link, motorised=False, angle_deg=1.0)
    start_driver(processes, executable, port_link, 'timeout_s:=0.05', 'max_failures:=2')
    wait_for(lambda: graph.diagnostics.get('readings', '0') != '0' and graph.angles, 20,
             what='a first link and angle')
    table.silent = True
    wait_for(lambda: graph.diagnostics.get('state') == 'down', 5, what='the link to drop')
    assert int(graph.diagnostics['errors_timeout']) >= 2
    table.set_angle(2.0)
    table.silent = False
    wait_for(lambda: abs(graph.latest_deg() - 2.0) <= HALF_LSB_DEG, 10, what='recovery')
    wait_for(lambda: graph.diagnostics.get('reconnects') == '1', 5, what='the reconnect count')


def test_bad_replies_are_counted_by_kind_and_sporadic_ones_keep_the_link(
        processes, executable, wait_for, graph, port_link, emulators):
    table = emulators(port_link, motorised=False, angle_deg=1.0)
    start_driver(processes, executable, port_link)
    wait_for(lambda: graph.diagnostics.get('readings', '0') != '0', 20, what='a first link')
    with table.lock:
        table.injected = [b'\xff+1.0,+0.0,0\n', None, b'ERR -100,"Command error; busy"\n',
                          None, b'+1.0,+0.0\n', None, b'OK\n', None]
    wait_for(lambda: not table.injected, 5, what='the injected replies to be used')
    wait_for(lambda: graph.diagnostics.get('errors_reply') == '3', 5, what='the counts')
    diag = graph.diagnostics
    assert (diag['errors_device'], diag['errors_timeout'], diag['errors_port']) == ('1', '0', '0')
    assert diag['state'] == 'connected' and diag['link_drops'] == '0'
    assert 'MEAS? got an acknowledgement (OK)' in diag['last_error']


def test_lifecycle_transitions_over_change_state(
        processes, executable, wait_for, graph, port_link, emulators):
    table = emulators(port_link, motorised=False, angle_deg=3.0)
    start_driver(processes, executable, port_link, autostart=False)
    state = graph.call(GetState, '/turntable_driver/get_state', GetState.Request())
    assert state.current_state.label == 'unconfigured'
    reply = graph.call(ChangeState, '/turntable_driver/change_state',
                       ChangeState.Request(transition=Transition(
                           id=Transition.TRANSITION_CONFIGURE)))
    assert reply.success
    wait_for(lambda: graph.diagnostics.get('state') == 'connected', 5, what='the link')
    time.sleep(0.5)
    assert graph.angles == [] and graph.diagnostics['active'] == 'false'
    reply = graph.call(ChangeState, '/turntable_driver/change_state',
                       ChangeState.Request(transition=Transition(
                           id=Transition.TRANSITION_ACTIVATE)))
    assert reply.success
    wait_for(lambda: graph.angles, 5, what='angles after activate')
    reply = graph.call(ChangeState, '/turntable_driver/change_state',
                       ChangeState.Request(transition=Transition(
                           id=Transition.TRANSITION_DEACTIVATE)))
    assert reply.success
    time.sleep(0.3)
    count = len(graph.angles)
    time.sleep(0.5)
    assert len(graph.angles) == count
    for transition in (Transition.TRANSITION_CLEANUP, Transition.TRANSITION_CONFIGURE):
        reply = graph.call(ChangeState, '/turntable_driver/change_state',
                           ChangeState.Request(transition=Transition(id=transition)))
        assert reply.success
    assert table.requests().count(scpi.Request.IDENTIFY) == 2
    state = graph.call(GetState, '/turntable_driver/get_state', GetState.Request())
    assert state.current_state.label == 'inactive'


def test_missing_port_parameter_fails_autostart_with_a_clear_line(processes, executable):
    result = processes.run('turntable_driver', [
        str(executable('bacal_turntable', 'turntable_driver')), '--ros-args',
        '-p', 'autostart:=true'], timeout=30)
    assert result.returncode == 1
    assert 'configure failed: port is empty' in result.stderr + result.stdout
    assert 'Traceback' not in result.stderr


@pytest.mark.parametrize('assignment, message', [
    ('poll_rate_hz:=5000.0', r'poll_rate_hz out of range Min: 0.1, Max: 1000.0, value: 5000.0'),
    ('poll_rate_hz:=20', r"parameter 'poll_rate_hz' to '20' of type 'INTEGER', expecting type"),
])
def test_bad_parameter_values_exit_with_one_clear_line(processes, executable, port_link,
                                                       assignment, message):
    result = processes.run('turntable_driver', [
        str(executable('bacal_turntable', 'turntable_driver')), '--ros-args',
        '-p', f'port:={port_link}', '-p', assignment, '-p', 'autostart:=true'], timeout=30)
    assert result.returncode == 2
    assert result.stderr.startswith('turntable_driver: ')
    assert re.search(message, result.stderr)
    assert 'Traceback' not in result.stderr


def test_unknown_protocol_fails_autostart_with_the_known_ones(processes, executable, port_link):
    result = processes.run('turntable_driver', [
        str(executable('bacal_turntable', 'turntable_driver')), '--ros-args',
        '-p', f'port:={port_link}', '-p', 'protocol:=nope/9', '-p', 'autostart:=true'],
        timeout=30)
    assert result.returncode == 1
    assert ("protocol 'nope/9' is not a known turntable dialect (known: bacal-display/1, "
            'bacal-scpi/1)') in result.stderr + result.stdout


def test_stamps_follow_sim_time_when_use_sim_time_is_set(
        processes, executable, wait_for, graph, port_link, emulators):
    emulators(port_link, motorised=False, angle_deg=7.0)
    clock = graph.node.create_publisher(Clock, '/clock', 10)
    stop = threading.Event()
    sim_start = 5000.0

    def tick() -> None:
        t = sim_start
        while not stop.is_set():
            clock.publish(Clock(clock=Time(sec=int(t), nanosec=int(round(t % 1 * 1e9)))))
            t += 0.01
            time.sleep(0.01)

    ticker = threading.Thread(target=tick, daemon=True)
    ticker.start()
    try:
        start_driver(processes, executable, port_link, 'use_sim_time:=true')
        wait_for(lambda: len(graph.angles) >= 5, 20, what='angles on sim time')
    finally:
        stop.set()
        ticker.join(5)
    stamps = [m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 for m in graph.angles]
    assert all(sim_start <= s < sim_start + 100.0 for s in stamps), stamps[:5]
    assert stamps == sorted(stamps)


def test_no_reading_is_published_under_sim_time_before_a_clock_arrives(
        processes, executable, wait_for, graph, port_link, emulators):
    emulators(port_link, motorised=False, angle_deg=7.0)
    start_driver(processes, executable, port_link, 'use_sim_time:=true')
    wait_for(lambda: graph.diagnostics.get('state') == 'connected', 20, what='the link')
    time.sleep(1.0)
    assert graph.angles == []
    assert graph.diagnostics['active'] == 'true'


def test_the_shipped_config_is_accepted_and_documents_every_parameter(
        processes, executable, wait_for, graph, port_link, emulators):
    config = Path(get_package_share_directory('bacal_turntable')) / 'config' / 'turntable.yaml'
    text = config.read_text()
    values = yaml.safe_load(text)['turntable_driver']['ros__parameters']
    assert set(values) == {spec.name for spec in PARAMETERS}
    assert {k: v for k, v in values.items() if k != 'port'} == {
        spec.name: spec.default for spec in PARAMETERS if spec.name != 'port'}
    lines = text.splitlines()
    for i, line in enumerate(lines):
        if line.strip().split(':')[0] in values:
            assert lines[i - 1].strip().startswith('#'), f'no comment above {line!r}'
    emulators(port_link, motorised=False, angle_deg=4.0)
    processes.start('turntable_driver', [
        str(executable('bacal_turntable', 'turntable_driver')), '--ros-args',
        '--params-file', str(config), '-p', f'port:={port_link}', '-p', 'autostart:=true'])
    wait_for(lambda: graph.angles, 20, what='angles with the shipped config')
    assert abs(graph.latest_deg() - 4.0) <= HALF_LSB_DEG


def test_the_launch_file_compiles():
    path = Path(get_package_share_directory('bacal_turntable')) / 'launch' / 'turntable.launch.py'
    tree = ast.parse(path.read_text(), str(path))
    compile(tree, str(path), 'exec')
    names = {node.name for node in tree.body if isinstance(node, ast.FunctionDef)}
    assert 'generate_launch_description' in names


def test_the_driver_publishes_the_operator_readings_and_holds_the_last(
        tmp_path, processes, executable, wait_for, ros_domain_id):
    """bacal-display/1: the lines typed into the port are the readings; nothing is sent."""
    master, slave = os.openpty()
    tty.setraw(slave)
    link = tmp_path / 'operator'
    link.symlink_to(os.ttyname(slave))
    graph = Graph(ros_domain_id)
    try:
        start_driver(processes, executable, link, 'protocol:=bacal-display/1')
        wait_for(lambda: graph.diagnostics.get('state') == 'connected', 20, what='the link')
        time.sleep(0.5)
        assert graph.angles == []  # nothing before the first reading
        os.write(master, b'10 00 00.0\n')
        wait_for(lambda: graph.angles, 20, what='the first reading')
        assert math.degrees(graph.angles[0].position[0]) == pytest.approx(10.0)
        assert graph.angles[0].velocity[0] == 0.0
        wait_for(lambda: len(graph.angles) > 5, 5, what='the held reading')
        held = graph.angles[-1]
        assert math.degrees(held.position[0]) == pytest.approx(10.0)
        assert math.isnan(held.velocity[0])
        os.write(master, b'-20.5\n')
        wait_for(lambda: abs(graph.latest_deg() + 20.5) < 1e-9, 5, what='the second reading')
        fresh = [m for m in graph.angles if not math.isnan(m.velocity[0])]
        assert [round(math.degrees(m.position[0]), 6) for m in fresh] == [10.0, -20.5]
        os.write(master, b'oops\n')
        wait_for(lambda: graph.diagnostics.get('errors_reply') == '1', 5, what='the bad line')
        diag = graph.diagnostics
        assert diag['model'] == 'display-only goniometer' and diag['motorised'] == 'false'
        assert diag['readings'] == '2' and diag['state'] == 'connected'
        graph.target.publish(Float64(data=0.5))
        wait_for(lambda: graph.diagnostics.get('targets_rejected') == '1', 5, what='a refusal')
        assert 'read by the operator' in graph.diagnostics['last_rejection']
    finally:
        graph.close()
        os.close(master)
        os.close(slave)
