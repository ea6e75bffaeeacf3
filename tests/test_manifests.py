"""Each package.xml declares what its package imports, as rosdep keys (native install).

``rosdep install --from-paths ros2_ws/src`` installs exactly what the manifests name, so every
module a package runs (its package modules and launch files) must be an ``exec_depend`` and
every module its tests use an ``exec_depend`` or ``test_depend``. Python libraries map to the
keys of the ``ros/rosdistro`` rosdep database (``rosdep/python.yaml``); ROS packages are their
own keys. Executables and share folders of another bacal package count as using it.
"""

import ast
from pathlib import Path
import re
import sys
import xml.etree.ElementTree as ET

import pytest

REPO = Path(__file__).resolve().parents[1]
SRC = REPO / 'ros2_ws' / 'src'
PACKAGES = sorted(p.name for p in SRC.iterdir() if (p / 'package.xml').is_file())

#: Python module -> rosdep key (rosdistro rosdep/python.yaml). filterpy, rosbags and
#: mcap-ros2-support have pip keys only; mcap and zstandard have no key of their own and come
#: with mcap-ros2-support (mcap-ros2-support requires mcap, mcap requires zstandard).
PYTHON_KEYS = {
    'numpy': 'python3-numpy',
    'scipy': 'python3-scipy',
    'yaml': 'python3-yaml',
    'matplotlib': 'python3-matplotlib',
    'filterpy': 'python3-filterpy-pip',
    'mcap': 'mcap-ros2-support',
    'mcap_ros2': 'mcap-ros2-support',
    'zstandard': 'mcap-ros2-support',
    'serial': 'python3-serial',
    'pytest': 'python3-pytest',
    'hypothesis': 'python3-hypothesis',
    'rosbags': 'python3-rosbags-pip',
}
#: Python module -> pip requirement, for the libraries that have no rosdep key at all: the
#: README's native-install section names the pip command that installs them.
NO_ROSDEP_KEY = {
    'foxglove': 'foxglove-sdk',
}
#: ROS 2 Jazzy packages whose Python module has the package's name.
ROS_PACKAGES = {'rclpy', 'ament_index_python', 'launch', 'launch_ros', 'builtin_interfaces',
                'rcl_interfaces', 'std_srvs', 'rosidl_runtime_py', 'rosbag2_py'}
#: Keys that name no import: the ``ros2 launch`` command for the launch files.
COMMAND_KEYS = {'ros2launch'}
#: Helper modules of the test folders, imported by path (``sys.path``), not installed; a test
#: that imports one of another package needs what that helper imports.
TEST_HELPERS = {p.stem: p for p in SRC.glob('*/test/*.py')}
USES_PACKAGE = re.compile(r'(?:executable|get_package_share_directory|get_package_prefix)'
                          r"\('(bacal_\w+)'")


def is_ros(top: str) -> bool:
    return top in ROS_PACKAGES or top.endswith('_msgs') or top.endswith('_interfaces')


def manifest(package: str, kind: str) -> set[str]:
    root = ET.parse(SRC / package / 'package.xml').getroot()
    return {e.text.strip() for e in root.findall(kind) if e.text}


def used_keys(paths: list[Path], package: str) -> dict[str, str]:
    """Return rosdep key -> the first file that needs it, for the modules in ``paths``."""
    keys: dict[str, str] = {}
    todo, seen = list(paths), set(paths)
    while todo:
        path = todo.pop(0)
        text = path.read_text()
        tops = set()
        for node in ast.walk(ast.parse(text, str(path))):
            if isinstance(node, ast.Import):
                tops.update(alias.name.split('.')[0] for alias in node.names)
            elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
                tops.add(node.module.split('.')[0])
            elif (isinstance(node, ast.Assign) and any(
                    isinstance(t, ast.Name) and t.id == 'pytest_plugins' for t in node.targets)):
                tops.update(name.split('.')[0] for name in ast.literal_eval(node.value))
        tops.update(USES_PACKAGE.findall(text))
        for helper in sorted(tops & set(TEST_HELPERS)):
            if TEST_HELPERS[helper] not in seen:
                seen.add(TEST_HELPERS[helper])
                todo.append(TEST_HELPERS[helper])
        for top in tops - {package, '__future__'} - set(sys.stdlib_module_names) - set(
                TEST_HELPERS):
            if top.startswith('bacal_') or is_ros(top):
                key = top
            elif top in PYTHON_KEYS:
                key = PYTHON_KEYS[top]
            elif top in NO_ROSDEP_KEY:
                continue
            else:
                pytest.fail(f'{path.relative_to(REPO)} imports {top}: add its rosdep key here')
            keys.setdefault(key, str(path.relative_to(REPO)))
    return keys


def run_modules(package: str) -> list[Path]:
    root = SRC / package
    return sorted([*(root / package).rglob('*.py'), *(root / 'launch').glob('*.py')])


@pytest.mark.parametrize('package', PACKAGES)
def test_what_the_package_runs_is_an_exec_depend(package):
    missing = {key: path for key, path in used_keys(run_modules(package), package).items()
               if key not in manifest(package, 'exec_depend')}
    assert not missing, f'{package}/package.xml lacks exec_depend: {missing}'


def exec_closure(packages: set[str]) -> set[str]:
    """Return the exec_depends of the bacal ``packages`` and of theirs, recursively."""
    found: set[str] = set()
    todo = sorted(packages & set(PACKAGES))
    while todo:
        keys = manifest(todo.pop(), 'exec_depend')
        todo.extend(sorted(k for k in keys - found if k in PACKAGES))
        found |= keys
    return found


@pytest.mark.parametrize('package', PACKAGES)
def test_what_the_tests_use_is_declared(package):
    declared = manifest(package, 'exec_depend') | manifest(package, 'test_depend')
    # What another package's test helper needs comes with that package (transitively).
    inherited = exec_closure(declared)
    own = f'ros2_ws/src/{package}/'
    tests = sorted((SRC / package / 'test').glob('*.py'))
    missing = {key: path for key, path in used_keys(tests, package).items()
               if key not in declared and (path.startswith(own) or key not in inherited)}
    assert not missing, f'{package}/package.xml lacks test_depend: {missing}'


@pytest.mark.parametrize('package', PACKAGES)
def test_every_key_is_a_known_rosdep_key(package):
    known = set(PYTHON_KEYS.values()) | COMMAND_KEYS | set(PACKAGES)
    keys = set().union(*(manifest(package, kind) for kind in
                         ('depend', 'exec_depend', 'test_depend', 'build_depend')))
    unknown = sorted(k for k in keys if k not in known and not is_ros(k))
    assert not unknown, f'{package}/package.xml: keys not in the rosdep map: {unknown}'


def test_the_pure_library_depends_on_nothing_of_ros():
    keys = manifest('bacal_core', 'exec_depend')
    assert not [k for k in keys if is_ros(k) or k.startswith('bacal_')], keys


@pytest.mark.parametrize('package', [p for p in PACKAGES if (SRC / p / 'launch').is_dir()])
def test_a_package_with_launch_files_depends_on_the_launch_command(package):
    assert {'launch', 'launch_ros', 'ros2launch'} <= manifest(package, 'exec_depend')


def test_the_readme_installs_what_has_no_rosdep_key():
    text = (REPO / 'README.md').read_text()
    section = text[text.index('## Native install on ROS 2 Jazzy'):]
    section = section[:section.find('\n## ', 1)]
    for requirement in NO_ROSDEP_KEY.values():
        assert f'pip install {requirement}' in section or requirement in section, requirement
