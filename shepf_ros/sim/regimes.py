"""Noise regimes of the benchmark: what the filters are told about the noise.

``matched``
    The filters start from the true noise of the simulated sensors.

    * ``R0`` (4,) [m^2] = (fix_sigma_h^2, fix_sigma_h^2, fix_sigma_v^2, baro_sigma^2) for the
      north, east, GNSS-up and barometric rows.
    * ``Q0`` (4,) per model step ``dt_nominal`` (0.1 s): the process model dead-reckons with the
      measured velocity and acceleration, so its per-step error is the input error times the
      step. Position rows: ``dt^2 (sigma_v^2 + sigma_bv^2)``, the white velocity noise plus the
      per-run velocity bias treated as white (an approximation: the bias is constant within a
      run). Azimuth row: the turn rate ``w = (v_n a_e - v_e a_n) / V^2`` has the error
      ``da_perp / V + w dv / V``, so ``dt^2 ((sigma_a^2 + sigma_ba^2) + w_max^2 (sigma_v^2 +
      sigma_bv^2)) / V_min^2`` with the slowest planned speed and the largest planned turn rate.

``misspecified``
    The paper's setting (sec. 3.2): the filters start from the model file's ``Q0 = diag(1, 1,
    1, 0.005)`` and ``R0 = diag(0.005, 0.005, 1)`` (baro row = the GNSS-up one) while the sensors
    have the simulator's realistic noise (GNSS 3 m horizontal / 5 m vertical, baro 2 m by
    default). This is the regime in which the paper claims the adaptive particle filter wins.

In both regimes the measurements are passed *without* their own covariance (``R=None``), so
that every filter works from its ``R0`` (fixed or adaptive); a ROS user would normally pass
the NavSatFix covariance instead.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from shepf_ros.sim.simulator import SimConfig

REGIMES = ("matched", "misspecified")


@dataclass(frozen=True)
class FilterNoise:
    """Initial noise given to ``make_estimator``: ``Q0`` (4,) and ``R0`` (4,) variances or None
    (None: the model file's values)."""

    Q0: np.ndarray | None
    R0: np.ndarray | None


def matched_noise(cfg: SimConfig, dt_nominal: float) -> FilterNoise:
    """Q0, R0 equal to the simulator's true noise (see the module docstring)."""
    var_v = cfg.velocity_sigma_mps**2 + cfg.velocity_bias_sigma_mps**2
    var_a = cfg.imu_sigma_mps2**2 + cfg.imu_bias_sigma_mps2**2
    v_min = min(cfg.outbound_speed_mps, cfg.inbound_speed_mps)
    w_max = math.radians(cfg.turn_rate_deg_s)
    q_pos = dt_nominal**2 * var_v
    q_psi = dt_nominal**2 * (var_a + w_max**2 * var_v) / v_min**2
    # zero noise would make a singular filter; keep the variances strictly positive
    floor = 1e-12
    Q0 = np.maximum([q_pos, q_pos, q_pos, q_psi], floor)
    R0 = np.maximum([cfg.fix_sigma_h_m**2, cfg.fix_sigma_h_m**2, cfg.fix_sigma_v_m**2, cfg.baro_sigma_m**2],
                    floor)
    return FilterNoise(Q0=Q0, R0=R0)


def filter_noise(regime: str, cfg: SimConfig, dt_nominal: float) -> FilterNoise:
    """The filters' initial noise for ``regime`` (one of ``REGIMES``)."""
    if regime == "matched":
        return matched_noise(cfg, dt_nominal)
    if regime == "misspecified":
        return FilterNoise(Q0=None, R0=None)
    raise ValueError(f"regime must be one of {REGIMES}, got {regime!r}")
