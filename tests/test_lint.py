"""Static checks: flake8 at the ament settings, pure cores free of rclpy, mypy on pure modules."""

from pathlib import Path
import re
import subprocess
import sys

REPO = Path(__file__).resolve().parents[1]
SRC = REPO / 'ros2_ws' / 'src'
ROS_IMPORT = re.compile(r'^\s*(import rclpy|from rclpy\b)', re.MULTILINE)


def package_modules() -> list[Path]:
    return sorted(p for p in SRC.glob('*/*/*.py') if p.parent.name == p.parent.parent.name)


def pure_modules() -> list[Path]:
    """Package modules that import no rclpy themselves: the pure cores."""
    return [p for p in package_modules() if not ROS_IMPORT.search(p.read_text())]


def test_flake8_at_ament_settings():
    paths = [p for p in ('ros2_ws/src', 'tests', 'bench', 'conftest.py') if (REPO / p).exists()]
    result = subprocess.run([sys.executable, '-m', 'flake8', '--config', str(REPO / '.flake8'),
                             *paths], cwd=REPO, capture_output=True, text=True)
    assert result.returncode == 0, result.stdout + result.stderr


def test_pure_modules_do_not_pull_in_rclpy():
    names = [p.parent.name if p.stem == '__init__' else f'{p.parent.name}.{p.stem}'
             for p in pure_modules()]
    assert names, 'no pure module found'
    code = ('import importlib, sys\n'
            'bad = []\n'
            f'for name in {names!r}:\n'
            '    importlib.import_module(name)\n'
            "    if 'rclpy' in sys.modules:\n"
            '        bad.append(name)\n'
            '        break\n'
            'print(bad)\n')
    result = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == '[]', f'imports rclpy transitively: {result.stdout}'


def test_mypy_on_pure_modules():
    files = [str(p.relative_to(REPO)) for p in pure_modules()]
    result = subprocess.run([sys.executable, '-m', 'mypy', '--config-file',
                             str(REPO / 'mypy.ini'), *files],
                            cwd=REPO, capture_output=True, text=True)
    assert result.returncode == 0, result.stdout + result.stderr
