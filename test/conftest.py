"""Shared pytest set-up (test/unit: no rclpy or DDS; test/ros: marked ``ros``).

Every test run gets its own ROS 2 domain (so that parallel runs on one machine never hear each
other) and keeps DDS discovery on this host. This must happen before rclpy is imported by any
test; subprocesses started by tests inherit it.

Under pytest-xdist (``-n``) every worker is a run of its own: the controller draws the run's
domain (or takes the caller's ``ROS_DOMAIN_ID``), the workers inherit it, and worker ``gwK``
moves to the K-th domain after it, so two workers of one run never share a domain either.
"""
import os
import random

DOMAINS = 100  # ROS_DOMAIN_ID 1 .. 100 (Fast DDS's ports are valid up to 101 on Linux)

os.environ.setdefault("ROS_DOMAIN_ID", str(random.SystemRandom().randint(1, DOMAINS)))
_worker = os.environ.get("PYTEST_XDIST_WORKER", "")
if _worker.startswith("gw") and not os.environ.get("SHEPF_TEST_DOMAIN_SET"):
    _base = int(os.environ["ROS_DOMAIN_ID"])
    os.environ["ROS_DOMAIN_ID"] = str((_base - 1 + int(_worker[2:])) % DOMAINS + 1)
    os.environ["SHEPF_TEST_DOMAIN_SET"] = "1"  # once per worker process (conftest re-imports)
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("MPLBACKEND", "Agg")
