"""Start the calibration graph on the real stand: ``ros2 launch bacal_bringup stand.launch.py``.

The same four nodes as ``./bacal run`` (bacal_bringup.graph.stand_graph): recorder, turntable
driver, accelerometer driver and estimator, every one reading the stand parameter file. The
drivers configure and activate themselves (``autostart``); the operator tells the graph the face
with ``ros2 run bacal_bringup set_face N`` and follows the run with
``ros2 run bacal_bringup monitor``.

Arguments: ``params_file`` (default: the installed config/stand.yaml), ``output_dir`` (run
directory: recording/ and calibration.yaml), ``turntable_port``, ``accel_port`` (empty: the
ports of the parameter file), ``use_sim_time`` (false on the stand).
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node


def _nodes(context, *args, **kwargs):
    params_file = LaunchConfiguration('params_file').perform(context)
    output_dir = LaunchConfiguration('output_dir').perform(context)
    use_sim_time = LaunchConfiguration('use_sim_time').perform(context).lower() == 'true'
    common = {'use_sim_time': use_sim_time}
    drivers = []
    for name, package, executable, shipped in (
            ('turntable_port', 'bacal_turntable', 'turntable_driver', 'turntable.yaml'),
            ('accel_port', 'bacal_accel', 'accel_driver', 'accel.yaml')):
        port = LaunchConfiguration(name).perform(context)
        overrides = {**common, 'autostart': True, **({'port': port} if port else {})}
        # the driver's shipped configuration first, the stand file and the arguments over it
        defaults = os.path.join(get_package_share_directory(package), 'config', shipped)
        drivers.append(Node(package=package, executable=executable, name=executable,
                            output='screen', parameters=[defaults, params_file, overrides]))
    return [
        Node(package='bacal_recording', executable='recorder', name='bacal_recorder',
             output='screen',
             parameters=[params_file, {**common,
                                       'output_dir': os.path.join(output_dir, 'recording')}],
             # the recorder must outlive the others on shutdown so it keeps every message
             sigterm_timeout='20', sigkill_timeout='30'),
        *drivers,
        # node names as the nodes declare them: stand.yaml's section key is 'bacal_estimator'
        Node(package='bacal_estimator', executable='estimator', name='bacal_estimator',
             output='screen', parameters=[params_file, {**common, 'output_dir': output_dir}]),
    ]


def generate_launch_description():
    share = get_package_share_directory('bacal_bringup')
    return LaunchDescription([
        DeclareLaunchArgument('params_file', default_value=os.path.join(share, 'config',
                                                                        'stand.yaml'),
                              description='stand parameter file (ARCHITECTURE.md 4.2)'),
        DeclareLaunchArgument('output_dir', default_value=os.path.join(os.getcwd(), 'run'),
                              description='run directory: recording/ and calibration.yaml'),
        DeclareLaunchArgument('turntable_port', default_value='',
                              description='serial port of the table (empty: from params_file)'),
        DeclareLaunchArgument('accel_port', default_value='',
                              description='serial port of the block electronics (empty: from '
                                          'params_file)'),
        DeclareLaunchArgument('use_sim_time', default_value='false',
                              description='true only when a /clock is published'),
        OpaqueFunction(function=_nodes),
    ])
