"""Packaging checks that ros2cli would otherwise do: executables, data files, launch files."""

import ast
import os
from pathlib import Path
import re
import xml.etree.ElementTree as ET

from ament_index_python.packages import get_package_prefix, get_package_share_directory
import pytest

REPO = Path(__file__).resolve().parents[1]
SRC = REPO / 'ros2_ws' / 'src'
PACKAGES = sorted(p.name for p in SRC.iterdir() if (p / 'package.xml').is_file())
DOC_FILES = [REPO / 'README.md', *sorted((REPO / 'docs').glob('*.md'))]


def documented_ros2_run() -> list[tuple[str, str]]:
    found = set()
    for doc in DOC_FILES:
        for pkg, exe in re.findall(r'ros2 run (bacal_\w+) (\w+)', doc.read_text()):
            found.add((pkg, exe))
    return sorted(found)


def test_the_eight_packages_exist():
    assert PACKAGES == ['bacal_accel', 'bacal_bringup', 'bacal_core', 'bacal_estimator',
                        'bacal_recording', 'bacal_ros', 'bacal_sim', 'bacal_turntable']


@pytest.mark.parametrize('package', PACKAGES)
def test_package_manifest_is_format_3_ament_python(package):
    root = ET.parse(SRC / package / 'package.xml').getroot()
    assert root.get('format') == '3'
    assert root.findtext('name') == package
    assert root.find('export/build_type').text == 'ament_python'
    assert (SRC / package / 'resource' / package).is_file()
    assert f'script_dir=$base/lib/{package}' in (SRC / package / 'setup.cfg').read_text()


@pytest.mark.parametrize('package', PACKAGES)
def test_package_is_in_the_ament_index(package):
    share = Path(get_package_share_directory(package))
    assert (share / 'package.xml').is_file()
    for kind in ('config', 'launch'):
        for source in (SRC / package / kind).glob('*'):
            assert (share / kind / source.name).is_file(), f'{source} is not installed'


def test_readme_names_ros2_run_commands():
    assert documented_ros2_run(), 'README.md names no `ros2 run` command'


@pytest.mark.parametrize('package,exe', documented_ros2_run())
def test_documented_executable_is_where_ros2_run_looks(package, exe):
    path = Path(get_package_prefix(package)) / 'lib' / package / exe
    assert path.is_file() and os.access(path, os.X_OK), f'ros2 run {package} {exe}: no {path}'


@pytest.mark.parametrize('launch_file', sorted(SRC.glob('*/launch/*.launch.py')),
                         ids=lambda p: p.name)
def test_launch_file_compiles(launch_file):
    compile(launch_file.read_text(), str(launch_file), 'exec')
    assert 'def generate_launch_description' in launch_file.read_text()


@pytest.mark.parametrize('launch_file', sorted(SRC.glob('bacal_bringup/launch/*.launch.py')),
                         ids=lambda p: p.name)
def test_graph_launch_file_is_built_from_the_graph_definition(launch_file):
    tree = ast.parse(launch_file.read_text(), str(launch_file))
    imported = {a.name for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)
                for a in n.names}
    assert {'graph', 'launch_graph'} <= imported, 'nodes must come from bacal_bringup.graph'
    called = {n.func.id for n in ast.walk(tree)
              if isinstance(n, ast.Call) and isinstance(n.func, ast.Name)}
    assert not called & {'Node', 'LifecycleNode', 'ExecuteProcess'}, 'a node declared by hand'


def test_stand_launch_has_no_default_stand_file():
    tree = ast.parse((SRC / 'bacal_bringup' / 'launch' / 'stand.launch.py').read_text())
    declared = {n.args[0].value: {k.arg for k in n.keywords} for n in ast.walk(tree)
                if isinstance(n, ast.Call)
                and getattr(n.func, 'id', '') == 'DeclareLaunchArgument'}
    assert 'default_value' not in declared['params_file']


def test_stand_launch_refuses_to_start_without_a_stand_file():
    # launch.actions, not launch: another test's stand-in of launch may still be imported
    pytest.importorskip('launch.actions', reason='launch is not installed (see DESIGN.md §11)')
    import launch
    from launch.actions import IncludeLaunchDescription
    from launch.launch_description_sources import PythonLaunchDescriptionSource
    path = Path(get_package_share_directory('bacal_bringup')) / 'launch' / 'stand.launch.py'
    for arguments in ([], [('params_file', '')]):
        service = launch.LaunchService()
        service.include_launch_description(IncludeLaunchDescription(
            PythonLaunchDescriptionSource(str(path)), launch_arguments=arguments))
        assert service.run() == 1
