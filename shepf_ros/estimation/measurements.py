"""Input samples -> the core's Measurement rows (REP 145 covariance handling included)."""
from __future__ import annotations

import numpy as np

from ..core.types import Measurement
from .samples import COVARIANCE_TYPE_KNOWN, COVARIANCE_TYPE_UNKNOWN, AltitudeSample, FixSample, VelocitySample


def fix_variances(fix: FixSample) -> tuple[np.ndarray | None, bool]:
    """(3,) reported variances [m^2] (north, east, up) of a fix, or None; and whether the
    reported covariance was invalid.

    NavSatFix covariance (ENU m^2) by ``position_covariance_type``: UNKNOWN -> none reported (the
    model file's R0 serves); APPROXIMATED / DIAGONAL_KNOWN / KNOWN -> the diagonal, reordered to
    the core's (north, east, up) (the core models independent rows, so KNOWN off-diagonal terms
    are not used); a non-finite or non-positive diagonal entry counts as not reported (NaN)."""
    cov_type = fix.covariance_type
    if cov_type is None:
        cov_type = COVARIANCE_TYPE_KNOWN if fix.covariance_enu is not None else COVARIANCE_TYPE_UNKNOWN
    if cov_type == COVARIANCE_TYPE_UNKNOWN or fix.covariance_enu is None:
        return None, False
    cov = np.asarray(fix.covariance_enu, dtype=float).reshape(3, 3)
    variances = np.array([cov[1, 1], cov[0, 0], cov[2, 2]])  # ENU -> NEU
    ok = np.isfinite(variances) & (variances > 0)
    if ok.all():
        return variances, False
    return (np.where(ok, variances, np.nan) if ok.any() else None), True


def altitude_measurement(alt: AltitudeSample) -> Measurement:
    """A baro altitude row; a variance of 0 or None means none reported."""
    var = alt.var_m2
    return Measurement.baro(alt.alt_m, var if var is not None and var > 0 else None)


def velocity_measurement(vel: VelocitySample, accel: np.ndarray | None) -> Measurement:
    """The track row of a velocity sample, with the turn-rate row when an IMU sample is at hand."""
    part = Measurement.track(vel.v_ned)
    return part if accel is None else part.merge(Measurement.imu(accel))
