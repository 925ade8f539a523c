"""Launch the encoder node with config/encoder.yaml; backend:=isc3n (default) or sim."""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import Node
from launch_ros.substitutions import FindPackageShare


def generate_launch_description():
    return LaunchDescription([
        DeclareLaunchArgument(
            'backend',
            default_value='isc3n',
            description='isc3n: the ISC3N card through /dev/port; sim: counts from the simulator',
        ),
        Node(
            package='eha_encoder',
            executable='encoder',
            name='encoder',
            parameters=[
                PathJoinSubstitution([FindPackageShare('eha_encoder'), 'config', 'encoder.yaml']),
                {'backend': LaunchConfiguration('backend')},
            ],
            output='screen',
        ),
    ])
