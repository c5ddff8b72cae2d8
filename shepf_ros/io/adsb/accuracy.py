"""ADS-B position quality (NACp) -> the fix's covariance (ENU, m^2).

NACp (DO-260A/B, ADS-B version 1-2; from the operational status or target state messages)
bounds the horizontal error with 95 % probability (EPU). That bound R is a circle holding 95 %
of a two-dimensional Gaussian with equal axes: 1-sigma per axis = R / sqrt(chi2_2(0.95)) =
R / 2.448. An unknown NACp (none heard yet, or 0) gives no covariance: the model file's R0
serves, adapted by the filter.

The position message's own quality, its type code, is not used: it reads as NUCp under
version 0 and as NIC, an integrity containment radius, under versions 1-2, and without the
version neither is the fix's accuracy. On the shared flight (type code 11, read as NUCp 7,
mu < 92.6 m) the positions scatter 1.7 m across the track in the air and 0.4 m on the surface;
taken as a 37.8 m sigma under the model's 100x floor (``reported_scale_min``), R could not go
below 3.8 m, and the taxi's track sat 1.0 m from held-out positions the straight line between
their neighbours predicted within 0.6 m (decisions.md M12).
"""
from __future__ import annotations

import numpy as np

from ...estimation.samples import COVARIANCE_TYPE_DIAGONAL_KNOWN, COVARIANCE_TYPE_UNKNOWN
from ..tables.columns import CHI2_2D_95_RADIUS, NACP_EPU_M

VERTICAL_PER_HORIZONTAL = 2.0  # GNSS height: sigma taken twice the horizontal one


def horizontal_sigma(nac_p: int | None) -> float | None:
    """1-sigma [m] per horizontal axis from NACp, or None if unknown."""
    bound = NACP_EPU_M.get(nac_p) if nac_p is not None else None
    return None if bound is None else bound / CHI2_2D_95_RADIUS


def fix_covariance(sigma_m: float | None) -> tuple[np.ndarray | None, int]:
    """``(covariance_enu (3, 3) [m^2] or None, NavSatFix covariance type)`` of a horizontal
    1-sigma: diagonal, the vertical :data:`VERTICAL_PER_HORIZONTAL` times the horizontal."""
    if sigma_m is None:
        return None, COVARIANCE_TYPE_UNKNOWN
    v = sigma_m**2
    return np.diag([v, v, v * VERTICAL_PER_HORIZONTAL**2]), COVARIANCE_TYPE_DIAGONAL_KNOWN
