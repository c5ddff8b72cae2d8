"""Start the shepf_ros ADS-B tracker with config/adsb_tracker.yaml.

    ros2 launch shepf_ros adsb_tracker.launch.py [params_file:=PATH] [source:=HOST:PORT]

``source``: a receiver (``HOST:30005`` Beast, ``HOST:30002`` AVR) or a recording; empty = the
parameter file's. Set the receiver's position (``receiver: [lat, lon, alt_m]``) in the file:
surface positions need it, and it is the origin of ``map_ned``.
"""
import os

from ament_index_python.packages import get_package_share_directory
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from launch import LaunchDescription


def _node(context):
    params = [LaunchConfiguration("params_file").perform(context)]
    source = LaunchConfiguration("source").perform(context)
    if source:
        params.append({"source": source})
    return [Node(package="shepf_ros", executable="adsb_tracker", name="adsb_tracker", output="screen",
                 parameters=params)]


def generate_launch_description():
    default_params = os.path.join(get_package_share_directory("shepf_ros"), "config", "adsb_tracker.yaml")
    return LaunchDescription([
        DeclareLaunchArgument("params_file", default_value=default_params,
                              description="adsb_tracker parameter file (ROS 2 format)"),
        DeclareLaunchArgument("source", default_value="",
                              description="frame source (HOST:PORT or a recording); empty = the file's"),
        OpaqueFunction(function=_node),
    ])
