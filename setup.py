"""ament_python / pip build script for shepf_ros.

Data files (model and parameter files, the embedded recording) live inside the Python
package (``shepf_ros/data``) and are found at run time with ``importlib.resources``; they are
also installed to ``share/shepf_ros`` for ROS users (colcon). An editable pip install does
not install ``data_files``, so no code may depend on the share directory.
"""
from glob import glob

from setuptools import find_packages, setup

PACKAGE = "shepf_ros"

setup(
    name=PACKAGE,
    version="0.1.0",
    description="Stochastic hybrid estimation (ASR-UPF) of aircraft position, azimuth and flight mode",
    license="BSD-3-Clause",
    python_requires=">=3.10",
    packages=find_packages(exclude=["test", "test.*"]),
    package_data={PACKAGE: ["data/*.yaml", "data/*.md", "data/demo_flight/*"]},
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + PACKAGE]),
        ("share/" + PACKAGE, ["package.xml"]),
        ("share/" + PACKAGE + "/config", glob("config/*.yaml")),
        ("share/" + PACKAGE + "/launch", glob("launch/*.launch.py")),
    ],
    install_requires=["numpy", "scipy", "numba", "pyyaml", "rosbags", "pymavlink", "matplotlib", "tqdm",
                      "pandas", "pyarrow", "dask", "distributed", "rs1090>=0.7,<0.8"],
    extras_require={
        # Only for machines without a ROS 2 install: a ROS machine already has rclpy.
        "ros": ["ros-jazzy-rclpy[fastrtps]", "ros-jazzy-common-interfaces"],
        "test": ["pytest", "pytest-xdist", "filterpy", "pymap3d", "ruff", "mypy", "polars"],
    },
    zip_safe=True,
    entry_points={
        "console_scripts": [
            "estimator = shepf_ros.ros.estimator_node:main",
            "mavlink_bridge = shepf_ros.ros.mavlink_bridge_node:main",
            "replay = shepf_ros.io.replay.cli:main",
            "shepf-replay = shepf_ros.io.replay.cli:main",
            "shepf-bench = shepf_ros.sim.benchmark:main",
            "shepf-sim = shepf_ros.sim.record:main",
            "shepf-adsb = shepf_ros.io.adsb.cli:main",
            "adsb_tracker = shepf_ros.ros.adsb_tracker_node:main",
            "shepf-fleet = shepf_ros.io.tables.fleet:main",
        ],
    },
)
