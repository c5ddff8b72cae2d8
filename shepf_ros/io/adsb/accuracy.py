"""ADS-B position quality (NACp, NUCp) -> the fix's covariance (ENU, m^2).

NACp (DO-260A/B, ADS-B version 1-2; from the operational status or target state messages)
bounds the horizontal error with 95 % probability (EPU); NUCp (DO-260, version 0; from the
position message's type code) gives the 95 % containment radius mu. Either bound R is a
circle holding 95 % of a two-dimensional Gaussian with equal axes: 1-sigma per axis =
R / sqrt(chi2_2(0.95)) = R / 2.448. An unknown quality (0) gives no covariance (the model
file's R0 serves).
"""
from __future__ import annotations

import numpy as np

from ...estimation.samples import COVARIANCE_TYPE_DIAGONAL_KNOWN, COVARIANCE_TYPE_UNKNOWN
from ..tables.columns import CHI2_2D_95_RADIUS, NACP_EPU_M
from ..tables.columns import NM_M as NM

NUCP_MU_M = {9: 3.0, 8: 10.0, 7: 0.05 * NM, 6: 0.1 * NM, 5: 0.25 * NM, 4: 0.5 * NM, 3: 1.0 * NM,
             2: 5.0 * NM, 1: 10.0 * NM}
VERTICAL_PER_HORIZONTAL = 2.0  # GNSS height: sigma taken twice the horizontal one


def horizontal_sigma(nac_p: int | None, nuc_p: int | None) -> float | None:
    """1-sigma [m] per horizontal axis from NACp (preferred) or NUCp, or None if unknown."""
    bound = NACP_EPU_M.get(nac_p) if nac_p is not None else None
    if bound is None and nuc_p is not None:
        bound = NUCP_MU_M.get(nuc_p)
    return None if bound is None else bound / CHI2_2D_95_RADIUS


def fix_covariance(sigma_m: float | None) -> tuple[np.ndarray | None, int]:
    """``(covariance_enu (3, 3) [m^2] or None, NavSatFix covariance type)`` of a horizontal
    1-sigma: diagonal, the vertical :data:`VERTICAL_PER_HORIZONTAL` times the horizontal."""
    if sigma_m is None:
        return None, COVARIANCE_TYPE_UNKNOWN
    v = sigma_m**2
    return np.diag([v, v, v * VERTICAL_PER_HORIZONTAL**2]), COVARIANCE_TYPE_DIAGONAL_KNOWN
