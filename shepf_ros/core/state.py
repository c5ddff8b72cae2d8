"""The continuous state vector: its layout, and the residual and mean functions of its angles.

The layout comes from the model file: the four base states, then the optional bias states it
declares (``bias_states`` in the model file):

=========  ======  ==========================================================================
name       unit    meaning
=========  ======  ==========================================================================
n, e, d    m       position in the WGS-84 tangent plane, NED at the datum (``map_ned``)
psi        rad     track azimuth: direction of the horizontal ground velocity in the datum's
                   axes, clockwise from the datum's north, in [0, 2 pi)
omega      rad/s   turn rate, d psi / dt (optional; without it the turn rate comes from the
                   inputs)
bv_n/e/d   m/s     bias of the velocity input, in the aircraft's local NED axes (optional)
b_baro     m       barometric altitude minus geodetic height (optional)
=========  ======  ==========================================================================

The filters never know which component is an angle: they get :meth:`StateLayout.residual` and
:meth:`StateLayout.mean` injected (as FilterPy's ``residual_x`` / ``x_mean_fn``).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .frames import wrap_pi

TWO_PI = 2.0 * np.pi
BASE_STATES = ("n", "e", "d", "psi")
TURN_RATE_STATE = "omega"
VELOCITY_BIAS_STATES = ("bv_n", "bv_e", "bv_d")
BARO_BIAS_STATE = "b_baro"


@dataclass(frozen=True)
class StateLayout:
    """Names of the state components, in order, and which of them are angles [rad]."""

    names: tuple[str, ...]
    angles: tuple[int, ...]

    @staticmethod
    def build(velocity_bias: bool, baro_bias: bool, turn_rate: bool = False) -> StateLayout:
        names = (BASE_STATES + ((TURN_RATE_STATE,) if turn_rate else ())
                 + (VELOCITY_BIAS_STATES if velocity_bias else ())
                 + ((BARO_BIAS_STATE,) if baro_bias else ()))
        return StateLayout(names, (names.index("psi"),))

    @property
    def dim(self) -> int:
        return len(self.names)

    def index(self, name: str) -> int:
        return self.names.index(name)

    def has(self, name: str) -> bool:
        return name in self.names

    def indices_of(self, names: tuple[str, ...]) -> np.ndarray:
        """Indices (k,) of ``names`` in the state."""
        return np.array([self.names.index(n) for n in names], int)

    def residual(self, X: np.ndarray, x: np.ndarray) -> np.ndarray:
        """``X - x`` with angle components wrapped to [-pi, pi). X: (..., n), x broadcastable."""
        D = X - x
        for i in self.angles:
            D[..., i] = wrap_pi(D[..., i])
        return D

    def normalize(self, X: np.ndarray) -> np.ndarray:
        """Angles wrapped to [0, 2 pi), in place; returns X."""
        for i in self.angles:
            X[..., i] = np.mod(X[..., i], TWO_PI)
        return X

    def mean(self, X: np.ndarray, W: np.ndarray, axis: int) -> np.ndarray:
        """Weighted mean along ``axis`` (weights sum to one, may be negative).

        Angles are averaged as wrapped offsets from the first element, so points on both sides
        of 0/360 deg average near them. X: (..., K, ..., n); W: (K,) or broadcastable to
        X[..., 0] along ``axis``.
        """
        ref = np.take(X, [0], axis=axis)
        D = self.residual(X, ref)
        Wb = W if W.ndim == X.ndim else np.expand_dims(W, -1)
        m = np.take(ref, 0, axis=axis) + np.sum(Wb * D, axis=axis)
        return self.normalize(m)
