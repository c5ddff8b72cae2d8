"""A bank of SR-UKFs over the continuous state, each in one mode: the pieces both hybrid
engines (``imm.py`` for the Gaussian methods, ``rbpf.py`` for the particle method) share.

Arrays: ``x`` (B, n) means, ``S`` (B, n, n) lower factors, ``mode`` (B,) each filter's mode,
``w`` (B,) filter weights summing to one (the mixture the bank represents). Pure functions.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np
from scipy.stats import chi2

from . import noise
from .dynamics import propagate
from .linalg import chol_psd
from .model_file import HybridModel
from .noise import NoiseState
from .observation import Observer, speed
from .sigma_points import SigmaWeights
from .sr_ukf import PredictedMeasurement, measurement_update, predict_measurement, time_update
from .types import BARO, EAST, GNSS_UP, NORTH, TRACK, TURN_RATE, Measurement

LOG_2PI = float(np.log(2.0 * np.pi))
PSI_MAX_SD = np.radians(45.0)  # psi is never more uncertain: its sigma points must not wrap around
PSI_RESET_SD = np.radians(20.0)  # psi more uncertain than this is set by a track row, not corrected
GATED_ROWS = (NORTH, EAST, GNSS_UP, BARO)  # rows the outlier gate may refuse


class StepContext(NamedTuple):
    """Per-step quantities computed once for every filter: inputs u (6,) [local NED], dt [s],
    input maps at the step's midpoint ``A_mid`` and end ``A_end`` (3, 3)."""

    u: np.ndarray
    dt: float
    A_mid: np.ndarray
    A_end: np.ndarray


class MeasurementResult(NamedTuple):
    """Outcome of a bank's measurement update: new x, S, per-filter log likelihood (B,), the
    fused NIS over ``n_rows`` rows, whether the measurement was gated out, the noise state
    after VB, fallbacks."""

    x: np.ndarray
    S: np.ndarray
    log_lik: np.ndarray
    nis: float
    n_rows: int
    rejected: bool
    noise: NoiseState
    n_fallback: int


def sigma_weights(model: HybridModel) -> SigmaWeights:
    return SigmaWeights(model.layout.dim, model.alpha, model.beta, model.kappa)


def predict(model: HybridModel, ns: NoiseState, x: np.ndarray, S: np.ndarray, mode: np.ndarray,
            ctx: StepContext, w: SigmaWeights, cross: bool = False):
    """Time update of every filter in its own mode: returns (x (B, n), S (B, n, n), fallbacks);
    with ``cross`` also the prior-predicted cross-covariance (B, n, n) (sr_ukf.time_update),
    consistent with the capped psi spread."""
    turning, level = model.turning[mode], model.level[mode]
    layout = model.layout
    q = noise.process_noise(ns, model, turning, level, ctx.dt, speed(ctx.u[:3], ctx.A_mid))  # (B, n)
    sqrtQ = np.sqrt(q)[..., None] * np.eye(layout.dim)

    def fx(X):  # (B, 2n+1, n)
        return propagate(X, ctx.u, ctx.dt, ctx.A_mid, layout, turning, level)

    k = layout.index("psi")
    if cross:  # the cap scales psi's row of S: the same factor on psi's column of C
        x, S, n_fb, C = time_update(x, S, sqrtQ, fx, w, layout.residual, layout.mean, cross=True)
        S_cap = _cap_angle_spread(S, k)
        C[:, :, k] *= np.sqrt(np.sum(S_cap[:, k, :] ** 2, axis=-1) / np.sum(S[:, k, :] ** 2, axis=-1))[:, None]
        return x, S_cap, n_fb, C
    x, S, n_fb = time_update(x, S, sqrtQ, fx, w, layout.residual, layout.mean)
    return x, _cap_angle_spread(S, k), n_fb


def _cap_angle_spread(S: np.ndarray, k: int) -> np.ndarray:
    """Factors (B, n, n) whose component k has a standard deviation above ``PSI_MAX_SD`` get
    its row scaled down to it (D P D with D diagonal: still a covariance). A vehicle at rest has
    no track; the unscented transform of an angle spread over more than +-180 deg is wrong."""
    sd = np.sqrt(np.sum(S[:, k, :] ** 2, axis=-1))  # (B,)
    wide = sd > PSI_MAX_SD
    if not wide.any():
        return S
    S = S.copy()
    S[wide, k, :] *= (PSI_MAX_SD / sd[wide])[:, None]
    return S


def _set_psi_from_track(x: np.ndarray, S: np.ndarray, y: Measurement, ctx: StepContext,
                        observer: Observer, var: float):
    """Filters whose psi is more uncertain than ``PSI_RESET_SD`` take the track row's direction
    (their own bias-corrected velocity) as psi, with the row's variance and no correlation: an
    angle that uncertain (after a stop, or at the start) is not corrected through a wrapped
    residual of up to 180 deg, which no unscented update handles."""
    k = observer.layout.index("psi")
    P = S @ np.swapaxes(S, -1, -2)
    lost = P[:, k, k] > PSI_RESET_SD**2
    if not lost.any() or y.velocity is None:
        return x, S
    x, P = x.copy(), P[lost]
    w = observer._ground_velocity(x[lost], y.velocity, ctx.A_end)  # noqa: SLF001 (one model, one place)
    x[lost, k] = np.mod(np.arctan2(w[:, 1], w[:, 0]), 2.0 * np.pi)
    P[:, k, :] = 0.0
    P[:, :, k] = 0.0
    P[:, k, k] = var
    S = S.copy()
    S[lost] = chol_psd(P)
    return x, S


def mixture_moments(x: np.ndarray, S: np.ndarray, w: np.ndarray, model: HybridModel):
    """Mean (n,) and covariance (n, n) of the Gaussian mixture sum_b w_b N(x_b, S_b S_b^T)."""
    layout = model.layout
    m = layout.mean(x, w, axis=0)
    dev = layout.residual(x, m[None])
    P = np.einsum("b,bij->ij", w, S @ np.swapaxes(S, -1, -2) + dev[:, :, None] * dev[:, None, :])
    return m, 0.5 * (P + P.T)


def update(model: HybridModel, observer: Observer, ns: NoiseState, x: np.ndarray, S: np.ndarray,
           w_prior: np.ndarray, y: Measurement, ctx: StepContext, sw: SigmaWeights, adaptive: bool,
           gate: float | None) -> MeasurementResult:
    """Measurement update of every filter with y; VB noise update on the prior mixture.

    w_prior (B,): the filters' prior weights (mixture for the NIS and the VB statistics);
    gate: probability of rejecting a consistent position measurement, or None to fuse
    everything. The gate acts on the position rows (fix and altitude, ``GATED_ROWS``): when
    their NIS against the mixture exceeds the chi-square quantile ``1 - gate`` they are not
    fused (``rejected``), and the track and turn-rate rows still are. Those two are never
    gated: they are what tells the modes apart, and a mode switch the filter has not yet
    made is exactly when they disagree most with its prediction.
    """
    layout = observer.layout
    rows = observer.rows(y, ctx.A_end, ctx.u[:3])
    if rows.size == 0:
        return MeasurementResult(x, S, np.zeros(x.shape[0]), 0.0, 0, False, ns, 0)
    yv = observer.value(y, rows)
    speeds = {TRACK: speed(y.velocity, ctx.A_end) if y.velocity is not None else 1.0,
              TURN_RATE: speed(ctx.u[:3], ctx.A_end)}
    pm = predict_measurement(x, S, lambda X: observer.predict(X, y, rows, ctx.A_end, ctx.u[:3]), sw,
                             layout.residual)
    reported = y.reported_variances()
    ref = noise.reference_variances(model, reported, rows)
    R = noise.measurement_variances(ns, model, rows, ref, reported, speeds, adaptive)
    if TRACK in rows:
        x2, S2 = _set_psi_from_track(x, S, y, ctx, observer, float(R[list(rows).index(TRACK)]))
        if x2 is not x:
            x, S = x2, S2
            pm = predict_measurement(x, S, lambda X: observer.predict(X, y, rows, ctx.A_end, ctx.u[:3]), sw,
                                     layout.residual)
    r = yv - pm.zm  # (B, m)
    rbar = w_prior @ r
    dr = r - rbar
    spread = np.einsum("b,bij->ij", w_prior, pm.Pzz + dr[:, :, None] * dr[:, None, :])  # (m, m)
    Pyy = spread + np.diag(R)
    nis = float(rbar @ np.linalg.solve(Pyy, rbar))
    gated = np.isin(rows, GATED_ROWS)
    rejected = False
    if gate is not None and gated.any():
        g = np.flatnonzero(gated)
        nis_g = float(rbar[g] @ np.linalg.solve(Pyy[np.ix_(g, g)], rbar[g]))
        rejected = nis_g > chi2.isf(gate, g.size)
    if rejected:
        keep = np.flatnonzero(~gated)
        if keep.size == 0:
            return MeasurementResult(x, S, np.zeros(x.shape[0]), nis, rows.size, True, ns, 0)
        rows, yv, ref, R, r, rbar = rows[keep], yv[keep], ref[keep], R[keep], r[:, keep], rbar[keep]
        spread = spread[np.ix_(keep, keep)]
        pm = PredictedMeasurement(pm.zm[:, keep], pm.Dz[..., keep], pm.Dx, pm.Pzz[:, keep][:, :, keep],
                                  pm.Pxz[..., keep])
    if adaptive:
        ns, R_vb = noise.vb_update(ns, model, rows, ref, reported, rbar, np.diag(spread))
        R = np.where(np.isnan(R_vb), R, R_vb)
    x_post, S_post, Sy, n_fb = measurement_update(x, S, pm, yv, R[None, :], sw, layout.normalize)
    log_lik = log_normal(r, Sy)
    return MeasurementResult(x_post, S_post, log_lik, nis, rows.size, rejected, ns, n_fb)


def log_normal(r: np.ndarray, Sy: np.ndarray) -> np.ndarray:
    """log N(r; 0, Sy Sy^T) for r (B, m), lower factors Sy (B, m, m) -> (B,)."""
    z = np.linalg.solve(Sy, r[..., None])[..., 0]
    log_det = np.sum(np.log(np.abs(np.diagonal(Sy, axis1=-2, axis2=-1))), axis=-1)
    return -0.5 * np.sum(z * z, axis=-1) - log_det - 0.5 * r.shape[-1] * LOG_2PI

