"""Launch one EHA position controller with config/controller.yaml.

    ros2 launch eha_controller controller.launch.py controller:=proportional reference:=step

``controller`` picks the executable (its default law); any other parameter comes from
``params_file`` (default: the shipped config/controller.yaml), e.g. a copy with
``reference_amplitude: 0.01``. The node is named ``controller`` as in the simulated graph.
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import Node
from launch_ros.substitutions import FindPackageShare

CONTROLLERS = ['fuzzy', 'proportional', 'switched_gain', 'nonlinear_pi']
REFERENCES = ['hold', 'step', 'sine', 'topic']


def generate_launch_description():
    default_params = PathJoinSubstitution(
        [FindPackageShare('eha_controller'), 'config', 'controller.yaml'])
    return LaunchDescription([
        DeclareLaunchArgument(
            'controller', default_value='fuzzy', choices=CONTROLLERS,
            description='controller executable of eha_controller (its default law)',
        ),
        DeclareLaunchArgument(
            'params_file', default_value=default_params,
            description='parameters file of the controller node',
        ),
        DeclareLaunchArgument(
            'reference', default_value='hold', choices=REFERENCES,
            description='reference generator, or topic for /eha/reference',
        ),
        Node(
            package='eha_controller',
            executable=LaunchConfiguration('controller'),
            name='controller',
            parameters=[
                LaunchConfiguration('params_file'),
                {'reference': LaunchConfiguration('reference')},
            ],
            output='screen',
        ),
    ])
