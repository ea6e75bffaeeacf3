"""Start the calibration graph on the real stand: ``ros2 launch bacal_bringup stand.launch.py``.

The graph of ``./bacal run`` (``bacal_bringup.graph.stand_graph``): recorder, turntable driver,
accelerometer driver and estimator with the same parameters, plus the ``activate`` step that
brings the drivers up once the recorder and the estimator listen. There is no default stand
file: without ``params_file`` the launch refuses to start. The operator tells the graph the face
with ``ros2 run bacal_bringup set_face N`` and follows the run with
``ros2 run bacal_bringup monitor``.

Arguments: ``params_file`` (required: the stand parameter file), ``output_dir`` (run directory:
recording/ and calibration.yaml), ``turntable_port``, ``accel_port`` (empty: the ports of the
parameter file), ``drive`` (true: the estimator drives a motorised table), ``use_sim_time``,
``foxglove`` (``[HOST:]PORT``: serve the run to Foxglove; empty: off).
"""


from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction

from bacal_bringup import graph, launch_graph as lg


def _graph(context, *args, **kwargs):
    use_sim_time = lg.flag(context, 'use_sim_time')
    commands = graph.stand_graph(
        lg.stand_file(context, 'stand.launch.py'), lg.run_dir(context, 'output_dir', 'runs'),
        lg.argument(context, 'turntable_port') or None,
        lg.argument(context, 'accel_port') or None, use_sim_time,
        estimator_parameters={'drive_table': lg.flag(context, 'drive')},
        driver_configs=graph.driver_configs(lg.share))
    return lg.graph_actions([*lg.live_view_of(context, use_sim_time), *commands],
                            graph.activator())


def generate_launch_description():
    return LaunchDescription([
        DeclareLaunchArgument('params_file', description='stand parameter file (required)'),
        DeclareLaunchArgument('output_dir', default_value='',
                              description='run directory: recording/ and calibration.yaml '
                                          '(empty: a new ./runs/<UTC date-time>)'),
        DeclareLaunchArgument('turntable_port', default_value='',
                              description='serial port of the table (empty: from params_file)'),
        DeclareLaunchArgument('accel_port', default_value='',
                              description='serial port of the block electronics (empty: from '
                                          'params_file)'),
        DeclareLaunchArgument('drive', default_value='false',
                              description='true: the estimator drives a motorised table'),
        DeclareLaunchArgument('use_sim_time', default_value='false',
                              description='true only when a /clock is published'),
        DeclareLaunchArgument('foxglove', default_value='',
                              description='[HOST:]PORT: serve the run to Foxglove (host '
                                          '127.0.0.1 unless written; empty: off)'),
        OpaqueFunction(function=_graph),
    ])
