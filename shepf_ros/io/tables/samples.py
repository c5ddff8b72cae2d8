"""A flight's rows -> the estimator's input samples, as the shared OpenSky bags were made.

Each row gives up to three samples (``shepf_ros/estimation/samples.py``):

* a :class:`FixSample` at ``last_position`` when the table has it, else at ``timestamp``:
  latitude, longitude [deg], altitude = ``geoaltitude`` [ft -> m] or NaN (REP 145: none);
  diagonal covariance in ENU [m^2], horizontal 1-sigma from the NACp (the EPU as the 2-D
  95 % radius, :func:`~shepf_ros.io.tables.columns.nacp_sigma_m`), else 15 m; vertical 25 m;
  type APPROXIMATED, as in the bags (a category's bound or a generic guess, not a receiver's
  own covariance; the pipeline uses the diagonal of every type but UNKNOWN). A row whose
  ``last_position`` repeats the previous row's brings no fix (OpenSky forward-fills a stale
  position: ``stale_position``), nor does a NaN latitude or longitude (``position_missing``);
* an :class:`AltitudeSample` at ``timestamp``: ``altitude`` (barometric, 1013.25 hPa) [ft -> m],
  as the bags' ``/altitude``; none where it is NaN (``altitude_missing``);
* a :class:`VelocitySample` at ``timestamp`` from ``groundspeed`` [kt], ``track`` [deg from
  true north] and ``vertical_rate`` [ft/min, up]: ENU (as the bags' ``/velocity`` TwistStamped)
  turned to local NED as :func:`shepf_ros.io.convert.twist_to_sample` does; none where one of
  them is NaN (``velocity_missing``). A flight's ``track`` column written as a signed byte
  (values in [-128, 128) that the flight's motion reads modulo 256) is read back first
  (:mod:`~shepf_ros.io.tables.track_byte`), its rows counted (``track_signed_byte``).

The samples come sorted by stamp (a stale ``last_position`` is earlier than its row), so the
pipeline's latency window never drops one as late.
"""
from __future__ import annotations

import math
from collections import Counter

import numpy as np
import pandas as pd

from shepf_ros.core.frames import ENU_NED
from shepf_ros.estimation.samples import (
    COVARIANCE_TYPE_APPROXIMATED,
    AltitudeSample,
    FixSample,
    Sample,
    VelocitySample,
)
from shepf_ros.io.tables.columns import (
    DEFAULT_SIGMA_H_M,
    DEFAULT_SIGMA_V_M,
    FT_M,
    FT_PER_MIN_MPS,
    KT_MPS,
    nacp_sigma_m,
)
from shepf_ros.io.tables.track_byte import repair_signed_byte_track


def fix_covariance_enu(nacp: float) -> np.ndarray:
    """(3, 3) diagonal ENU covariance [m^2] of a fix with this NACp (NaN: the default)."""
    sigma_h = nacp_sigma_m(nacp)
    sigma_h = DEFAULT_SIGMA_H_M if math.isnan(sigma_h) else sigma_h
    return np.diag([sigma_h**2, sigma_h**2, DEFAULT_SIGMA_V_M**2])


def velocity_ned(groundspeed_kt: float, track_deg: float, vertical_rate_fpm: float) -> np.ndarray:
    """(3,) ground velocity [m/s] in local NED axes from the ADS-B velocity fields."""
    speed = groundspeed_kt * KT_MPS
    track = math.radians(track_deg)
    v_enu = np.array([speed * math.sin(track), speed * math.cos(track), vertical_rate_fpm * FT_PER_MIN_MPS])
    return ENU_NED @ v_enu


def flight_samples(rows: pd.DataFrame) -> tuple[list[Sample], Counter]:
    """The samples of one flight's rows (normalised, sorted by ``t_s``), sorted by stamp, and the
    counts of the rows' parts that gave none (by reason)."""
    counts: Counter = Counter()
    samples: list[Sample] = []
    previous_fix_t = math.nan
    covariances: dict[float, np.ndarray] = {}
    track = repair_signed_byte_track(rows["t_s"].to_numpy(), rows["latitude"].to_numpy(),
                                     rows["longitude"].to_numpy(), rows["track"].to_numpy())
    if track is not None:
        rows = rows.assign(track=track)
        counts["track_signed_byte"] = int(np.isfinite(track).sum())
    for r in rows.itertuples(index=False):
        if not (math.isfinite(r.latitude) and math.isfinite(r.longitude)):
            counts["position_missing"] += 1
        elif r.fix_t_s == previous_fix_t:
            counts["stale_position"] += 1
        else:
            key = r.nacp if math.isfinite(r.nacp) else math.nan
            cov = covariances.get(key)
            if cov is None:
                cov = covariances.setdefault(key, fix_covariance_enu(r.nacp))
            alt = r.geoaltitude * FT_M if math.isfinite(r.geoaltitude) else math.nan
            stamp = r.fix_t_s if math.isfinite(r.fix_t_s) else r.t_s
            samples.append(FixSample(stamp, r.latitude, r.longitude, alt, covariance_enu=cov,
                                     covariance_type=COVARIANCE_TYPE_APPROXIMATED))
            previous_fix_t = r.fix_t_s
        if math.isfinite(r.altitude):
            samples.append(AltitudeSample(r.t_s, r.altitude * FT_M))
        else:
            counts["altitude_missing"] += 1
        if math.isfinite(r.groundspeed) and math.isfinite(r.track) and math.isfinite(r.vertical_rate):
            samples.append(VelocitySample(r.t_s, velocity_ned(r.groundspeed, r.track, r.vertical_rate)))
        else:
            counts["velocity_missing"] += 1
    samples.sort(key=lambda s: s.stamp)  # stable: a row's fix, altitude, velocity stay in order
    return samples, counts
