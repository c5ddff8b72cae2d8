"""Angle wrapping and the series that replace transcendental calls in the kernels.

Transcendental calls are replaced where a series is exact to rounding: ``sin(y) / y`` of the
turn (``|y| <= SINC_SERIES_MAX``), the heading of each sigma point as the centre point's
heading rotated by the small difference (``|d| <= ROT_SERIES_MAX``, cos / sin series), the
track angle of each sigma point as the centre's turned by ``atan`` of the small angle between
them (``|tan| <= ATAN_SERIES_MAX``); beyond those bounds the functions themselves are called,
per lane of the tile (:mod:`.tiles`).
"""
from __future__ import annotations

import math

from .compilation import jit
from .constants import _PI, _TWO_PI


@jit
def _wrap_pi(a):
    """frames.wrap_pi: [-pi, pi) (an angle already there is returned as it is, where numpy
    rounds it through a + pi - pi)."""
    if a >= -_PI and a < _PI:
        return a
    return (a + _PI) % _TWO_PI - _PI


@jit
def _wrap_2pi(a):
    """np.mod(a, 2 pi), exactly."""
    if a >= 0.0 and a < _TWO_PI:
        return a
    return a % _TWO_PI


@jit
def _vwrap_pi(a):
    """_wrap_pi without a call: branch-free for vectorisation (np.mod to an ulp)."""
    b = a + _PI
    return a if (a >= -_PI and a < _PI) else b - _TWO_PI * math.floor(b / _TWO_PI) - _PI


@jit
def _vwrap_2pi(a):
    return a if (a >= 0.0 and a < _TWO_PI) else a - _TWO_PI * math.floor(a / _TWO_PI)


@jit
def _sinc_series(y):
    """sin(y) / y for |y| <= SINC_SERIES_MAX (truncation below 2e-22)."""
    y2 = y * y
    return 1.0 - y2 / 6.0 * (1.0 - y2 / 20.0 * (1.0 - y2 / 42.0 * (1.0 - y2 / 72.0 * (1.0 - y2 / 110.0))))


@jit
def _cos_sin_series(d):
    """(cos d, sin d) for |d| <= ROT_SERIES_MAX (truncation below 3e-21)."""
    d2 = d * d
    c = 1.0 - d2 / 2.0 * (1.0 - d2 / 12.0 * (1.0 - d2 / 30.0 * (1.0 - d2 / 56.0 * (1.0 - d2 / 90.0))))
    s = d * (1.0 - d2 / 6.0 * (1.0 - d2 / 20.0 * (1.0 - d2 / 42.0 * (1.0 - d2 / 72.0 * (
        1.0 - d2 / 110.0)))))
    return c, s


@jit
def _atan_series(z):
    """atan(z) for |z| <= ATAN_SERIES_MAX (truncation below 1e-19 relative)."""
    z2 = z * z
    return z * (1.0 - z2 * (1.0 / 3.0 - z2 * (1.0 / 5.0 - z2 * (1.0 / 7.0 - z2 * (
        1.0 / 9.0 - z2 * (1.0 / 11.0 - z2 * (1.0 / 13.0 - z2 / 15.0)))))))
