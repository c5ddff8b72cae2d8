"""What the online replay metrics (:mod:`shepf_ros.io.replay.metrics`) share: the horizon that
bounds their windows, a compensated running sum, and numpy's interpolation and gradient
formulas evaluated one sample at a time (so that they give the batch functions' numbers).
"""
from __future__ import annotations

import math

import numpy as np

HORIZON_S = 600.0  # [s] the longest a sample waits for the other streams (metrics module docstring)


class RunningSum:
    """A compensated (Neumaier) running sum: the error does not grow with the count."""

    __slots__ = ("s", "c")

    def __init__(self):
        self.s = 0.0
        self.c = 0.0

    def add(self, x: float) -> None:
        s = self.s
        t = s + x
        if abs(s) >= abs(x):
            self.c += (s - t) + x
        else:
            self.c += (x - t) + s
        self.s = t

    @property
    def value(self) -> float:
        return self.s + self.c if math.isfinite(self.s) else self.s


def interp(x: float, x0: float, x1: float, y0: float, y1: float) -> float:
    """``np.interp`` between two samples (x0 <= x < x1), with numpy's arithmetic."""
    if x == x0:
        return y0
    slope = (y1 - y0) / (x1 - x0)
    y = slope * (x - x0) + y0
    if math.isnan(y):
        y = slope * (x - x1) + y1
        if math.isnan(y) and y0 == y1:
            y = y0
    return y


def gradient(f0, f1, f2, t0, t1, t2) -> float:
    """``np.gradient``'s second-order interior formula for non-uniform spacing."""
    with np.errstate(all="ignore"):
        dx1, dx2 = np.float64(t1 - t0), np.float64(t2 - t1)
        a = -dx2 / (dx1 * (dx1 + dx2))
        b = (dx2 - dx1) / (dx1 * dx2)
        c = dx1 / (dx2 * (dx1 + dx2))
        return float(a * f0 + b * f1 + c * f2)


def slope(f0, f1, t0, t1) -> float:
    """``np.gradient``'s first-order edge formula."""
    with np.errstate(all="ignore"):
        return float(np.float64(f1 - f0) / np.float64(t1 - t0))
