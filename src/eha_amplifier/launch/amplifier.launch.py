"""Launch the SMT-BD1 amplifier node with config/amplifier.yaml.

    ros2 launch eha_amplifier amplifier.launch.py port:=/dev/ttyS0

The node configures and activates itself (parameter autostart); leave port empty in
the simulated graph, where the plant publishes its pty path on /eha/sim/serial_port.
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import LifecycleNode
from launch_ros.parameter_descriptions import ParameterValue


def generate_launch_description():
    params = os.path.join(
        get_package_share_directory('eha_amplifier'), 'config', 'amplifier.yaml'
    )
    return LaunchDescription([
        DeclareLaunchArgument(
            'port',
            default_value='',
            description='serial device of the SMT-BD1; empty: the pty path from '
            '/eha/sim/serial_port',
        ),
        LifecycleNode(
            package='eha_amplifier',
            executable='amplifier',
            name='amplifier',
            namespace='',
            parameters=[
                params,
                {'port': ParameterValue(LaunchConfiguration('port'), value_type=str)},
            ],
            output='screen',
        ),
    ])
