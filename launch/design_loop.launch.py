"""Launch the design loop: trajectory, dynamics (one or more) and optimiser nodes.

    ros2 launch dimopt_ros design_loop.launch.py dynamics_nodes:=2 autostart:=true

The case is set by the nodes' parameters (config/design_loop.yaml by default).
"""
import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node


def _nodes(context):
    params = LaunchConfiguration('params').perform(context)
    count = int(LaunchConfiguration('dynamics_nodes').perform(context))
    autostart = LaunchConfiguration('autostart').perform(context) == 'true'
    nodes = [Node(package='dimopt_ros', executable='trajectory_node', name='trajectory_node',
                  parameters=[params])]
    nodes += [Node(package='dimopt_ros', executable='dynamics_node',
                   name=f'dynamics_node_{i + 1}', parameters=[params]) for i in range(count)]
    nodes.append(Node(package='dimopt_ros', executable='optimizer_node',
                      name='optimizer_node',
                      parameters=[params, {'autostart': autostart}]))
    return nodes


def generate_launch_description():
    share = get_package_share_directory('dimopt_ros')
    return LaunchDescription([
        DeclareLaunchArgument('params', default_value=os.path.join(
            share, 'config', 'design_loop.yaml'), description='parameter file'),
        DeclareLaunchArgument('dynamics_nodes', default_value='1',
                              description='how many dynamics nodes to start'),
        DeclareLaunchArgument('autostart', default_value='true',
                              description='start one run as soon as the path is in'),
        OpaqueFunction(function=_nodes),
    ])
