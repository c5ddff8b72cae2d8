"""Regimes of the benchmark: the sensors that are simulated, and what the filters are told.

``matched``
    The base-turn flight with the default sensors (GNSS 1 Hz 3 m / 5 m, baro 5 Hz 2 m,
    velocity and IMU 10 Hz with per-run biases). The filters start from the true statistics:
    ``R0`` = the fix and baro variances, ``velocity_var`` / ``acceleration_var`` = the input
    noise, the bias states' priors = the true bias distributions, no random walk on the
    biases (they are constant within a run), and level flight exactly level (the vertical-speed
    evidence's ``level_vertical_speed_var``, where the model has it).

``misspecified``
    The same flights and priors, but the filters start from the paper's noise (sec. 3.2):
    ``Q0 = diag(1, 1, 1, 0.005)`` per 0.1 s step and ``R0 = diag(0.005, 0.005, 1)`` (baro as the
    GNSS up row). In this model the position part of Q0 is the velocity input's noise
    (``velocity_var = Q0_pos / dt^2``: 10 m/s) and its psi part the heading model error
    (``Q0_psi / dt`` on both lateral sub-models). ``q_scale`` / ``r_scale`` multiply Q0 / R0 (the
    benchmark's ``--sweep``). The paper's non-adaptive SR-UKF keeps these values: it is the
    baseline; the adaptive methods estimate their way out.

``surveillance``
    The flight as a ground receiver sees it over ADS-B (``SimConfig.surveillance``): fixes,
    velocities and baro at 1 Hz with 5-20 s gaps, 10 m fixes, 0.5 m/s velocity, no IMU, a 60 m
    baro bias. The filters get the true noise; the baro bias is unknown to them (prior
    ``(100 m)^2``): no one knows the day's pressure offset.

In every regime the measurements are passed *without* their own covariance, so that every
filter works from its ``R0`` (fixed or adaptive); a ROS user would normally pass the NavSatFix
covariance instead.
"""
from __future__ import annotations

import dataclasses

import numpy as np

from shepf_ros.core.hybrid_model import HybridModel
from shepf_ros.sim.simulator import SimConfig

REGIMES = ("matched", "misspecified", "surveillance")
PAPER_Q0 = np.array([1.0, 1.0, 1.0, 0.005])  # per 0.1 s step: n, e, d [m^2], psi [rad^2]
PAPER_R0 = np.array([0.005, 0.005, 1.0, 1.0])  # north, east, up, baro [m^2]
UNKNOWN_BARO_BIAS_VAR = 100.0**2  # m^2
KNOWN = 1e-12  # variance of a quantity the filter is told exactly


def sim_config(regime: str, duration_scale: float = 1.0) -> SimConfig:
    """The simulator configuration of ``regime``."""
    _check(regime)
    cfg = SimConfig.surveillance() if regime == "surveillance" else SimConfig()
    return cfg.scaled(duration_scale) if duration_scale < 1 else cfg


def regime_model(regime: str, model: HybridModel, cfg: SimConfig, q_scale: float = 1.0,
                 r_scale: float = 1.0) -> HybridModel:
    """``model`` with the noise the filters are told in ``regime`` (module docstring)."""
    _check(regime)
    layout = model.layout
    P0 = model.P0.copy()
    if layout.has("bv_n"):
        P0[layout.indices_of(("bv_n", "bv_e", "bv_d"))] = max(cfg.velocity_bias_sigma_mps**2, KNOWN)
    if layout.has("b_baro"):  # the filters' prior mean is zero: a known nonzero bias is not "known"
        unknown = regime == "surveillance" or cfg.baro_bias_m != 0
        known = max(cfg.baro_bias_sigma_m**2, KNOWN)
        P0[layout.index("b_baro")] = UNKNOWN_BARO_BIAS_VAR if unknown else known
    process = dataclasses.replace(model.process, velocity_bias=0.0, baro_bias=0.0)
    truth = dataclasses.replace(
        model, P0=P0, process=process,
        velocity_var=np.full(3, cfg.velocity_sigma_mps**2),
        acceleration_var=max(cfg.imu_sigma_mps2**2 + cfg.imu_bias_sigma_mps2**2, KNOWN),
        R0=np.array([cfg.fix_sigma_h_m**2, cfg.fix_sigma_h_m**2, cfg.fix_sigma_v_m**2, cfg.baro_sigma_m**2]),
        level_vertical_speed_var=None if model.level_vertical_speed_var is None else KNOWN)
    if regime != "misspecified":
        return truth
    dt = model.dt_nominal
    Q0 = PAPER_Q0 * q_scale
    process = dataclasses.replace(process, heading_hold=Q0[3] / dt, turning=Q0[3] / dt)
    return dataclasses.replace(truth, process=process, velocity_var=Q0[:3] / dt**2, R0=PAPER_R0 * r_scale)


def _check(regime: str) -> None:
    if regime not in REGIMES:
        raise ValueError(f"regime must be one of {REGIMES}, got {regime!r}")
