"""Input samples -> the core's Measurement rows (REP 145 covariance handling included).

:data:`ROWS` is the only list of the sample kinds that are measurements (a step's rows; an
IMU sample is an input of the time update and, with a velocity, the turn-rate row): each kind's
builder ``(sample, stamp, inputs) -> (Measurement, problem or None)``, registered with
``@measurement_row(kind)``. ``stamp`` [s] is the step's (the samples of one step may differ by
up to the merge tolerance); ``inputs`` has ``imu_at(t_a, t_b)`` (the buffer); ``problem`` is a
counter name (the sample is still used).
"""
from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from ..core.types import Measurement
from .samples import COVARIANCE_TYPE_KNOWN, COVARIANCE_TYPE_UNKNOWN, AltitudeSample, FixSample, VelocitySample

RowBuilder = Callable[[Any, float, Any], tuple[Measurement, str | None]]
ROWS: dict[str, RowBuilder] = {}  # kind -> builder, in the order a step's source names them


def measurement_row(kind: str):
    """Register the decorated builder as the measurement rows of samples of ``kind``."""
    def register(fn: RowBuilder) -> RowBuilder:
        if kind in ROWS:
            raise ValueError(f"measurement row {kind!r} registered twice")
        ROWS[kind] = fn
        return fn
    return register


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


@measurement_row("fix")
def _fix_rows(fix: FixSample, stamp: float, inputs) -> tuple[Measurement, str | None]:
    variances, invalid = fix_variances(fix)
    row = Measurement.fix(fix.lat_deg, fix.lon_deg, fix.alt_m, variances)
    return row, ("fix_covariance_invalid" if invalid else None)


@measurement_row("altitude")
def _altitude_rows(alt: AltitudeSample, stamp: float, inputs) -> tuple[Measurement, str | None]:
    return altitude_measurement(alt), None


@measurement_row("velocity")
def _velocity_rows(vel: VelocitySample, stamp: float, inputs) -> tuple[Measurement, str | None]:
    return velocity_measurement(vel, inputs.imu_at(stamp, stamp)), None


MEASURED_KINDS = tuple(ROWS)  # ("fix", "altitude", "velocity")
