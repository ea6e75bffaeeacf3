"""Launch the accelerometer driver as a managed lifecycle node, configured and activated."""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, EmitEvent, RegisterEventHandler
from launch.events import matches_action
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import LifecycleNode
from launch_ros.event_handlers import OnStateTransition
from launch_ros.events.lifecycle import ChangeState
from lifecycle_msgs.msg import Transition


def generate_launch_description() -> LaunchDescription:
    """Start accel_driver with config/accel.yaml; configure it, then activate it."""
    default_config = os.path.join(get_package_share_directory('bacal_accel'), 'config',
                                  'accel.yaml')
    config = LaunchConfiguration('config')
    port = LaunchConfiguration('port')
    driver = LifecycleNode(
        package='bacal_accel', executable='accel_driver', name='accel_driver', namespace='',
        output='screen',
        parameters=[config, {'port': port, 'use_sim_time': LaunchConfiguration('use_sim_time')}])
    configure = EmitEvent(event=ChangeState(
        lifecycle_node_matcher=matches_action(driver),
        transition_id=Transition.TRANSITION_CONFIGURE))
    activate = RegisterEventHandler(OnStateTransition(
        target_lifecycle_node=driver, goal_state='inactive',
        entities=[EmitEvent(event=ChangeState(
            lifecycle_node_matcher=matches_action(driver),
            transition_id=Transition.TRANSITION_ACTIVATE))]))
    return LaunchDescription([
        DeclareLaunchArgument('config', default_value=default_config,
                              description='parameter file of the driver'),
        DeclareLaunchArgument('port', default_value='/dev/ttyUSB1',
                              description='serial port or pyserial URL of the block electronics'),
        DeclareLaunchArgument('use_sim_time', default_value='false',
                              description='follow /clock (virtual stand)'),
        driver, activate, configure,
    ])
