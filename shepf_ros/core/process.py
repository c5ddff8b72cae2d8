"""Mode sub-models of the process (DESIGN.md section 2, paper eq. 32), batched over modes.

Inputs ``u = (v_n, v_e, v_d, a_n, a_e, a_d)`` are expressed in the datum's NED axes here (the
estimator rotates them by the meridian convergence first). Derived: ground speed
``V = hypot(v_n, v_e)``, along-track acceleration ``a_t = (v_n a_n + v_e a_e) / V``, turn rate
``w = (v_n a_e - v_e a_n) / V^2``; below ``V_MIN`` the turn rate and along-track acceleration
are taken as zero (a hovering or stopped vehicle does not turn by noise).
"""
from __future__ import annotations

import numpy as np

V_MIN = 0.5  # m/s
TWO_PI = 2.0 * np.pi


def derived_inputs(u: np.ndarray) -> tuple[float, float, float]:
    """(V [m/s], a_t [m/s^2], w [rad/s]) from u (6,) in datum NED axes."""
    vn, ve, _, an, ae, _ = u
    V = float(np.hypot(vn, ve))
    if V < V_MIN:
        return V, 0.0, 0.0
    return V, (vn * an + ve * ae) / V, (vn * ae - ve * an) / (V * V)


def propagate(X: np.ndarray, u: np.ndarray, dt: float, turning: np.ndarray,
              descending: np.ndarray) -> np.ndarray:
    """One step of every mode's process model ``f_q(x, u, dt)``.

    X: (M, ..., 4) states of M modes (any inner batch shape, e.g. particles x sigma points);
    turning, descending: (M,) bool sub-model flags. Returns (M, ..., 4), psi wrapped to [0, 2pi).
    """
    V, a_t, w = derived_inputs(u)
    shape = (-1,) + (1,) * (X.ndim - 2)
    turn = turning.reshape(shape).astype(float)
    desc = descending.reshape(shape).astype(float)
    step = V * dt + 0.5 * a_t * dt * dt
    psi = X[..., 3]
    heading = psi + turn * (0.5 * w * dt)
    out = np.empty_like(X)
    out[..., 0] = X[..., 0] + step * np.cos(heading)
    out[..., 1] = X[..., 1] + step * np.sin(heading)
    out[..., 2] = X[..., 2] + desc * (u[2] * dt + 0.5 * u[5] * dt * dt)
    out[..., 3] = np.mod(psi + turn * (w * dt), TWO_PI)
    return out


def wrap_pi(a: np.ndarray) -> np.ndarray:
    """Wrap angles [rad] to [-pi, pi)."""
    return np.mod(a + np.pi, TWO_PI) - np.pi


def state_residual(X: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``X - x`` with the psi component wrapped. X: (..., 4), x broadcastable."""
    D = X - x
    D[..., 3] = wrap_pi(D[..., 3])
    return D


def weighted_state_mean(X: np.ndarray, W: np.ndarray, axis: int) -> np.ndarray:
    """Weighted mean of states along ``axis`` (weights sum to one, may be negative).

    The azimuth is averaged as wrapped offsets from the first element, so that the mean of
    points on both sides of 0/360 deg stays near them. X: (..., K, ..., 4), W: (K,) or
    broadcastable to X[..., 0] along ``axis``.
    """
    ref = np.take(X, [0], axis=axis)
    D = state_residual(X, ref)
    Wb = W if W.ndim == X.ndim else np.expand_dims(W, -1)
    m = np.take(ref, 0, axis=axis) + np.sum(Wb * D, axis=axis)
    m[..., 3] = np.mod(m[..., 3], TWO_PI)
    return m
