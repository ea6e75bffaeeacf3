"""The launch files are built from the graph definition (fake ``launch``/``launch_ros``).

``launch`` is not installed here; these stand-ins record what the launch files ask of it, so
the tests compare the generated actions with the `NodeCommand` list of ``./bacal run|demo``.
docs/DESIGN.md §11 describes the check of the same files under the real launch sources.
"""

import importlib.util
from pathlib import Path
import sys
import types

import pytest

from bacal_bringup import graph, launch_graph
from bacal_core.recording.writer import DISK_FULL_EXIT

LAUNCH_DIR = Path(__file__).resolve().parents[1] / 'launch'


class Recorded:
    """An action of the fake launch: its class name and keyword arguments."""

    def __init__(self, *args, **kwargs):
        self.args, self.kwargs = args, kwargs


class Configuration:
    def __init__(self, name):
        self.name = name

    def perform(self, context):
        return context.arguments[self.name]


def fake_modules():
    kinds = {'launch': ['LaunchDescription'],
             'launch.actions': ['DeclareLaunchArgument', 'EmitEvent', 'LogInfo',
                                'OpaqueFunction', 'RegisterEventHandler', 'TimerAction'],
             'launch.events': ['Shutdown'], 'launch.event_handlers': ['OnProcessExit'],
             'launch_ros': [], 'launch_ros.actions': ['LifecycleNode', 'Node']}
    modules = {}
    for module, names in kinds.items():
        modules[module] = types.ModuleType(module)
        for name in names:
            setattr(modules[module], name, type(name, (Recorded,), {}))
    modules['launch.substitutions'] = types.ModuleType('launch.substitutions')
    modules['launch.substitutions'].LaunchConfiguration = Configuration
    return modules


@pytest.fixture
def fake_launch(monkeypatch, tmp_path):
    for name, module in fake_modules().items():
        monkeypatch.setitem(sys.modules, name, module)
    shares = {}

    def share(package):
        shares[package] = tmp_path / 'share' / package
        return shares[package]

    monkeypatch.setattr(launch_graph, 'share', share)
    return tmp_path


def load(name):
    spec = importlib.util.spec_from_file_location(name.replace('.', '_'), LAUNCH_DIR / name)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def context(**arguments):
    return types.SimpleNamespace(arguments=arguments, is_shutdown=False)


def run_opaque(description, ctx):
    """Return the actions of the description's OpaqueFunction, as launch would run it."""
    (opaque,) = [a for a in description.args[0] if type(a).__name__ == 'OpaqueFunction']
    return opaque.kwargs['function'](ctx, *opaque.kwargs.get('args', []))


def nodes(actions):
    return [a for a in actions if type(a).__name__ in ('Node', 'LifecycleNode')]


def expected(command):
    params = [str(p) for p in command.params_files]
    return (command.package, command.executable, command.node_name,
            params + ([command.parameters] if command.parameters else []),
            list(command.extra_args))


def seen(action):
    k = action.kwargs
    return (k['package'], k['executable'], k.get('name', ''), k['parameters'], k['arguments'])


def test_stand_launch_is_the_graph_of_run(fake_launch):
    stand = fake_launch / 'stand.yaml'
    stand.write_text('bacal_estimator: {ros__parameters: {}}\n')
    ctx = context(params_file=str(stand), output_dir='/runs/a', turntable_port='/dev/ttyA',
                  accel_port='', drive='true', use_sim_time='false', foxglove='')
    actions = run_opaque(load('stand.launch.py').generate_launch_description(), ctx)
    configs = graph.driver_configs(lambda p: fake_launch / 'share' / p)
    commands = [*graph.stand_graph(stand, Path('/runs/a'), '/dev/ttyA', None, False,
                                   {'drive_table': True}, configs), graph.activator()]
    assert [seen(a) for a in nodes(actions)] == [expected(c) for c in commands]
    kinds = {a.kwargs.get('name', a.kwargs['executable']): type(a).__name__
             for a in nodes(actions)}
    assert {n for n, k in kinds.items() if k == 'LifecycleNode'} == set(graph.DRIVER_NODES)
    assert all(a.kwargs['parameters'][-1]['autostart'] is False for a in nodes(actions)
               if type(a).__name__ == 'LifecycleNode')
    # the parameters of the command go under the node's full name, not /** (which the stand
    # file's section of the node would beat): output_dir and drive_table reach the estimator
    assert all(a.kwargs.get('namespace') == '' for a in nodes(actions))


def test_stand_launch_serves_foxglove_when_asked_and_makes_a_new_run_dir(fake_launch, tmp_path,
                                                                         monkeypatch):
    stand = fake_launch / 'stand.yaml'
    stand.write_text('bacal_estimator: {ros__parameters: {}}\n')
    monkeypatch.chdir(tmp_path)
    ctx = context(params_file=str(stand), output_dir='', turntable_port='', accel_port='',
                  drive='false', use_sim_time='false', foxglove='8765')
    actions = nodes(run_opaque(load('stand.launch.py').generate_launch_description(), ctx))
    assert seen(actions[0]) == expected(graph.live_view('8765', False))
    recorder = next(a for a in actions if a.kwargs.get('name') == 'bacal_recorder')
    out = Path(recorder.kwargs['parameters'][-1]['output_dir']).parent
    assert out.parent == tmp_path / 'runs' and out.name.endswith('Z')


def test_a_bad_foxglove_address_refuses_the_launch_in_one_line(fake_launch):
    stand = fake_launch / 'stand.yaml'
    stand.write_text('bacal_estimator: {ros__parameters: {}}\n')
    ctx = context(params_file=str(stand), output_dir='/r', turntable_port='', accel_port='',
                  drive='false', use_sim_time='false', foxglove=':8765')
    with pytest.raises(launch_graph.LaunchArgumentError, match=r'^foxglove:=:8765: .*host'):
        run_opaque(load('stand.launch.py').generate_launch_description(), ctx)


def exit_of(action, returncode, ctx=None):
    """Return what the action's ``on_exit`` asks of launch when its process exits."""
    return action.kwargs['on_exit'](types.SimpleNamespace(returncode=returncode),
                                    ctx or context())


def reason(actions):
    """Return the reason of the launch's end that ``actions`` are, checking its one line."""
    log, shutdown = actions
    assert type(shutdown).__name__ == 'EmitEvent'
    text = shutdown.kwargs['event'].kwargs['reason']
    assert log.kwargs['msg'] == f'error: {text}; ending the launch'
    return text


def test_the_recorder_gets_the_longest_stop_time_and_a_dead_driver_ends_the_launch(fake_launch):
    commands = graph.stand_graph(Path('/s.yaml'), Path('/run'), None, None, False)
    actions = {c.name: launch_graph.node_action(c) for c in commands}
    timeouts = {n: float(a.kwargs['sigterm_timeout']) for n, a in actions.items()}
    assert max(timeouts, key=timeouts.get) == 'recorder'
    assert min(timeouts.values()) < timeouts['recorder'] - 10.0
    for name in ('turntable', 'accel', 'face', 'stand_view'):
        assert reason(exit_of(actions[name], -9)) == f'{name} exited with status -9'
    shutting_down = types.SimpleNamespace(arguments={}, is_shutdown=True)
    assert exit_of(actions['accel'], 0, shutting_down) == []
    assert exit_of(actions['recorder'], -9, shutting_down) == [], 'restarted during shutdown'


@pytest.mark.parametrize('name', ['recorder', 'estimator'])
def test_a_dead_recorder_or_estimator_is_restarted_as_the_supervisor_restarts_it(fake_launch,
                                                                                 name):
    commands = {c.name: c for c in graph.demo_graph(Path('/demo'))}
    command = commands[name]
    action = launch_graph.node_action(command)
    assert 'respawn' not in action.kwargs, 'launch would start the first command again'
    first = action.kwargs['parameters'][-1]
    assert 'resume' not in first
    for restart in range(1, graph.MAX_RESTARTS + 1):
        log, action = exit_of(action, -9)
        assert log.kwargs['msg'] == (f'warning: {name} exited with status -9; restarted '
                                     f'({restart} of {graph.MAX_RESTARTS})')
        assert seen(action)[:3] == seen(launch_graph.node_action(command))[:3]
        assert action.kwargs['parameters'] == [*map(str, command.params_files),
                                               {**first, 'resume': True}]
        # the supervisor's restart command: the same parameters on its command line
        argv = command.argv(lambda package, exe: Path('/x'), restart=True)
        assert [argv[i + 1] for i, a in enumerate(argv) if a == '-p'] == [
            f'{command.node_name}:{k}:={graph.ros_value(v)}'
            for k, v in action.kwargs['parameters'][-1].items()]
    assert reason(exit_of(action, -9)) == (f'{name} exited with status -9 (restarted '
                                           f'{graph.MAX_RESTARTS} of {graph.MAX_RESTARTS} times)')


def test_a_recorder_whose_disk_is_full_ends_the_launch_at_once(fake_launch):
    (recorder,) = [c for c in graph.demo_graph(Path('/demo')) if c.name == 'recorder']
    assert reason(exit_of(launch_graph.node_action(recorder), DISK_FULL_EXIT)) == (
        f'recorder exited with status {DISK_FULL_EXIT}')


def test_a_failed_activation_ends_the_launch_a_finished_one_does_not(fake_launch):
    action, handler = launch_graph.activator_actions(graph.activator())
    assert action.kwargs['executable'] == 'activate' and 'on_exit' not in action.kwargs
    watch = handler.args[0]
    assert watch.kwargs['target_action'] is action
    assert watch.kwargs['on_exit'](types.SimpleNamespace(returncode=0), context()) == []
    assert reason(watch.kwargs['on_exit'](types.SimpleNamespace(returncode=1), context())) == (
        'activate exited with status 1')


@pytest.mark.parametrize('value,message', [
    ('', 'stand.launch.py: no stand file: give params_file:=STAND.yaml'),
    ('/no/such/stand.yaml', 'params_file:=/no/such/stand.yaml: no such file')])
def test_stand_launch_refuses_to_start_without_a_stand_file(fake_launch, value, message):
    description = load('stand.launch.py').generate_launch_description()
    declared = {a.args[0]: a.kwargs for a in description.args[0]
                if type(a).__name__ == 'DeclareLaunchArgument'}
    assert 'default_value' not in declared['params_file']
    ctx = context(params_file=value, output_dir='/run', turntable_port='', accel_port='',
                  drive='false', use_sim_time='false')
    with pytest.raises(launch_graph.LaunchArgumentError) as error:
        run_opaque(description, ctx)
    assert message in str(error.value) and '\n' not in str(error.value)


def test_demo_launch_starts_the_graph_of_demo_once_the_stand_files_exist(fake_launch):
    out = fake_launch / 'demo'
    ctx = context(output_dir=str(out), scenario='/s/short.yaml', speed='100', foxglove='')
    stand, wait = run_opaque(load('demo.launch.py').generate_launch_description(), ctx)
    virtual = fake_launch / 'share' / 'bacal_bringup' / 'config' / graph.VIRTUAL_STAND_FILE
    assert seen(stand) == expected(graph.virtual_stand(Path('/s/short.yaml'), 100.0, out,
                                                       virtual))
    (timer,) = wait.kwargs['function'](ctx, *wait.kwargs['args'])
    assert type(timer).__name__ == 'TimerAction', 'started before the ptys exist'
    files = graph.VirtualStandFiles.of(out)
    for path in files.waited_for().values():
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text('')
    actions = wait.kwargs['function'](ctx, *wait.kwargs['args'])
    configs = graph.driver_configs(lambda p: fake_launch / 'share' / p)
    commands = [*graph.demo_graph(out, configs), graph.activator()]
    assert [seen(a) for a in nodes(actions)] == [expected(c) for c in commands]


def test_demo_launch_gives_up_with_one_line_when_the_stand_files_never_come(fake_launch):
    action = launch_graph.when_files_exist({'stand parameters': fake_launch / 'none.yaml'},
                                           lambda: [], timeout_s=0.2)
    assert reason(action.kwargs['function'](context(), 0)) == (
        'stand parameters did not appear within 0.2 s')
