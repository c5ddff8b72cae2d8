"""Value types exchanged between the estimators and their callers (pipeline, benchmark, tests).

Frames and units, used throughout ``shepf_ros``:

* state ``x``: see :mod:`shepf_ros.core.state` (n, e, d [m] in ``map_ned``, the WGS-84 tangent
  plane NED at the datum; psi [rad]; optional bias states). Its first four components are
  always (n, e, d, psi).
* inputs ``u = (v_n, v_e, v_d, a_n, a_e, a_d)``: ground velocity [m/s] and acceleration
  [m/s^2] in the aircraft's *local* NED axes (the estimator maps them into the model frame).
* measurements: geodetic latitude and longitude [deg] (WGS-84), heights [m] on the datum's
  vertical reference (ellipsoidal or MSL, consistently), velocities in local NED [m/s].
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

INPUT_DIM = 6
# Measurement rows, in this order wherever present. Noise variances are indexed by row:
# north, east, GNSS up, barometric altitude [m^2], then the track and turn-rate rows, whose
# variances come from the inputs' noise divided by the squared ground speed.
ROW_NAMES = ("north", "east", "gnss_up", "baro", "track", "turn_rate")
NORTH, EAST, GNSS_UP, BARO, TRACK, TURN_RATE = range(6)
N_ROWS = len(ROW_NAMES)


@dataclass(frozen=True)
class Measurement:
    """What was measured at one instant; any combination of a fix, a baro altitude and a velocity.

    ``lat_deg``, ``lon_deg`` [deg] of a GNSS fix (NaN: no fix), ``h_m`` its height [m] (NaN: a
    horizontal-only fix, REP 145); ``fix_var`` optional (3,) reported variances [m^2] north,
    east, up (NaN or None entries: not reported). ``baro_m`` barometric altitude [m] (NaN: none),
    ``baro_var`` its reported variance [m^2] or None. ``velocity`` (3,) local-NED ground
    velocity [m/s] or None: a measurement of the track azimuth (the same sample is the input).
    ``acceleration`` (3,) local-NED acceleration [m/s^2] from an IMU, or None: with the
    velocity, a measurement of the turn rate (used by layouts with a turn-rate state).
    """

    lat_deg: float = math.nan
    lon_deg: float = math.nan
    h_m: float = math.nan
    fix_var: np.ndarray | None = None
    baro_m: float = math.nan
    baro_var: float | None = None
    velocity: np.ndarray | None = None
    acceleration: np.ndarray | None = None

    @staticmethod
    def fix(lat_deg: float, lon_deg: float, h_m: float = math.nan, R=None) -> Measurement:
        """A GNSS fix; ``h_m`` NaN for none; ``R`` (3,) reported variances [m^2] N, E, U or None."""
        return Measurement(float(lat_deg), float(lon_deg), float(h_m),
                           None if R is None else np.asarray(R, float))

    @staticmethod
    def baro(h_m: float, var_m2: float | None = None) -> Measurement:
        """The baro row: a barometric altitude [m], reported variance [m^2] optional."""
        return Measurement(baro_m=float(h_m), baro_var=None if var_m2 is None else float(var_m2))

    @staticmethod
    def track(v_local) -> Measurement:
        """A velocity sample [m/s] (local NED) used as a measurement of the track azimuth."""
        return Measurement(velocity=np.asarray(v_local, float))

    @staticmethod
    def imu(a_local) -> Measurement:
        """An IMU acceleration sample [m/s^2] (local NED): with the velocity, a turn-rate measurement."""
        return Measurement(acceleration=np.asarray(a_local, float))

    def merge(self, other: Measurement) -> Measurement:
        """Both measurements as one (rows of ``other`` fill the rows absent here)."""
        def pick(a, b):
            return a if (a is not None and not (isinstance(a, float) and math.isnan(a))) else b
        has_fix = self.has_fix
        return Measurement(
            self.lat_deg if has_fix else other.lat_deg, self.lon_deg if has_fix else other.lon_deg,
            self.h_m if has_fix else other.h_m, self.fix_var if has_fix else other.fix_var,
            pick(self.baro_m, other.baro_m), self.baro_var if not math.isnan(self.baro_m) else other.baro_var,
            pick(self.velocity, other.velocity), pick(self.acceleration, other.acceleration))

    @property
    def has_fix(self) -> bool:
        return not math.isnan(self.lat_deg)

    @property
    def rows(self) -> np.ndarray:
        """Indices (m,) into ``ROW_NAMES`` of the rows present, in order."""
        rows = []
        if self.has_fix:
            rows += [NORTH, EAST]
            if not math.isnan(self.h_m):
                rows.append(GNSS_UP)
        if not math.isnan(self.baro_m):
            rows.append(BARO)
        if self.velocity is not None:
            rows.append(TRACK)
        if self.acceleration is not None:
            rows.append(TURN_RATE)
        return np.array(rows, int)

    def reported_variances(self) -> np.ndarray:
        """(N_ROWS,) variances the measurement states for its rows [m^2]; NaN where none."""
        out = np.full(N_ROWS, np.nan)
        if self.fix_var is not None:
            out[:3] = self.fix_var
        if self.baro_var is not None:
            out[BARO] = self.baro_var
        return out


@dataclass
class Estimate:
    """Fused output of one estimator step.

    ``t`` time [s]; ``x`` (n,) fused state (layout ``state_names``); ``P`` (n, n) covariance;
    ``mode_probabilities`` (M,) posterior, model-file order; ``map_mode`` index of the most
    probable mode; ``mode_names``; ``v_ned`` (3,) ground velocity [m/s] in the model frame's
    axes (bias-corrected input); ``innovation_nis`` normalised innovation squared of this step's
    measurement against the fused prediction (None without one); ``diagnostics``: ``n_eff``
    effective sample size (particle methods), ``downdate_fallbacks`` (cumulative),
    ``resampled``, ``rejected`` (the measurement was gated), noise estimates; ``transition``
    the step's ``smoother_forward.Transition`` when the estimator records them (else None).
    """

    t: float
    x: np.ndarray
    P: np.ndarray
    mode_probabilities: np.ndarray
    map_mode: int
    mode_names: tuple[str, ...]
    state_names: tuple[str, ...] = ("n", "e", "d", "psi")
    v_ned: np.ndarray = field(default_factory=lambda: np.zeros(3))
    innovation_nis: float | None = None
    diagnostics: dict = field(default_factory=dict)
    transition: Any = None

    @property
    def map_mode_name(self) -> str:
        return self.mode_names[self.map_mode]

    @property
    def position(self) -> np.ndarray:
        """(3,) n, e, d [m] in the model frame."""
        return self.x[:3]

    @property
    def psi(self) -> float:
        """Track azimuth [rad] in [0, 2 pi)."""
        return float(self.x[3])
