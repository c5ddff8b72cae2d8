"""Measurement model ``y = h(x)`` (paper eq. 33, extended) in a metric measurement space.

Rows (``types.ROW_NAMES``), any subset present at a step:

* ``north``, ``east`` [m]: the geodetic position predicted by a state, in metres north / east of
  the *measured* fix (local radii of curvature), so that the measured value is 0 and no
  latitude is ever subtracted from another;
* ``gnss_up`` [m]: geodetic height of the state;
* ``baro`` [m]: geodetic height plus the barometric bias state (when the layout has one);
* ``track`` [rad]: the direction of the bias-corrected velocity sample, mapped into the model
  frame, minus the state's ``psi`` (wrapped); measured value 0. The velocity input thereby
  also measures the track azimuth; its along-track component drives the position (the input),
  its cross-track component corrects ``psi`` (this row), so no sample is counted twice;
* ``turn_rate`` [rad/s] (layouts with a turn-rate state): the state's ``omega`` minus the turn
  rate ``(w_n a_e - w_e a_n) / |w|^2`` of the IMU acceleration ``a`` and the bias-corrected
  input velocity ``w``, both mapped into the model frame; measured value 0.
"""
from __future__ import annotations

import numpy as np

from .frames import wrap_pi
from .geodesy import Datum, geodetic_residual_to_metres, projection_from_ned
from .state import StateLayout
from .types import BARO, EAST, GNSS_UP, NORTH, TRACK, TURN_RATE, Measurement

TRACK_MIN_SPEED = 1.0  # m/s: a slower velocity sample says too little about the track to be used


def speed(v_local: np.ndarray, A: np.ndarray) -> float:
    """Horizontal ground speed [m/s] of a local-NED velocity mapped into the model frame."""
    w = A @ v_local
    return float(np.hypot(w[0], w[1]))


class Observer:
    """State -> measurement rows, with the projection chosen in the model file."""

    def __init__(self, datum: Datum, projection: str, layout: StateLayout):
        self.datum = datum
        self.projection = projection
        self.layout = layout
        self._to_geodetic = projection_from_ned(projection)
        self._vb = layout.indices_of(("bv_n", "bv_e", "bv_d")) if layout.has("bv_n") else None
        self._bb = layout.index("b_baro") if layout.has("b_baro") else None

    def geodetic(self, X: np.ndarray):
        """X: (..., n) states -> (lat [deg], lon [deg], h [m]) each (...)."""
        return self._to_geodetic(X[..., 0], X[..., 1], X[..., 2], self.datum)

    def rows(self, y: Measurement, A: np.ndarray, v_input: np.ndarray) -> np.ndarray:
        """Row indices (m,) of y that are used: the track and turn-rate rows only for a moving
        vehicle, the turn-rate row only with a turn-rate state."""
        rows = y.rows
        slow = speed(v_input, A) < TRACK_MIN_SPEED
        if y.velocity is not None and (slow or speed(y.velocity, A) < TRACK_MIN_SPEED):
            rows = rows[rows != TRACK]
        if TURN_RATE in rows and (slow or not self.layout.has("omega")):
            rows = rows[rows != TURN_RATE]
        return rows

    def predict(self, X: np.ndarray, y: Measurement, rows: np.ndarray, A: np.ndarray,
                v_input: np.ndarray) -> np.ndarray:
        """Predicted rows (..., m) of states X (..., n); A (3, 3) input map at y's time,
        v_input (3,) the step's velocity input (local NED)."""
        if any(r in rows for r in (NORTH, GNSS_UP, BARO)):
            lat, lon, h = self.geodetic(X)
        out = []
        for r in rows:
            if r == NORTH:
                h_ref = y.h_m if np.isfinite(y.h_m) else self.datum.h_m
                dn, de = geodetic_residual_to_metres(lat - y.lat_deg, lon - y.lon_deg, y.lat_deg, h_ref)
                out += [dn, de]
            elif r == GNSS_UP:
                out.append(h)
            elif r == BARO:
                out.append(h + X[..., self._bb] if self._bb is not None else h)
            elif r == TRACK and y.velocity is not None:
                w = self._ground_velocity(X, y.velocity, A)
                out.append(wrap_pi(X[..., 3] - np.arctan2(w[..., 1], w[..., 0])))
            elif r == TURN_RATE and y.acceleration is not None:
                w = self._ground_velocity(X, v_input, A)
                a = A @ y.acceleration
                rate = (w[..., 0] * a[1] - w[..., 1] * a[0]) / (w[..., 0] ** 2 + w[..., 1] ** 2)
                out.append(X[..., self.layout.index("omega")] - rate)
        return np.stack(np.broadcast_arrays(*out), axis=-1)

    def _ground_velocity(self, X: np.ndarray, v_local: np.ndarray, A: np.ndarray) -> np.ndarray:
        """Bias-corrected velocity (..., 3) of states X in the model frame [m/s]."""
        v = np.broadcast_to(v_local, X.shape[:-1] + (3,))
        if self._vb is not None:
            v = v - X[..., self._vb]
        return v @ A.T

    @staticmethod
    def value(y: Measurement, rows: np.ndarray) -> np.ndarray:
        """The measured value (m,) in the metric space of ``predict``."""
        vals = {NORTH: 0.0, EAST: 0.0, GNSS_UP: y.h_m, BARO: y.baro_m, TRACK: 0.0, TURN_RATE: 0.0}
        return np.array([vals[int(r)] for r in rows], float)
