"""Exit statuses of `run_node`, each node a process of its own (signals reach only it)."""

import os
from pathlib import Path
import signal
import subprocess
import sys
import textwrap

import pytest

pytestmark = pytest.mark.ros

#: A node for each case; its first stdout line, ``ready``, says it spins.
SCRIPT = textwrap.dedent("""
    import sys

    from rclpy.lifecycle import LifecycleNode, TransitionCallbackReturn
    from rclpy.node import Node

    from bacal_core.spec import ParameterSpec
    from bacal_ros.main import autostart, run_node
    from bacal_ros.params import declare

    RATE = ParameterSpec('rate_hz', 'double', 1.0, 'tick rate', unit='Hz', low=0.5, high=50.0)
    MODE = ParameterSpec('mode', 'string', 'spin', 'what the node does',
                         choices=('spin', 'finish'))


    class Ticker(Node):
        def __init__(self):
            super().__init__('ticker')
            self.values = declare(self, (RATE, MODE))
            self.ticks = 0
            self.create_timer(1.0 / self.values['rate_hz'], self._tick)
            print('ready', flush=True)

        def _tick(self):
            self.ticks += 1


    class Failing(LifecycleNode):
        def __init__(self):
            super().__init__('failing')

        def on_configure(self, state):
            self.get_logger().error('cannot open the port')
            return TransitionCallbackReturn.FAILURE


    case, argv = sys.argv[1], sys.argv[2:]
    if case == 'autostart':
        sys.exit(run_node('failing', Failing, argv, start=autostart))
    if case == 'finish':
        sys.exit(run_node('ticker', Ticker, argv, done=lambda node: node.ticks >= 3,
                          status=lambda node: 3))
    sys.exit(run_node('ticker', Ticker, argv, signal_status=int(case)))
""")


@pytest.fixture
def script(tmp_path: Path) -> Path:
    path = tmp_path / 'node.py'
    path.write_text(SCRIPT)
    return path


def _run(script: Path, env: dict[str, str], case: str, *ros_args: str
         ) -> subprocess.CompletedProcess:
    argv = [sys.executable, str(script), case, *(('--ros-args', *ros_args) if ros_args else ())]
    return subprocess.run(argv, env=env, capture_output=True, text=True, timeout=60)


@pytest.mark.parametrize('sig,signal_status', [(signal.SIGINT, 0), (signal.SIGTERM, 0),
                                               (signal.SIGINT, 130)])
def test_a_signal_ends_the_spin_loop_with_the_signal_status(script, ros_env, sig,
                                                            signal_status):
    proc = subprocess.Popen([sys.executable, str(script), str(signal_status)], env=ros_env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    try:
        assert proc.stdout.readline() == 'ready\n', proc.stderr.read()
        os.kill(proc.pid, sig)
        _, stderr = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == signal_status, stderr
    assert f'{signal.Signals(sig).name} received: stopping' in stderr
    assert 'Traceback' not in stderr


def test_a_node_that_finishes_exits_with_its_status(script, ros_env):
    result = _run(script, ros_env, 'finish', '-p', 'rate_hz:=20.0')
    assert result.returncode == 3, result.stderr
    assert 'Traceback' not in result.stderr


@pytest.mark.parametrize('override,problem', [
    ('rate_hz:=100.0', 'rate_hz out of range'),
    ('rate_hz:=5', "'rate_hz' to '5' of type 'INTEGER', expecting type 'DOUBLE'"),
    ('mode:=fly', "mode must be one of spin, finish, got 'fly'"),
])
def test_a_bad_parameter_is_status_2_and_one_line_naming_it(script, ros_env, override,
                                                            problem):
    result = _run(script, ros_env, '0', '-p', override)
    assert result.returncode == 2, result.stderr
    assert result.stderr.count('\n') == 1 and result.stderr.startswith('ticker: '), \
        result.stderr
    assert problem in result.stderr
    assert result.stdout == ''


def test_a_failed_autostart_is_status_1(script, ros_env):
    result = _run(script, ros_env, 'autostart')
    assert result.returncode == 1, result.stderr
    assert 'cannot open the port' in result.stderr
    assert 'autostart: configure failed, see above' in result.stderr
    assert 'Traceback' not in result.stderr
