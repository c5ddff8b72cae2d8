"""Fixtures of the new core's tests (helpers live in core_helpers.py)."""
from __future__ import annotations

import pytest
from core_helpers import flight


@pytest.fixture(scope="session")
def short_flight():
    return flight(0.5, 0)
