"""Tests of the run session: a child that dies stops the run with one clear line."""

import io
import sys

import pytest

from bacal_bringup.graph import NodeCommand
from bacal_bringup.progress import ProgressView
from bacal_bringup.session import RunSession, SessionError

pytestmark = pytest.mark.ros


def test_a_dying_child_ends_the_run_with_its_last_log_line(tmp_path, monkeypatch, ros_env):
    monkeypatch.setenv('ROS_DOMAIN_ID', ros_env['ROS_DOMAIN_ID'])
    script = tmp_path / 'crash.py'
    script.write_text('import sys, time\nprint("starting", flush=True)\ntime.sleep(0.5)\n'
                      'print("Traceback (most recent call last):")\n'
                      'print("KeyError: \'windows_dropped_gap\'", flush=True)\nsys.exit(3)\n')
    survivor = tmp_path / 'survivor.py'
    survivor.write_text('import time\ntime.sleep(60)\n')
    scripts = {'crash': script, 'survivor': survivor}
    out = tmp_path / 'run'
    view = ProgressView(io.StringIO(), tty=False)
    with pytest.raises(SessionError) as caught:
        with RunSession(out, view, lookup=lambda package, exe: scripts[exe]) as session:
            session.start(NodeCommand('survivor', 'pkg', 'survivor'))
            session.start(NodeCommand('accel', 'pkg', 'crash'))
            session.spin(20.0)
    message = str(caught.value)
    assert message == (f"accel exited with status 3: KeyError: 'windows_dropped_gap' "
                       f"(see {out / 'logs' / 'accel.log'}); every other process was stopped")
    assert '\n' not in message
    survivor_child = session.supervisor.get('survivor')
    assert survivor_child.returncode is not None, 'the other child was left running'


def test_a_restartable_child_is_restarted_with_its_restart_command(tmp_path, monkeypatch,
                                                                   ros_env):
    monkeypatch.setenv('ROS_DOMAIN_ID', ros_env['ROS_DOMAIN_ID'])
    script = tmp_path / 'recorder.py'
    script.write_text('import sys, time\nprint(sys.argv[1:], flush=True)\n'
                      'if "--restarted" not in sys.argv:\n    sys.exit(-9 % 256)\n'
                      'time.sleep(60)\n')
    out = tmp_path / 'run'
    stream = io.StringIO()
    with RunSession(out, ProgressView(stream, tty=False),
                    lookup=lambda package, exe: script) as session:
        session.start(NodeCommand('recorder', 'pkg', 'recorder', restart_parameters={}))
        child = session.supervisor.get('recorder')
        session.spin(3.0)
        assert child.returncode is None and child.restarts == 1
    assert stream.getvalue().splitlines()[0] == (
        f'warning: recorder exited with status 247; restarted (1 of 3, see '
        f'{out / "logs" / "recorder.log"})')
    assert "['--restarted']" in (out / 'logs' / 'recorder.log').read_text()


def test_a_child_dying_after_its_last_restart_ends_the_run(tmp_path, monkeypatch, ros_env):
    monkeypatch.setenv('ROS_DOMAIN_ID', ros_env['ROS_DOMAIN_ID'])
    script = tmp_path / 'recorder.py'
    script.write_text('import sys\nprint(sys.argv[1:], flush=True)\nsys.exit(3)\n')
    out = tmp_path / 'run'
    stream = io.StringIO()
    with pytest.raises(SessionError) as caught:
        with RunSession(out, ProgressView(stream, tty=False),
                        lookup=lambda package, exe: script) as session:
            session.start(NodeCommand('recorder', 'pkg', 'recorder', restart_parameters={},
                                      max_restarts=1))
            session.spin(20.0)
    assert str(caught.value).startswith("recorder exited with status 3: ['--restarted'] (see ")
    assert stream.getvalue().splitlines()[0].startswith(
        'warning: recorder exited with status 3; restarted (1 of 1, see ')


def test_outputs_are_listed_one_aligned_line_each(tmp_path, monkeypatch, ros_env):
    monkeypatch.setenv('ROS_DOMAIN_ID', ros_env['ROS_DOMAIN_ID'])
    out = tmp_path / 'run'
    stream = io.StringIO()
    with RunSession(out, ProgressView(stream, tty=False)) as session:
        session.list_outputs(out / 'report.html', truth=out / 'truth.yaml')
        session.list_outputs(out / 'report.html')
    labels = ('recording', 'calibration', 'report', 'truth', 'logs')
    paths = ('recording', 'calibration.yaml', 'report.html', 'truth.yaml', 'logs')
    lines = [f'  {label:12s} {out / path}' for label, path in zip(labels, paths)]
    assert stream.getvalue().splitlines() == lines + lines[:3] + lines[4:]


@pytest.fixture(autouse=True)
def python_scripts(monkeypatch):
    """Run the stand-in scripts with this interpreter (they are not executable files)."""
    import bacal_bringup.graph as graph

    def argv(self, lookup, restart=False):
        extra = ('--restarted',) if restart else ()
        return [sys.executable, str(lookup(self.package, self.executable)), *self.extra_args,
                *extra]
    monkeypatch.setattr(graph.NodeCommand, 'argv', argv)
