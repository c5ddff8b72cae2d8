"""Measurement model ``y = h(x)`` (paper eq. 33) in a metric measurement space.

The filters never subtract latitudes: the geodetic position predicted by a state is turned
into metres north / east of the *measured* fix with the local radii of curvature, so the
measured value becomes ``(0, 0, h)`` and every residual and covariance is in metres.
Heights stay as heights [m] (same reference as the datum height).
"""
from __future__ import annotations

import numpy as np

from .geodesy import (
    Datum,
    geodetic_residual_to_metres,
    great_circle_ned_to_geodetic,
    ned_to_geodetic,
)
from .types import Measurement


class MeasurementModel:
    """NED state -> geodetic, with the projection chosen in the model file."""

    def __init__(self, datum: Datum, projection: str = "tangent_plane"):
        self.datum = datum
        self._to_geodetic = ned_to_geodetic if projection == "tangent_plane" else great_circle_ned_to_geodetic

    def geodetic(self, X: np.ndarray):
        """X: (..., 4) states -> (lat [deg], lon [deg], h [m]) each (...)."""
        return self._to_geodetic(X[..., 0], X[..., 1], X[..., 2], self.datum)

    def metric(self, X: np.ndarray, y: Measurement) -> np.ndarray:
        """Predicted measurement of states X (..., 4) in the metric space of y: (..., m).

        Rows: metres north and east of y's lat/lon (when present), then height [m].
        """
        lat, lon, h = self.geodetic(X)
        rows = []
        if y.present[0]:
            h_ref = y.values[2] if y.present[2] else self.datum.h_m
            dn, de = geodetic_residual_to_metres(lat - y.values[0], lon - y.values[1], y.values[0], h_ref)
            rows += [dn, de]
        if y.present[2]:
            rows.append(h)
        return np.stack(np.broadcast_arrays(*rows), axis=-1)

    @staticmethod
    def metric_value(y: Measurement) -> np.ndarray:
        """The measured value in its own metric space: (m,)."""
        out = [0.0, 0.0] if y.present[0] else []
        if y.present[2]:
            out.append(float(y.values[2]))
        return np.array(out)
