"""The layer map of docs/DESIGN.md §9, checked on every module of every package.

Each package may import only the packages below it (and the third-party libraries its layer
allows); ``bacal_core`` imports nothing of ROS. Every ``.py`` file under a package folder is
checked, function-level and ``TYPE_CHECKING`` imports included, so a module cannot leave the
checked set by gaining an import. The module graph of the whole workspace has no cycle.
"""

import ast
from pathlib import Path
import sys

import pytest

REPO = Path(__file__).resolve().parents[1]
SRC = REPO / 'ros2_ws' / 'src'

#: Who may import whom among the project's packages (a package always may import itself).
ALLOWED = {
    'bacal_core': set(),
    'bacal_ros': {'bacal_core'},
    'bacal_turntable': {'bacal_core', 'bacal_ros'},
    'bacal_accel': {'bacal_core', 'bacal_ros'},
    'bacal_recording': {'bacal_core', 'bacal_ros'},
    'bacal_estimator': {'bacal_core', 'bacal_ros'},
    'bacal_sim': {'bacal_core', 'bacal_ros', 'bacal_turntable', 'bacal_accel'},
    'bacal_bringup': {'bacal_core', 'bacal_ros', 'bacal_turntable', 'bacal_accel',
                      'bacal_recording', 'bacal_estimator', 'bacal_sim'},
}
#: Third-party top-level modules the pure library may use (what `pip install bacal_core` brings).
CORE_THIRD_PARTY = {'numpy', 'scipy', 'filterpy', 'yaml', 'matplotlib', 'mcap', 'mcap_ros2',
                    'zstandard', 'rosbags'}
#: Modules of the drivers that must stay pure (protocols, averaging): all but the nodes.
DRIVER_PACKAGES = ('bacal_turntable', 'bacal_accel')
ROS_MODULES = {'rclpy', 'rosidl_runtime_py', 'rosidl_parser', 'ament_index_python', 'launch',
               'launch_ros', 'rosbag2_py', 'rosgraph_msgs', 'builtin_interfaces', 'std_srvs'}


def is_ros(top: str) -> bool:
    return top in ROS_MODULES or top.endswith('_msgs') or top.endswith('_interfaces')


def package_modules(package: str) -> dict[str, Path]:
    """Return every module of ``package`` by dotted name (sub-packages included)."""
    root = SRC / package
    modules = {}
    for path in sorted((root / package).rglob('*.py')):
        parts = list(path.relative_to(root).with_suffix('').parts)
        if parts[-1] == '__init__':
            parts.pop()
        modules['.'.join(parts)] = path
    return modules


MODULES = {name: path for package in ALLOWED for name, path in package_modules(package).items()}


def imports(path: Path) -> set[str]:
    """Return the absolute names imported by ``path`` (``from a.b import c``: a.b and a.b.c)."""
    tree = ast.parse(path.read_text(), str(path))
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            assert node.level == 0, f'{path}:{node.lineno}: relative import'
            assert node.module is not None
            names.add(node.module)
            names.update(f'{node.module}.{alias.name}' for alias in node.names)
    return names


def stdlib(top: str) -> bool:
    return top in sys.stdlib_module_names or top == '__future__'


def test_every_package_is_in_the_layer_map():
    packages = sorted(p.name for p in SRC.iterdir() if (p / 'package.xml').is_file())
    assert packages == sorted(ALLOWED)


@pytest.mark.parametrize('package', sorted(ALLOWED))
def test_package_imports_only_the_layers_below(package):
    bad = []
    for name, path in package_modules(package).items():
        for imported in imports(path):
            top = imported.split('.')[0]
            if top.startswith('bacal_') and top != package and top not in ALLOWED[package]:
                bad.append(f'{name} imports {imported}')
            if package == 'bacal_core' and not (top == 'bacal_core' or stdlib(top)
                                                or top in CORE_THIRD_PARTY):
                bad.append(f'{name} imports {imported} (not allowed in the pure library)')
    assert not bad, '\n'.join(bad)


@pytest.mark.parametrize('package', DRIVER_PACKAGES)
def test_driver_protocols_and_averaging_are_pure(package):
    bad = [f'{name} imports {imported}' for name, path in package_modules(package).items()
           if not name.endswith('_node') for imported in imports(path)
           if is_ros(imported.split('.')[0])]
    assert not bad, '\n'.join(bad)


def test_no_import_hides_behind_type_checking():
    bad = []
    for name, path in MODULES.items():
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.If) and 'TYPE_CHECKING' in ast.unparse(node.test):
                bad.append(f'{name}:{node.lineno}')
    assert not bad, 'TYPE_CHECKING imports (a hidden cycle?): ' + ', '.join(bad)


def module_graph() -> dict[str, set[str]]:
    graph = {}
    for name, path in MODULES.items():
        targets = set()
        for imported in imports(path):
            # `from pkg import module` names a module; `from module import function` does not.
            while imported and imported not in MODULES:
                imported = imported.rpartition('.')[0]
            if imported and imported != name:
                targets.add(imported)
        graph[name] = targets
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Return the strongly connected components with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for v in graph:
        if v not in index:
            visit(v)
    return found


def test_the_module_graph_has_no_cycle():
    assert cycles(module_graph()) == []


def test_the_cycle_check_finds_a_cycle():
    assert cycles({'a': {'b'}, 'b': {'c'}, 'c': {'a'}, 'd': {'a'}}) == [['a', 'b', 'c']]
