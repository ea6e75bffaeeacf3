"""Launch the turntable driver as a lifecycle node, configured and activated by the launch.

Arguments: ``port`` (device path or pyserial URL), ``config`` (parameter file, default the
package's config/turntable.yaml), ``use_sim_time``, ``autostart`` (true: emit configure, then
activate once the node is inactive; false: leave it unconfigured for a lifecycle manager).
The node's own ``autostart`` parameter stays false here: the launch drives the transitions.
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, EmitEvent, RegisterEventHandler
from launch.conditions import IfCondition
from launch.events import matches_action
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import LifecycleNode
from launch_ros.event_handlers import OnStateTransition
from launch_ros.events.lifecycle import ChangeState
from launch_ros.substitutions import FindPackageShare
from lifecycle_msgs.msg import Transition


def generate_launch_description() -> LaunchDescription:
    autostart = LaunchConfiguration('autostart')
    driver = LifecycleNode(
        package='bacal_turntable',
        executable='turntable_driver',
        name='turntable_driver',
        namespace='',
        output='screen',
        parameters=[
            LaunchConfiguration('config'),
            {'port': LaunchConfiguration('port'),
             'use_sim_time': LaunchConfiguration('use_sim_time'),
             'autostart': False},
        ],
    )
    configure = EmitEvent(
        event=ChangeState(lifecycle_node_matcher=matches_action(driver),
                          transition_id=Transition.TRANSITION_CONFIGURE),
        condition=IfCondition(autostart))
    activate_when_inactive = RegisterEventHandler(
        OnStateTransition(
            target_lifecycle_node=driver, goal_state='inactive',
            entities=[EmitEvent(event=ChangeState(
                lifecycle_node_matcher=matches_action(driver),
                transition_id=Transition.TRANSITION_ACTIVATE))]),
        condition=IfCondition(autostart))
    return LaunchDescription([
        DeclareLaunchArgument('port', default_value='/dev/ttyUSB0',
                              description='serial port or pyserial URL of the table controller'),
        DeclareLaunchArgument(
            'config',
            default_value=PathJoinSubstitution(
                [FindPackageShare('bacal_turntable'), 'config', 'turntable.yaml']),
            description='parameter file of the driver'),
        DeclareLaunchArgument('use_sim_time', default_value='false',
                              description='stamp readings with /clock (virtual stand)'),
        DeclareLaunchArgument('autostart', default_value='true',
                              description='configure and activate the driver from the launch'),
        driver,
        activate_when_inactive,
        configure,
    ])
