"""Front-door failures of the demo: one clear line on stderr, status 1, nothing started."""

import subprocess


def run_demo(executable, env, *args):
    return subprocess.run([str(executable('bacal_bringup', 'demo')), *args], env=env,
                          capture_output=True, text=True, timeout=60)


def test_an_existing_recording_is_never_overwritten(tmp_path, executable, ros_env):
    (tmp_path / 'recording').mkdir()
    result = run_demo(executable, ros_env, '--output', str(tmp_path))
    assert result.returncode == 1
    assert result.stderr == (f'demo: {tmp_path / "recording"} exists already; choose another '
                             '--output or remove it\n')
    assert not (tmp_path / 'logs').exists()


def test_an_unknown_scenario_names_the_file(tmp_path, executable, ros_env):
    result = run_demo(executable, ros_env, '--output', str(tmp_path / 'out'), '--scenario',
                      'no_such_scenario')
    assert result.returncode == 1
    assert result.stderr.startswith('demo: scenario ') and result.stderr.endswith(
        'scenarios/no_such_scenario.yaml does not exist\n')


def test_speed_must_be_positive(tmp_path, executable, ros_env):
    result = run_demo(executable, ros_env, '--speed', '0')
    assert result.returncode == 2
    assert 'demo: error: --speed must be > 0, got 0' in result.stderr
