"""Start the shepf_ros estimator with config/estimator.yaml.

    ros2 launch shepf_ros estimator.launch.py [params_file:=PATH] [use_sim_time:=true]

For MAVROS inputs, add remappings here or on the command line (see the node's docstring):
fix -> /mavros/global_position/raw/fix, velocity -> /mavros/global_position/raw/gps_vel,
imu -> /mavros/imu/data.
"""
import os

from ament_index_python.packages import get_package_share_directory
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue

from launch import LaunchDescription


def generate_launch_description():
    default_params = os.path.join(get_package_share_directory("shepf_ros"), "config", "estimator.yaml")
    params_file = LaunchConfiguration("params_file")
    use_sim_time = LaunchConfiguration("use_sim_time")
    return LaunchDescription([
        DeclareLaunchArgument("params_file", default_value=default_params,
                              description="estimator parameter file (ROS 2 format)"),
        DeclareLaunchArgument("use_sim_time", default_value="false",
                              description="follow /clock (e.g. ros2 bag play --clock)"),
        Node(
            package="shepf_ros",
            executable="estimator",
            name="estimator",
            output="screen",
            parameters=[params_file, {"use_sim_time": ParameterValue(use_sim_time, value_type=bool)}],
        ),
    ])
