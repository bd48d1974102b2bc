"""Launch the design loop: trajectory, dynamics (one or more) and optimiser nodes.

    ros2 launch dimopt_ros design_loop.launch.py dynamics_nodes:=2 autostart:=true \\
        namespace:=cell1 log_level:=info

The case is set by the nodes' parameters (config/design_loop.yaml by default); a run is
an Optimize action goal on ``<namespace>/dimopt/optimize`` (or ``autostart``).
"""
import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

TRUE = ('true', '1', 'yes', 'on')
FALSE = ('false', '0', 'no', 'off')


def ros_bool(name: str, text: str) -> bool:
    """A launch argument as ROS reads a boolean: case-insensitive true/false (yes/no,
    on/off, 1/0); anything else is an error naming the argument."""
    value = text.strip().lower()
    if value in TRUE:
        return True
    if value in FALSE:
        return False
    raise ValueError(f'{name}:={text!r}: must be true or false')


def _nodes(context):
    params = LaunchConfiguration('params').perform(context)
    count = int(LaunchConfiguration('dynamics_nodes').perform(context))
    if not 0 <= count <= 64:
        raise ValueError(f'dynamics_nodes:={count}: must be 0 to 64')
    autostart = ros_bool('autostart', LaunchConfiguration('autostart').perform(context))
    namespace = LaunchConfiguration('namespace').perform(context)
    level = LaunchConfiguration('log_level').perform(context)
    common = {'package': 'dimopt_ros', 'namespace': namespace,
              'arguments': ['--ros-args', '--log-level', level]}
    nodes = [Node(executable='trajectory_node', name='trajectory_node', parameters=[params],
                  **common)]
    nodes += [Node(executable='dynamics_node', name=f'dynamics_node_{i + 1}',
                   parameters=[params], **common) for i in range(count)]
    nodes.append(Node(executable='optimizer_node', name='optimizer_node',
                      parameters=[params, {'autostart': autostart}], **common))
    return nodes


def generate_launch_description():
    share = get_package_share_directory('dimopt_ros')
    return LaunchDescription([
        DeclareLaunchArgument('params', default_value=os.path.join(
            share, 'config', 'design_loop.yaml'), description='parameter file'),
        DeclareLaunchArgument('dynamics_nodes', default_value='1',
                              description='how many dynamics nodes to start'),
        DeclareLaunchArgument('autostart', default_value='true',
                              description='start one run on start-up (true/false, any case)'),
        DeclareLaunchArgument('namespace', default_value='',
                              description='ROS namespace of every node (several loops side '
                                          'by side)'),
        DeclareLaunchArgument('log_level', default_value='info',
                              description='log level of every node (debug, info, warn, '
                                          'error)'),
        OpaqueFunction(function=_nodes),
    ])
