"""Static checks: flake8 at the ament settings, pure cores free of ROS, mypy on every module."""

from pathlib import Path
import subprocess
import sys

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent))
from test_layers import DRIVER_PACKAGES, MODULES  # noqa: E402, I100


def pure_modules() -> dict[str, Path]:
    """Return the pure cores by package: all of bacal_core, the drivers' modules but nodes."""
    return {name: path for name, path in MODULES.items()
            if name.startswith('bacal_core') or (name.split('.')[0] in DRIVER_PACKAGES
                                                 and not name.endswith('_node'))}


def test_flake8_at_ament_settings():
    paths = [p for p in ('ros2_ws/src', 'tests', 'bench', 'conftest.py') if (REPO / p).exists()]
    result = subprocess.run([sys.executable, '-m', 'flake8', '--config', str(REPO / '.flake8'),
                             *paths], cwd=REPO, capture_output=True, text=True)
    assert result.returncode == 0, result.stdout + result.stderr


def test_pure_modules_do_not_pull_in_ros():
    names = sorted(pure_modules())
    assert 'bacal_core.run.logic' in names and 'bacal_core.method.solver' in names
    code = ('import importlib, sys\n'
            'bad = []\n'
            f'for name in {names!r}:\n'
            '    importlib.import_module(name)\n'
            "    ros = sorted(m for m in sys.modules if m.split('.')[0] == 'rclpy'\n"
            "                 or m.split('.')[0].endswith('_msgs'))\n"
            '    if ros:\n'
            "        bad.append(f'{name}: {ros[:3]}')\n"
            '        break\n'
            'print(bad)\n')
    result = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == '[]', f'imports ROS transitively: {result.stdout}'


def test_mypy_on_every_module():
    files = [str(path.relative_to(REPO)) for path in MODULES.values()]
    result = subprocess.run([sys.executable, '-m', 'mypy', '--config-file',
                             str(REPO / 'mypy.ini'), *files],
                            cwd=REPO, capture_output=True, text=True)
    assert result.returncode == 0, result.stdout + result.stderr
