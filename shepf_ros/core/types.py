"""Value types exchanged between the estimators and their callers (node, replay, benchmark).

Frames and units, used throughout ``shepf_ros``:

* state ``x = (n, e, d, psi)``: north, east, down [m] of the aircraft in the NED frame at the
  datum, and the track azimuth ``psi`` [rad], clockwise from the datum's north axis, wrapped
  to [0, 2 pi).
* inputs ``u = (v_n, v_e, v_d, a_n, a_e, a_d)``: ground velocity [m/s] and acceleration
  [m/s^2] in the aircraft's *local* NED axes (the estimator rotates them to the datum's axes).
* measurement ``y = (lat, lon, h)``: geodetic latitude and longitude [deg] (WGS-84) and
  height above the ellipsoid [m] (or MSL, consistently with the datum height); any subset of
  the three may be present.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

STATE_DIM = 4
INPUT_DIM = 6
MEAS_DIM = 3
PSI = 3  # index of the azimuth in the state


@dataclass(frozen=True)
class Measurement:
    """A (possibly partial) geodetic measurement.

    ``values``  (3,) lat [deg], lon [deg], h [m]; entries where ``present`` is False are ignored.
    ``present`` (3,) bool, which rows are measured (lat and lon come together).
    ``R``       optional (3,) noise variances [m^2] in (north, east, up) metres, e.g. the
                diagonal of a NavSatFix ``position_covariance`` (ENU, reordered). ``None``
                means "use the model's value". The non-adaptive filters use it; the adaptive
                ones estimate R themselves.
    ``barometric`` True when the height row is a barometric altitude rather than the GNSS
                height: the two have separate noise variances (and adaptive estimates).
    """

    values: np.ndarray
    present: np.ndarray
    R: np.ndarray | None = None
    barometric: bool = False

    @staticmethod
    def fix(lat_deg: float, lon_deg: float, h_m: float, R: np.ndarray | None = None) -> Measurement:
        """A full GNSS fix: all three rows present; R (3,) variances [m^2] N, E, U, optional."""
        R = None if R is None else np.asarray(R, float)
        return Measurement(np.array([lat_deg, lon_deg, h_m], float), np.ones(3, bool), R)

    @staticmethod
    def height(h_m: float, var_m2: float | None = None) -> Measurement:
        """A barometric height-only measurement [m], variance [m^2] optional."""
        R = None if var_m2 is None else np.array([np.nan, np.nan, var_m2])
        return Measurement(np.array([np.nan, np.nan, h_m]), np.array([False, False, True]), R,
                           barometric=True)

    @property
    def noise_rows(self) -> np.ndarray:
        """Indices into the 4 noise variances (north, east, GNSS up, baro up) of present rows."""
        rows = np.flatnonzero(self.present)
        if self.barometric:
            rows = np.where(rows == 2, 3, rows)
        return rows


@dataclass
class Estimate:
    """Fused output of one estimator step.

    ``t``  time [s] of the estimate.
    ``x``  (4,) fused state (n, e, d [m], psi [rad] in [0, 2 pi)).
    ``P``  (4, 4) fused covariance [m^2, m rad, rad^2].
    ``mode_probabilities`` (M,) posterior mode probabilities, model-file order, sums to 1.
    ``map_mode`` index of the most probable mode.
    ``mode_names`` names of the modes, model-file order.
    ``innovation_nis`` normalised innovation squared of the fused prediction for the
        measurement of this step (None without a measurement); used for outlier gating.
    ``diagnostics`` per-step counters: ``n_eff`` (M,) effective sample size per mode (ASR-UPF),
        ``downdate_fallbacks`` (cumulative count), ``resampled`` (modes resampled this step).
    """

    t: float
    x: np.ndarray
    P: np.ndarray
    mode_probabilities: np.ndarray
    map_mode: int
    mode_names: tuple[str, ...]
    innovation_nis: float | None = None
    diagnostics: dict = field(default_factory=dict)

    @property
    def map_mode_name(self) -> str:
        return self.mode_names[self.map_mode]
