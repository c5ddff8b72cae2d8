"""The simulated sensors: noisy, time-stamped samples of a simulated flight's truth
(:func:`simulate_sensors`, called by :func:`shepf_ros.sim.simulator.simulate_flight`).

Sensors (each on its own rate grid from t = 0, optional Gaussian stamp jitter):

* GNSS fix: true lat/lon/h plus white noise of std ``fix_sigma_h_m`` north/east and
  ``fix_sigma_v_m`` up [m]; NavSatFix-style diagonal ENU covariance (REP 145) with those values;
* barometric altitude: true altitude + a per-run bias + white noise ``baro_sigma_m``; the bias is
  ``baro_bias_m`` plus, when ``baro_bias_sigma_m > 0``, a per-run draw ``N(0, baro_bias_sigma_m)``;
* velocity: true local-NED ground velocity + a per-run constant bias (each axis drawn
  ``N(0, velocity_bias_sigma_mps)``) + white noise ``velocity_sigma_mps``;
* IMU: true local-NED kinematic acceleration (gravity removed) + per-run bias
  (``N(0, imu_bias_sigma_mps2)``) + white noise ``imu_sigma_mps2``; ``imu_rate_hz = 0`` means no IMU.

Reception gaps (``gap_every_s`` not None): outages of the receiver that delivers the fixes,
velocities and baro altitudes (one source, as ADS-B messages seen from the ground; the IMU, if
any, is on board and unaffected). From t = 0 the time to the next gap start is drawn uniformly
from ``gap_every_s`` and each gap's duration from ``gap_duration_s``; no fix, velocity or
altitude is recorded with a stamp in a closed gap [t0, t1]. The noise is drawn for every
stamp before the gaps are cut out, so a flight with gaps is the same flight without them minus
the dropped samples. :meth:`SimConfig.surveillance` gives that regime's configuration.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from shepf_ros.core import geodesy
from shepf_ros.estimation.samples import (
    COVARIANCE_TYPE_DIAGONAL_KNOWN,
    AltitudeSample,
    FixSample,
    ImuSample,
    VelocitySample,
)
from shepf_ros.sim.flight import SimConfig


def _stamps(rate_hz: float, t_end: float, jitter: float, rng: np.random.Generator) -> np.ndarray:
    period = 1.0 / rate_hz
    base = np.arange(math.floor(t_end / period + 1e-9) + 1) * period  # (S,)
    if jitter > 0:
        base = base + np.clip(rng.normal(0.0, jitter, base.size), -0.4 * period, 0.4 * period)
        base = np.sort(np.clip(base, 0.0, t_end))
    return base


def _draw_gaps(cfg: SimConfig, t_end: float, rng: np.random.Generator) -> list[tuple[float, float]]:
    """Reception gaps (t0, t1) [s] starting before ``t_end`` (see the module docstring)."""
    gaps: list[tuple[float, float]] = []
    if cfg.gap_every_s is None:
        return gaps
    t = 0.0
    while (t0 := t + rng.uniform(*cfg.gap_every_s)) < t_end:
        t = t0 + rng.uniform(*cfg.gap_duration_s)
        gaps.append((float(t0), float(t)))
    return gaps


def _outside(stamps: np.ndarray, gaps) -> np.ndarray:
    """Mask (S,) of the stamps lying in no closed gap."""
    keep = np.ones(stamps.size, dtype=bool)
    for t0, t1 in gaps:
        keep &= (stamps < t0) | (stamps > t1)
    return keep


def _interp(times, t, values) -> np.ndarray:
    """Linear interpolation of the columns of ``values`` (K, C) at ``times`` (S,) -> (S, C)."""
    return np.column_stack([np.interp(times, t, values[:, i]) for i in range(values.shape[1])])


class SensorStreams(NamedTuple):
    """One flight's samples (the module docstring), its reception gaps (t0, t1) [s] (closed;
    empty without) and the noise drawn for it (``SimulatedFlight.true_noise``)."""

    fixes: list[FixSample]
    altitudes: list[AltitudeSample]
    velocities: list[VelocitySample]
    imu: list[ImuSample]
    true_noise: dict
    gaps: list[tuple[float, float]]


def simulate_sensors(cfg: SimConfig, t: np.ndarray, geodetic_true: np.ndarray, v_loc: np.ndarray,
                     a_loc: np.ndarray, rngs: Sequence[np.random.Generator]) -> SensorStreams:
    """The sensor samples of the truth on the grid ``t`` (K,) [s]: ``geodetic_true`` (K, 3) lat,
    lon [deg], h [m]; ``v_loc``, ``a_loc`` (K, 3) the velocity [m/s] and acceleration [m/s^2] in
    the aircraft's local NED axes. ``rngs``: the random streams of the sensor biases, the fix,
    baro, velocity and IMU noise, the stamp jitter and the reception gaps, in that order."""
    rng_bias, rng_fix, rng_baro, rng_vel, rng_imu, rng_jit, rng_gap = rngs
    h = geodetic_true[:, 2]
    t_end = float(t[-1])
    jit = cfg.stamp_jitter_s
    vel_bias = rng_bias.normal(0.0, cfg.velocity_bias_sigma_mps, 3)
    imu_bias = rng_bias.normal(0.0, cfg.imu_bias_sigma_mps2, 3)
    baro_bias = cfg.baro_bias_m
    if cfg.baro_bias_sigma_m > 0:  # the stream's 7th draw, only then (flights without it unchanged)
        baro_bias += float(rng_bias.normal(0.0, cfg.baro_bias_sigma_m))
    gaps = _draw_gaps(cfg, t_end, rng_gap)

    ts = _stamps(cfg.fix_rate_hz, t_end, jit, rng_jit)
    geo = _interp(ts, t, geodetic_true)
    noise = rng_fix.normal(0.0, 1.0, (ts.size, 3)) * [cfg.fix_sigma_h_m, cfg.fix_sigma_h_m, cfg.fix_sigma_v_m]
    keep = _outside(ts, gaps)
    dlat, dlon = geodesy.metres_to_geodetic_residual(noise[:, 0], noise[:, 1], geo[:, 0], geo[:, 2])
    cov_enu = np.diag([cfg.fix_sigma_h_m**2, cfg.fix_sigma_h_m**2, cfg.fix_sigma_v_m**2])
    fixes = [
        FixSample(float(s), float(la), float(lo), float(hh), covariance_enu=cov_enu.copy(),
                  covariance_type=COVARIANCE_TYPE_DIAGONAL_KNOWN)
        for s, la, lo, hh in zip(ts, geo[:, 0] + dlat, geodesy.wrap_lon_deg(geo[:, 1] + dlon),
                                 geo[:, 2] + noise[:, 2], strict=True)
    ]
    fixes = [s for s, k in zip(fixes, keep, strict=True) if k]

    ts = _stamps(cfg.baro_rate_hz, t_end, jit, rng_jit)
    alt = np.interp(ts, t, h) + baro_bias + rng_baro.normal(0.0, cfg.baro_sigma_m, ts.size)
    var = cfg.baro_sigma_m**2
    keep = _outside(ts, gaps)
    altitudes = [AltitudeSample(float(s), float(a), var) for s, a in zip(ts[keep], alt[keep], strict=True)]

    ts = _stamps(cfg.velocity_rate_hz, t_end, jit, rng_jit)
    vel = _interp(ts, t, v_loc) + vel_bias + rng_vel.normal(0.0, cfg.velocity_sigma_mps, (ts.size, 3))
    keep = _outside(ts, gaps)
    velocities = [VelocitySample(float(s), v) for s, v in zip(ts[keep], vel[keep], strict=True)]

    imu = []
    if cfg.imu_rate_hz > 0:
        ts = _stamps(cfg.imu_rate_hz, t_end, jit, rng_jit)
        acc = _interp(ts, t, a_loc) + imu_bias + rng_imu.normal(0.0, cfg.imu_sigma_mps2, (ts.size, 3))
        imu = [ImuSample(float(s), a) for s, a in zip(ts, acc, strict=True)]

    true_noise = {
        "fix_sigma_h_m": cfg.fix_sigma_h_m,
        "fix_sigma_v_m": cfg.fix_sigma_v_m,
        "baro_sigma_m": cfg.baro_sigma_m,
        "baro_bias_m": baro_bias,
        "baro_bias_sigma_m": cfg.baro_bias_sigma_m,
        "velocity_sigma_mps": cfg.velocity_sigma_mps,
        "velocity_bias_mps": vel_bias.tolist(),
        "velocity_bias_sigma_mps": cfg.velocity_bias_sigma_mps,
        "imu_sigma_mps2": cfg.imu_sigma_mps2,
        "imu_bias_mps2": imu_bias.tolist(),
        "imu_bias_sigma_mps2": cfg.imu_bias_sigma_mps2,
        "stamp_jitter_s": jit,
        "gaps_s": [list(g) for g in gaps],
    }
    return SensorStreams(fixes, altitudes, velocities, imu, true_noise, gaps)
