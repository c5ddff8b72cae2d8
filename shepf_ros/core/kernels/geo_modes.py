"""The fix rows' geodesy in the kernels: its modes and the second-order expansion's bound.

The fix rows of the tangent-plane model need the exact WGS-84 ned -> geodetic map (an
iterative latitude, ~15 transcendental calls per sigma point). ``predict_meas`` evaluates it
either exactly (``GEO_TANGENT``, a port of ``geodesy.ned_to_geodetic``) or, for a cloud of
filters near one point, by its second-order Taylor expansion around the cloud's centre
(``GEO_POLY``: ``fix_expansion`` runs the exact algorithm on second-order jets;
:func:`poly_error_bound` bounds the error, and the bank uses it only when the bound is below
``bank.POLY_TOLERANCE_M`` = 1e-8 m, a few times the rounding of the exact path itself, whose
ECEF coordinates of 6.4e6 m carry ~1e-9 m). The great-circle projection is always exact
(``GEO_GREAT_CIRCLE``).
"""
from __future__ import annotations

import math

GEO_POLY, GEO_TANGENT, GEO_GREAT_CIRCLE = 0, 1, 2
POLY_SIZE = 42  # GEO_POLY parameters: p0 (3), values (3), gradients (3, 3), half Hessians (3, 3, 3)
POLY_RHO_M = 6.3e6  # below every distance from the earth's centre the filters can be at [m]


def poly_error_bound(radius_m: float, lat_deg: float) -> float:
    """Bound [m] on the error of the fix rows' second-order expansion (``GEO_POLY``) at every
    point within ``radius_m`` of its centre, near latitude ``lat_deg``.

    The third derivatives of the geodetic map scale as ``1 / (rho^2 cos^2 lat)`` (the east row's
    ``1 / cos lat`` squared by the curvature), so the remainder is ``C r^3 / (rho^2 cos^2 lat)``;
    ``C`` measured against the exact geodesy is at most 0.53 at 0-80 deg latitude, heights -1 to
    10 km, 0.1-5 km from the centre (test_core_kernels.py checks it); the bound takes C = 1.
    """
    c = math.cos(math.radians(min(abs(lat_deg), 89.0)))
    return radius_m**3 / (POLY_RHO_M**2 * c * c)
