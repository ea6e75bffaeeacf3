"""The demo on a ROS install: ``ros2 launch bacal_bringup demo.launch.py``.

Starts the virtual stand (device emulators on pseudo-terminals in ``<output_dir>/tty``,
``/clock``, the simulated operator) and includes ``stand.launch.py`` with the ptys as ports,
simulated time and the stand parameters the virtual stand writes for its scenario. Follow it
with ``ros2 run bacal_bringup monitor``; the report is made afterwards with
``ros2 run bacal_estimator report <output_dir>/calibration.yaml --truth <output_dir>/truth.yaml
-o <output_dir>/report.html``. ``./bacal demo`` does all of this from one command.

Arguments: ``output_dir``, ``scenario`` (default: the packaged default scenario of bacal_sim),
``speed`` (simulated seconds per wall second).
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import (DeclareLaunchArgument, IncludeLaunchDescription, OpaqueFunction,
                            TimerAction)
from launch.launch_description_sources import PythonLaunchDescriptionSource
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node


def _graph(context, *args, **kwargs):
    out = LaunchConfiguration('output_dir').perform(context)
    tty = os.path.join(out, 'tty')
    stand = Node(package='bacal_sim', executable='virtual_stand', name='virtual_stand',
                 output='screen',
                 arguments=['--scenario', LaunchConfiguration('scenario').perform(context),
                            '--speed', LaunchConfiguration('speed').perform(context),
                            '--tty-dir', tty, '--truth-out', os.path.join(out, 'truth.yaml'),
                            '--params-out', os.path.join(out, 'stand.yaml')])
    graph = IncludeLaunchDescription(
        PythonLaunchDescriptionSource(os.path.join(
            get_package_share_directory('bacal_bringup'), 'launch', 'stand.launch.py')),
        launch_arguments={'params_file': os.path.join(out, 'stand.yaml'), 'output_dir': out,
                          'turntable_port': os.path.join(tty, 'turntable'),
                          'accel_port': os.path.join(tty, 'accel'),
                          'use_sim_time': 'true'}.items())
    # The ptys and the stand parameter file exist once the virtual stand is up.
    return [stand, TimerAction(period=5.0, actions=[graph])]


def generate_launch_description():
    scenario = os.path.join(get_package_share_directory('bacal_sim'), 'scenarios',
                            'default.yaml')
    return LaunchDescription([
        DeclareLaunchArgument('output_dir', default_value=os.path.join(os.getcwd(),
                                                                       'demo-output'),
                              description='run directory'),
        DeclareLaunchArgument('scenario', default_value=scenario,
                              description='virtual-stand scenario (bacal-scenario/1)'),
        DeclareLaunchArgument('speed', default_value='40',
                              description='simulated seconds per wall second'),
        OpaqueFunction(function=_graph),
    ])
