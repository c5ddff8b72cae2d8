"""Shared pytest set-up (test/unit: no rclpy or DDS; test/ros: marked ``ros``).

Every test run gets its own ROS 2 domain (so that parallel runs on one machine never hear each
other) and keeps DDS discovery on this host. This must happen before rclpy is imported by any
test; subprocesses started by tests inherit it.
"""
import os
import random

os.environ.setdefault("ROS_DOMAIN_ID", str(random.SystemRandom().randint(1, 100)))
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("MPLBACKEND", "Agg")
