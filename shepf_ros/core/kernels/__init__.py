"""Compiled kernels (numba, float64, ``cache=True``) of the hybrid step's hot path.

Each kernel is a fused version of numpy code that stays in the package as the reference
implementation (the oracle of the tests, and the fallback):

=======================  ====================================================================
kernel (module)          numpy reference
=======================  ====================================================================
``time_update``          ``sr_ukf.time_update`` with ``dynamics.propagate`` as the process
(:mod:`.process`)        model (sigma points, propagation, angle-aware mean, factor by QR, the
                         rank-1 downdate of the centre point when W0c < 0, and on request the
                         smoother's cross-covariance, ``cross``)
``predict_meas``         ``sr_ukf.predict_measurement`` with ``Observer.predict`` (every row
(:mod:`.measurement`)    kind: fix north / east, GNSS height, baro, track, turn rate)
``correct``              ``sr_ukf.measurement_update`` + ``bank.log_normal`` (S_y by Cholesky
(:mod:`.measurement`)    of ``P_zz + R``, the gain by two triangular solves, the unscented
                         Joseph-form posterior factor by QR)
``cholupdate``           ``linalg.cholupdate`` (rank-1 update / downdate, batched)
(:mod:`.factor`)
``group_moments``,       ``bank.mixture_moments`` (one group), ``smoother_forward.group_moments``,
``cross_moments``        ``smoother_forward.weighted_sum`` (the smoother's record of a particle
(:mod:`.grouped`)        step, from the factors)
``fix_expansion``        the fix rows' geodesy to second order (``GEO_POLY``, :mod:`.geo_modes`)
(:mod:`.expansion`)
``input_maps``           ``estimators.step_context``'s input maps (tangent plane)
(:mod:`.geodetic`)
``guard_probabilities``  ``transitions._fire_probability`` over a model's guards (one and two
(:mod:`.guards`)         rows; the bivariate normal CDF by quadrature)
=======================  ====================================================================

The switch (``SHEPF_KERNELS=numpy``): :mod:`.switch`; how the kernels are compiled (at import,
for one signature each) and cached: :mod:`.compilation`. The kernels' helpers: :mod:`.tiles`
(the layout of the filter kernels), :mod:`.angles` (angle wrapping, series), :mod:`.factor`
(square-root factors), :mod:`.geodetic` (exact geodesy); their constants: :mod:`.constants`.
"""
from __future__ import annotations

import time

from .constants import TILE
from .geo_modes import GEO_GREAT_CIRCLE, GEO_POLY, GEO_TANGENT, POLY_SIZE, poly_error_bound
from .switch import HAVE_NUMBA, backend, enabled, set_backend, using

__all__ = ["COMPILE_SECONDS", "GEO_GREAT_CIRCLE", "GEO_POLY", "GEO_TANGENT", "HAVE_NUMBA", "POLY_SIZE",
           "TILE", "backend", "enabled", "poly_error_bound", "set_backend", "using"]
COMPILE_SECONDS = 0.0  # time the import spent compiling or loading the kernels

if HAVE_NUMBA:  # importing the kernels compiles them, or loads them from the cache
    _t0 = time.perf_counter()
    from .expansion import _fix_rows_poly, cloud_radius, fix_expansion
    from .factor import cholupdate
    from .geodetic import input_maps
    from .grouped import cross_moments, group_moments
    from .guards import guard_probabilities
    from .measurement import correct, predict_meas
    from .process import time_update

    COMPILE_SECONDS = time.perf_counter() - _t0
    __all__ += ["_fix_rows_poly", "cholupdate", "cloud_radius", "correct", "cross_moments", "fix_expansion",
                "group_moments", "guard_probabilities", "input_maps", "predict_meas", "time_update"]
