"""Mode evidence from the measured vertical speed: what tells a level mode from a climb or descent.

The vertical sub-models use the velocity sample differently (dynamics.py): climb and descent
integrate its vertical component, constant height sets it to zero, so a filter in a level mode
never looks at the measured vertical speed (why that needed evidence: decisions.md C13). Here
the sample's vertical component is what it is, a measurement, with a density under each
vertical sub-model (speeds [m/s]):

* constant height: the true vertical speed is zero up to the altitude hold's wander, so the
  bias-corrected local down speed ``r = v_d - b_d`` is ``N(0, var_level + var_vd + P_bb)``
  (``var_level`` from the model file, ``var_vd`` the velocity noise per sample, ``P_bb`` the
  filter's variance of the down bias state, if the layout has one), contaminated by a fraction
  ``OUTLIER_FRACTION`` of the climb / descent density: one corrupt velocity sample then costs a
  level mode a factor of at most ``1 / OUTLIER_FRACTION``, not its existence;
* climb and descent: any vertical speed the mode allows; without a prior on the rate it is
  uniform over ``[-v_max, v_max]``, density ``1 / (2 v_max)``.

The level density is capped at the climb / descent one: the evidence can only count *against*
a level mode (a vertical speed too large for level flight), never for it (decisions.md C13).

The step adds this log density to each filter's (mode history's) weight whenever a velocity
sample comes with the measurement. It updates no state: the level sub-model keeps ignoring the
vertical input, and the climb / descent ones integrate it as before.
"""
from __future__ import annotations

import numpy as np

from . import mode_kind
from .bank import LOG_2PI
from .hybrid_model import HybridModel
from .types import Measurement

OUTLIER_FRACTION = 0.01  # of the level density that is the climb / descent one (a corrupt sample)


def log_likelihood(model: HybridModel, var_vd: float, x: np.ndarray, S: np.ndarray, mode: np.ndarray,
                   y: Measurement | None) -> np.ndarray | None:
    """Log density (B,) of y's vertical speed under each filter's mode, or None when it says
    nothing (no velocity sample, or the model has no ``level_vertical_speed_var``).

    var_vd: velocity noise per sample on the local down axis [m^2/s^2]; x (B, n), S (B, n, n)
    the filters' means and lower factors, mode (B,) their modes."""
    if y is None or y.velocity is None or model.level_vertical_speed_var is None:
        return None
    level = mode_kind.level(model.kinds[mode])
    log_free = -np.log(2.0 * model.vertical_speed_max)
    out = np.full(mode.shape, log_free)
    if not level.any():
        return out
    r = np.full(int(level.sum()), float(y.velocity[2]))
    var = np.full(r.shape, model.level_vertical_speed_var + var_vd)
    if model.layout.has("bv_d"):
        k = model.layout.index("bv_d")
        r -= x[level, k]
        var += np.sum(S[level, k, :] ** 2, axis=-1)
    log_hold = -0.5 * (r * r / var + np.log(var) + LOG_2PI)
    mixed = np.logaddexp(np.log1p(-OUTLIER_FRACTION) + log_hold, np.log(OUTLIER_FRACTION) + log_free)
    out[level] = np.minimum(mixed, log_free)
    return out
