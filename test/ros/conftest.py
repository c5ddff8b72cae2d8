"""Tests that need rclpy or start ROS 2 nodes over DDS: every test collected here is marked ``ros``.

``pytest -m "not ros" test`` runs the unit tests (``test/unit``) alone; the ROS domain and
discovery settings of ``test/conftest.py`` apply to both.
"""
from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parent


def pytest_collection_modifyitems(config, items):
    for item in items:
        if HERE in Path(str(item.path)).resolve().parents:
            item.add_marker(pytest.mark.ros)
