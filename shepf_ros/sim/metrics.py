"""Accuracy metrics of one estimated trajectory against the simulated truth.

Definitions (used by the benchmark and its tables):

* **state errors** ``x_est - x_true`` (T, 4); the azimuth error is wrapped to [-pi, pi).
* **RMSE** per state: ``sqrt(mean(err^2))`` over the evaluation times, n, e, d in m and psi
  converted to degrees. Over several runs the benchmark pools the mean squared errors
  (``sqrt(mean_runs(MSE))``), as a Monte-Carlo RMSE.
* **wrong-mode episodes**: the number of maximal runs of consecutive evaluation samples
  whose MAP mode differs from the true mode (one late switch = one episode, however long).
  The **wrong-mode fraction** is the share of samples with a wrong MAP mode.
* **transition delay** of a true switch at ``t_s`` into mode ``b``: ``t_d - t_s`` where
  ``t_d`` is the first estimate time in the window ``[t_s - lookback, t_next)`` at which the
  MAP mode becomes ``b`` and stays ``b`` for at least ``min_dwell_s`` (or until the window
  ends). ``lookback`` is half the true segment before the switch (so an early switch gives a
  negative delay), ``t_next`` the next true switch (or the end). No such time: the switch is
  *missed* (NaN).
* **convergence time**: the first estimate time ``t_c`` from which the error stays at or
  below ``threshold`` for the whole window ``[t_c, t_c + hold_s]`` (inside the data); NaN if
  it never does. Times are on the flight's clock (s since the start of the simulation).
"""
from __future__ import annotations

import math

import numpy as np

from shepf_ros.core.frames import wrap_pi


def state_errors(x_est, x_true) -> np.ndarray:
    """Errors (T, 4) of ``x_est`` (T, 4) against ``x_true`` (T, 4); psi error wrapped [rad]."""
    x_est = np.asarray(x_est, dtype=float)
    x_true = np.asarray(x_true, dtype=float)
    if x_est.shape != x_true.shape or x_est.ndim != 2 or x_est.shape[1] != 4:
        raise ValueError(f"x_est and x_true must both be (T, 4), got {x_est.shape} and {x_true.shape}")
    err = x_est - x_true
    err[:, 3] = wrap_pi(err[:, 3])
    return err


def mse_per_state(err) -> np.ndarray:
    """Mean squared error (4,) of errors (T, 4): m^2 for n, e, d and deg^2 for psi."""
    err = np.asarray(err, dtype=float)
    if err.ndim != 2 or err.shape[0] == 0:
        raise ValueError(f"errors must be a non-empty (T, 4) array, got {err.shape}")
    scaled = err.copy()
    scaled[:, 3] = np.degrees(scaled[:, 3])
    return np.mean(scaled**2, axis=0)


def rmse_per_state(err) -> np.ndarray:
    """RMSE (4,) of errors (T, 4): n, e, d [m] and psi [deg]."""
    return np.sqrt(mse_per_state(err))


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """Maximal runs [start, stop) of True in the 1-D bool ``mask``."""
    padded = np.concatenate([[False], mask, [False]]).astype(np.int8)
    edges = np.flatnonzero(np.diff(padded))
    return list(zip(edges[0::2].tolist(), edges[1::2].tolist(), strict=True))


def wrong_mode_episodes(map_mode, true_mode) -> int:
    """Number of maximal runs of consecutive samples with ``map_mode != true_mode`` (both (T,))."""
    map_mode, true_mode = np.asarray(map_mode), np.asarray(true_mode)
    if map_mode.shape != true_mode.shape:
        raise ValueError(f"mode sequences differ in shape: {map_mode.shape} vs {true_mode.shape}")
    return len(_runs(map_mode != true_mode))


def wrong_mode_fraction(map_mode, true_mode) -> float:
    """Share of samples (0..1) with a wrong MAP mode."""
    map_mode, true_mode = np.asarray(map_mode), np.asarray(true_mode)
    if map_mode.shape != true_mode.shape or map_mode.size == 0:
        raise ValueError("mode sequences must be non-empty and of equal shape")
    return float(np.mean(map_mode != true_mode))


def true_switches(t, true_mode) -> list[tuple[float, int]]:
    """(time [s], new mode) of every change of ``true_mode`` (T,) on the grid ``t`` (T,)."""
    t, true_mode = np.asarray(t, dtype=float), np.asarray(true_mode)
    idx = np.flatnonzero(np.diff(true_mode) != 0) + 1
    return [(float(t[i]), int(true_mode[i])) for i in idx]


def transition_delays(t_est, map_mode, t_true, true_mode, min_dwell_s: float = 1.0) -> np.ndarray:
    """Delay [s] (S,) of the estimator's MAP switch for each of the S true switches (NaN: missed).

    ``t_est`` (T,) and ``map_mode`` (T,) are the estimate times and MAP modes; ``t_true``
    (K,) and ``true_mode`` (K,) the truth grid. See the module docstring for the definition.
    """
    t_est = np.asarray(t_est, dtype=float)
    map_mode = np.asarray(map_mode)
    if t_est.shape != map_mode.shape:
        raise ValueError("t_est and map_mode must have the same shape")
    switches = true_switches(t_true, true_mode)
    starts = [float(np.asarray(t_true)[0])] + [s for s, _ in switches]
    ends = [s for s, _ in switches[1:]] + [math.inf]
    delays = np.full(len(switches), np.nan)
    for k, ((t_s, new), t_next) in enumerate(zip(switches, ends, strict=True)):
        lo = t_s - 0.5 * (t_s - starts[k])
        in_window = (t_est >= lo) & (t_est < t_next)
        for start, stop in _runs(in_window & (map_mode == new)):
            window_end = min(t_next, float(t_est[in_window][-1]))
            dwell_end = t_est[stop - 1]
            if dwell_end - t_est[start] >= min_dwell_s or dwell_end >= window_end:
                delays[k] = t_est[start] - t_s
                break
    return delays


def convergence_time(t, err, threshold: float, hold_s: float) -> float:
    """First time [s] in ``t`` (T,) from which ``err`` (T,) stays <= ``threshold`` for ``hold_s``."""
    t, err = np.asarray(t, dtype=float), np.asarray(err, dtype=float)
    if t.shape != err.shape:
        raise ValueError("t and err must have the same shape")
    if threshold <= 0 or hold_s < 0:
        raise ValueError("threshold must be positive and hold_s non-negative")
    for start, stop in _runs(err <= threshold):
        # the run must last hold_s and end inside the data (a run cut by the end must cover hold_s too)
        if t[stop - 1] - t[start] >= hold_s:
            return float(t[start])
    return math.nan
