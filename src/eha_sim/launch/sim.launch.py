"""Launch the simulated EHA graph: plant, encoder (sim backend), amplifier and a controller.

    ros2 launch eha_sim sim.launch.py controller:=proportional record:=runs/step1

The same nodes, names and parameters (config/sim.yaml) as the `graph` command
(eha_sim/graph.py), which starts this graph without ros2 launch. Here the nodes start
together: the amplifier waits for the plant's pty path on /eha/sim/serial_port and the
encoder for the plant's counts.
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.conditions import IfCondition
from launch.substitutions import LaunchConfiguration, NotEqualsSubstitution, PathJoinSubstitution
from launch_ros.actions import LifecycleNode, Node
from launch_ros.parameter_descriptions import ParameterValue
from launch_ros.substitutions import FindPackageShare

CONTROLLERS = ['fuzzy', 'proportional', 'switched_gain', 'nonlinear_pi']


def generate_launch_description():
    params = PathJoinSubstitution([FindPackageShare('eha_sim'), 'config', 'sim.yaml'])
    controller = LaunchConfiguration('controller')
    record = LaunchConfiguration('record')
    metadata = ['{"controller": "', controller, '", "launcher": "sim.launch.py"}']
    return LaunchDescription([
        DeclareLaunchArgument(
            'controller', default_value='fuzzy', choices=CONTROLLERS,
            description='controller executable of eha_controller',
        ),
        DeclareLaunchArgument(
            'record', default_value='',
            description='bag directory the recorder writes; empty: no recording',
        ),
        Node(
            package='eha_sim', executable='recorder', name='recorder',
            parameters=[params, {
                'bag_path': ParameterValue(record, value_type=str),
                'metadata_json': ParameterValue(metadata, value_type=str),
            }],
            condition=IfCondition(NotEqualsSubstitution(record, '')),
            output='screen',
        ),
        Node(
            package='eha_sim', executable='plant', name='plant',
            parameters=[params], output='screen',
        ),
        Node(
            package='eha_encoder', executable='encoder', name='encoder',
            parameters=[params], output='screen',
        ),
        LifecycleNode(
            package='eha_amplifier', executable='amplifier', name='amplifier', namespace='',
            parameters=[params], output='screen',
        ),
        Node(
            package='eha_controller', executable=controller, name='controller',
            parameters=[params], output='screen',
        ),
    ])
