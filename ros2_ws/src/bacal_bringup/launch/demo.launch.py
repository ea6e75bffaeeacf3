"""The demo on a ROS install: ``ros2 launch bacal_bringup demo.launch.py``.

The graph of ``./bacal demo`` (``bacal_bringup.graph``): the virtual stand (device emulators on
pseudo-terminals in ``<output_dir>/tty``, ``/clock``, the simulated operator) and, once its ptys
and its stand file exist, the run graph on them with simulated time, the stand parameters of
``config/virtual_stand.yaml`` under the scenario's, and the ``activate`` step. Follow it with
``ros2 run bacal_bringup monitor``; the report is made afterwards with
``ros2 run bacal_estimator report <output_dir>/calibration.yaml --truth <output_dir>/truth.yaml
-o <output_dir>/report.html``. ``./bacal demo`` does all of this from one command.

Arguments: ``output_dir``, ``scenario`` (default: the packaged default scenario of bacal_sim),
``speed`` (simulated seconds per wall second).
"""


from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction

from bacal_bringup import graph, launch_graph as lg


def _graph(context, *args, **kwargs):
    out = lg.run_dir(context, 'output_dir', 'demo-output')
    stand = graph.virtual_stand(lg.argument(context, 'scenario'),
                                float(lg.argument(context, 'speed')), out,
                                lg.share('bacal_bringup') / 'config' / graph.VIRTUAL_STAND_FILE)
    commands = graph.demo_graph(out, graph.driver_configs(lg.share))
    return [lg.node_action(stand), lg.when_files_exist(
        graph.VirtualStandFiles.of(out).waited_for(),
        lambda: lg.graph_actions([*lg.live_view_of(context, True), *commands],
                                 graph.activator()))]


def generate_launch_description():
    return LaunchDescription([
        DeclareLaunchArgument('output_dir', default_value='',
                              description='run directory (empty: a new '
                                          './demo-output/<UTC date-time>)'),
        DeclareLaunchArgument('foxglove', default_value='',
                              description='[HOST:]PORT: serve the demo to Foxglove (empty: off)'),
        DeclareLaunchArgument('scenario', default_value=str(
            lg.share('bacal_sim') / 'scenarios' / 'default.yaml'),
                              description='virtual-stand scenario (bacal-scenario/1)'),
        DeclareLaunchArgument('speed', default_value='40',
                              description='simulated seconds per wall second'),
        OpaqueFunction(function=_graph),
    ])
