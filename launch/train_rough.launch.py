"""Launch roughness_node with the installed parameter file (full ROS 2 installs).

    ros2 launch train_rough_ros train_rough.launch.py [params_file:=/path/node.yaml]

Optionally also replays a bag (bag:=/path/to/bag), with use_sim_time from its /clock.
"""
import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, ExecuteProcess
from launch.conditions import IfCondition
from launch.substitutions import LaunchConfiguration, PythonExpression
from launch_ros.actions import Node

PACKAGE = 'train_rough_ros'
EXECUTABLE = 'roughness_node'
PARAMS_FILE = 'config/node.yaml'


def generate_launch_description():
    """Node + optional bag replay."""
    share = get_package_share_directory(PACKAGE)
    params_file = LaunchConfiguration('params_file')
    bag = LaunchConfiguration('bag')
    return LaunchDescription([
        DeclareLaunchArgument('params_file', default_value=os.path.join(share, PARAMS_FILE),
                              description='roughness_node parameter file'),
        DeclareLaunchArgument('bag', default_value='', description='bag to replay (optional)'),
        Node(package=PACKAGE, executable=EXECUTABLE, name='roughness_node', output='screen',
             parameters=[params_file,
                         {'use_sim_time': PythonExpression(["'", bag, "' != ''"])}]),
        ExecuteProcess(cmd=['train-rough', 'replay', bag], output='screen',
                       condition=IfCondition(PythonExpression(["'", bag, "' != ''"]))),
    ])
