"""Angles shared by every layer: wrapping to a half-open interval."""
from __future__ import annotations

import numpy as np

TWO_PI = 2.0 * np.pi


def wrap_pi(a):
    """Wrap angles [rad] to [-pi, pi)."""
    return np.mod(np.asarray(a, dtype=float) + np.pi, TWO_PI) - np.pi


def wrap_deg(a):
    """Wrap angles [deg] to (-180, 180]."""
    return 180.0 - np.mod(180.0 - np.asarray(a, dtype=float), 360.0)
