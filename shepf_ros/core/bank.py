"""A bank of SR-UKFs over the continuous state, each in one mode: the pieces both hybrid
engines (``imm.py`` for the Gaussian methods, ``rbpf.py`` for the particle method) share.

Arrays: ``x`` (B, n) means, ``S`` (B, n, n) lower factors, ``mode`` (B,) each filter's mode,
``w`` (B,) filter weights summing to one (the mixture the bank represents). Pure functions.
"""
from __future__ import annotations

import functools
import threading
from typing import NamedTuple

import numpy as np
from scipy.special import chdtri

from . import kernels, noise
from .dynamics import CRUISE_SPEED, propagate
from .filter_config import FilterConfig, FilterSettings
from .geodesy import MEAN_EARTH_RADIUS, datum_ecef, radii_of_curvature
from .hybrid_model import HybridModel
from .linalg import chol_psd
from .noise import NoiseState
from .observation import Observer, speed
from .sigma_points import SigmaWeights
from .smoother_forward import Grouping, covariance, group_moments, mixture_transition, mode_groups, mode_pairs
from .sr_ukf import PredictedMeasurement, measurement_update, predict_measurement, time_update
from .types import BARO, EAST, GNSS_UP, NORTH, TRACK, TURN_RATE, Measurement

LOG_2PI = float(np.log(2.0 * np.pi))
PSI_MAX_SD = np.radians(45.0)  # psi is never more uncertain: its sigma points must not wrap around
PSI_RESET_SD = np.radians(20.0)  # psi more uncertain than this is set by a track row, not corrected
# The outlier gate's groups: the rows of one sensor, tested and refused together, each apart from
# the others (a corrupt baro sample must not take a good fix with it, nor the GNSS height the
# horizontal position). The track and turn-rate rows are never gated (``update``).
GATE_GROUPS = {"fix": (NORTH, EAST), "fix_height": (GNSS_UP,), "altitude": (BARO,)}
# The fix rows of a cloud of filters come from the second-order expansion of the exact geodesy
# around the cloud's centre when its error bound (kernels.poly_error_bound) is below this [m]:
# a few times the rounding error of the exact evaluation itself (~3e-9 m: latitudes in degrees).
POLY_TOLERANCE_M = 1e-8


class StepContext(NamedTuple):
    """Per-step quantities computed once for every filter: inputs u (6,) [local NED], dt [s],
    input maps at the step's midpoint ``A_mid`` and end ``A_end`` (3, 3), and how the velocity
    was read [s]: interpolated between two samples ``span_s`` apart, else held ``held_s`` after
    its sample (noise.held_velocity_variance)."""

    u: np.ndarray
    dt: float
    A_mid: np.ndarray
    A_end: np.ndarray
    held_s: float = 0.0
    span_s: float = 0.0


class MeasurementResult(NamedTuple):
    """Outcome of a bank's measurement update: new x, S, per-filter log likelihood (B,), the
    fused NIS over ``n_rows`` rows, whether the gate refused the measurement's position (the
    fix's horizontal rows; without a fix, its altitude row), the noise state after VB,
    fallbacks. A refused group is not fused; the other rows are (``x``, ``S``, ``log_lik``)."""

    x: np.ndarray
    S: np.ndarray
    log_lik: np.ndarray
    nis: float
    n_rows: int
    rejected: bool
    noise: NoiseState
    n_fallback: int
    refused: tuple[str, ...] = ()  # the GATE_GROUPS names the gate refused


def sigma_weights(model: HybridModel, settings: FilterSettings) -> SigmaWeights:
    """The sigma-point weights of the model's state with the settings' alpha, beta, kappa."""
    return SigmaWeights(model.layout.dim, settings.alpha, settings.beta, settings.kappa)


def predict(model: HybridModel, ns: NoiseState, x: np.ndarray, S: np.ndarray, mode: np.ndarray,
            ctx: StepContext, w: SigmaWeights, cross: bool = False):
    """Time update of every filter in its own mode: returns (x (B, n), S (B, n, n), fallbacks);
    with ``cross`` also the prior-predicted cross-covariance (B, n, n) (sr_ukf.time_update),
    consistent with the capped psi spread."""
    kind = model.kinds[mode]  # (B,) ModeKind codes
    q = noise.process_noise(ns, model, kind, ctx.dt, speed(ctx.u[:3], ctx.A_mid), ctx.held_s,
                            ctx.span_s)  # (B, n)
    k_psi = model.layout.angles[0]
    time_update_ = _predict_kernel if kernels.enabled() else _predict_numpy
    x, S_pred, n_fb, C = time_update_(model, q, x, S, kind, ctx, w, cross)
    S_cap = _cap_angle_spread(S_pred, k_psi)
    if C is None:
        return x, S_cap, n_fb
    # the cap scales psi's row of S: the same factor on psi's column of C
    var, var_cap = np.sum(S_pred[:, k_psi, :] ** 2, axis=-1), np.sum(S_cap[:, k_psi, :] ** 2, axis=-1)
    C[:, :, k_psi] *= np.sqrt(var_cap / np.where(var > 0, var, 1.0))[:, None]
    return x, S_cap, n_fb, C


def _predict_kernel(model: HybridModel, q, x, S, kind, ctx: StepContext, w: SigmaWeights, cross: bool):
    """_predict_numpy by the compiled kernel; the numpy reference redoes the filters the kernel
    could not factor."""
    k_omega, k_bv, _, k_psi = layout_indices(model.layout)
    x, S = _f64(x), _f64(S)
    B, n = x.shape
    x_out, S_out, ok = np.empty_like(x), np.empty_like(S), np.empty(B, bool)
    C_out = np.empty((B if cross else 0, n, n))
    kernels.time_update(x, S, _f64(q), _f64(ctx.u), float(ctx.dt), _f64(ctx.A_mid),
                        np.ascontiguousarray(kind, dtype=np.int64), k_omega, k_bv, k_psi, w.gamma, w.Wm, w.Wc,
                        x_out, S_out, C_out, ok)
    n_fb = 0
    if not ok.all():  # the numpy reference redoes what the kernel could not factor
        f = ~ok
        x_out[f], S_out[f], n_fb, C = _predict_numpy(model, q[f], x[f], S[f], kind[f], ctx, w, cross)
        if cross:
            C_out[f] = C
    return x_out, S_out, n_fb, C_out if cross else None


def _predict_numpy(model: HybridModel, q, x, S, kind, ctx: StepContext, w: SigmaWeights, cross: bool):
    """sr_ukf.time_update with dynamics.propagate of x (B, n), S (B, n, n) with process noise
    variances q (B, n) in the modes' kinds (B,) (mode_kind.py): (x, S, fallbacks, C (B, n, n)
    with ``cross``, else None)."""
    layout = model.layout
    sqrtQ = np.sqrt(q)[..., None] * np.eye(layout.dim)

    def fx(X):  # (B, 2n+1, n)
        return propagate(X, ctx.u, ctx.dt, ctx.A_mid, layout, kind)

    out = time_update(x, S, sqrtQ, fx, w, layout.residual, layout.mean, cross=cross)
    return out if cross else (*out, None)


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
    lost = np.einsum("bj,bj->b", S[:, k], S[:, k]) > PSI_RESET_SD**2  # (B,) psi's variance, row k of S S^T
    if not lost.any() or y.velocity is None:
        return x, S
    x, P = x.copy(), S[lost] @ np.swapaxes(S[lost], -1, -2)
    w = observer._ground_velocity(x[lost], y.velocity, ctx.A_end)  # noqa: SLF001 (one model, one place)
    x[lost, k] = np.mod(np.arctan2(w[:, 1], w[:, 0]), 2.0 * np.pi)
    P[:, k, :] = 0.0
    P[:, :, k] = 0.0
    P[:, k, k] = var
    S = S.copy()
    S[lost] = chol_psd(P)
    return x, S


def layout_indices(layout) -> tuple[int, int, int, int]:
    """(omega, bv_n, b_baro, psi) state indices for the kernels, -1 where absent."""
    return (layout.index("omega") if layout.has("omega") else -1,
            layout.index("bv_n") if layout.has("bv_n") else -1,
            layout.index("b_baro") if layout.has("b_baro") else -1,
            layout.angles[0])


_workspace = threading.local()


def _scratch(*shapes: tuple[int, ...]) -> list[np.ndarray]:
    """Arrays of these shapes in this thread's reused workspace (contents undefined).

    For the predicted-measurement arrays, which never leave ``update``: fresh arrays of
    megabytes would each cost their page faults at every step."""
    out = []
    for k, shape in enumerate(shapes):
        size = int(np.prod(shape))
        buf = getattr(_workspace, f"b{k}", None)
        if buf is None or buf.size < size:
            buf = np.empty(max(size, 1024))
            setattr(_workspace, f"b{k}", buf)
        out.append(buf[:size].reshape(shape))
    return out


def _f64(a) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.float64)


def mixture_moments(x: np.ndarray, S: np.ndarray, w: np.ndarray, model: HybridModel):
    """Mean (n,) and covariance (n, n) of the Gaussian mixture sum_b w_b N(x_b, S_b S_b^T)."""
    layout = model.layout
    if kernels.enabled():  # one group, its weights as they are
        B = x.shape[0]
        m, P, _ = _kernel_moments(layout, x, S, _f64(w), np.zeros(B, np.int64), np.zeros(1, np.int64))
        return m[0], P[0]
    m = layout.mean(x, w, axis=0)
    dev = layout.residual(x, m[None])
    P = np.einsum("b,bij->ij", w, S @ np.swapaxes(S, -1, -2) + dev[:, :, None] * dev[:, None, :])
    return m, 0.5 * (P + P.T)


def factor_group_moments(layout, x: np.ndarray, S: np.ndarray, w: np.ndarray, group: np.ndarray,
                         n_groups: int):
    """``smoother_forward.group_moments`` of filters x (C, n) with lower factors S (C, n, n)
    (covariances S S^T), weights w (C,), in groups (C,) of [0, n_groups): means (G, n),
    covariances (G, n, n), deviations (C, n); by the compiled kernel when the kernels are on."""
    if not kernels.enabled():
        return group_moments(layout, x, covariance(S), w, group, n_groups)
    return _kernel_moments(layout, x, S, *_kernel_groups(Grouping.of(w, group, n_groups)))


def transition_summary(layout, n_modes: int, src: np.ndarray, dst: np.ndarray, w: np.ndarray,
                       x0: np.ndarray, S0: np.ndarray, xp: np.ndarray, Sp: np.ndarray,
                       C: np.ndarray | None, P_parents: np.ndarray | None = None,
                       parent: np.ndarray | None = None) -> tuple[np.ndarray, ...]:
    """``smoother_forward.mixture_transition`` of a particle step's candidates given by their
    factors: prior x0, S0, prediction xp, Sp (C, n), (C, n, n), cross-covariance C (None: no
    prediction, C is the prior's covariance). ``P_parents`` (N, n, n), ``parent`` (C,): the
    parents' covariances where the caller has them, the priors' then (the numpy path's)."""
    if not kernels.enabled():
        P0 = covariance(S0) if P_parents is None else P_parents[parent]
        return mixture_transition(layout, n_modes, src, dst, w, x0, P0, xp, covariance(Sp),
                                  P0 if C is None else C)
    modes, col, g = mode_groups(w, dst)
    wn, group, first = _kernel_groups(g)
    m0, c0, d0 = _kernel_moments(layout, x0, S0, wn, group, first)
    mp, cp, dp = _kernel_moments(layout, xp, Sp, wn, group, first)
    Cq = np.empty((modes.size, layout.dim, layout.dim))
    kernels.cross_moments(_f64(covariance(S0) if C is None else C), d0, dp, wn, group, Cq)
    return (modes, m0, c0, mp, cp, Cq, *mode_pairs(src, col, modes.size, w, d0, dp))


def _kernel_groups(g: Grouping):
    """The kernels' view of a ``smoother_forward.Grouping``: (C,) each component's weight within
    its group, (C,) int64 its group, (G,) int64 each group's first component (-1: none)."""
    wn = g.W[g.group, np.arange(g.group.size)]
    first = np.full(g.W.shape[0], -1, np.int64)
    first[g.present] = g.first
    return _f64(wn), np.ascontiguousarray(g.group, np.int64), first


def _kernel_moments(layout, x: np.ndarray, S: np.ndarray, wn: np.ndarray, group: np.ndarray,
                    first: np.ndarray):
    """kernels.group_moments of x (C, n), lower factors S (C, n, n), weights within the groups
    wn (C,), groups (C,), first components (G,): means (G, n), covariances (G, n, n), deviations (C, n)."""
    G, n = first.size, layout.dim
    mean, cov, dev = np.empty((G, n)), np.empty((G, n, n)), np.empty((x.shape[0], n))
    kernels.group_moments(_f64(x), _f64(S), wn, group, first, layout.angles[0], mean, cov, dev)
    return mean, cov, dev


def _rows_in(rows: np.ndarray, group: tuple[int, ...]) -> np.ndarray:
    """(m,) bool: which of the measurement rows (m,) are in ``group`` (np.isin, without its set-up
    cost on a handful of rows)."""
    return (rows[:, None] == np.array(group)[None, :]).any(axis=1)


@functools.lru_cache(maxsize=64)
def _gate_bound(gate: float, rows: int) -> float:
    """The chi-square quantile ``1 - gate`` with ``rows`` degrees of freedom (the gate's NIS bound;
    scipy.special's inverse survival function, which spares the core scipy.stats' import)."""
    return float(chdtri(rows, gate))


def update(model: HybridModel, observer: Observer, cfg: FilterConfig, ns: NoiseState, x: np.ndarray,
           S: np.ndarray, w_prior: np.ndarray, y: Measurement, ctx: StepContext, sw: SigmaWeights,
           gate: float | None) -> MeasurementResult:
    """Measurement update of every filter with y; VB noise update on the prior mixture (with
    ``cfg.adaptive``).

    w_prior (B,): the filters' prior weights (mixture for the NIS and the VB statistics);
    gate: probability of rejecting a consistent position measurement, or None to fuse
    everything. The gate tests each sensor's position rows apart (``GATE_GROUPS``: the fix's
    north / east, its height, the baro altitude): a group whose NIS against the mixture exceeds
    the chi-square quantile ``1 - gate`` of its size is not fused, and the other rows still
    are. The track and turn-rate rows are never gated: they are what tells the modes apart,
    and a mode switch the filter has not yet made is exactly when they disagree most with its
    prediction. ``rejected`` says whether the position was refused: the fix's horizontal
    group, or, in a step without a fix, the altitude. Where the fixes' age has a white part
    (``noise.timing_noise``), the fix's rows are along and across the input's direction, the
    along-track one with the white age's variance (``_along_track``); the gate's NIS, the log
    likelihood and the update are the same in either axes but for that noise.
    """
    layout = observer.layout
    rows = observer.rows(y, ctx.A_end, ctx.u[:3])
    if rows.size == 0:
        return MeasurementResult(x, S, np.zeros(x.shape[0]), 0.0, 0, False, ns, 0)
    yv = observer.value(y, rows)
    speeds = {TRACK: speed(y.velocity, ctx.A_end) if y.velocity is not None else 1.0,
              TURN_RATE: speed(ctx.u[:3], ctx.A_end)}
    compiled = kernels.enabled() and type(observer) is Observer
    if compiled:
        pm: PredictedMeasurement | _KernelPrediction
        pm = _predict_measurement_kernel(observer, x, S, y, rows, ctx, sw)
    else:
        pm = predict_measurement(x, S, lambda X: observer.predict(X, y, rows, ctx.A_end, ctx.u[:3]), sw,
                                 layout.residual)
    reported = y.reported_variances()
    ref = noise.reference_variances(model, reported, rows)
    to_track, known = _along_track(ns, model, rows, ctx)
    if to_track is not None:
        ref = _variances_in_track_axes(ref, to_track, rows)
    R = noise.measurement_variances(ns, model, rows, ref, reported, speeds, cfg.adaptive)
    if TRACK in rows:
        x2, S2 = _set_psi_from_track(x, S, y, ctx, observer, float(R[list(rows).index(TRACK)]))
        if x2 is not x:
            x, S = x2, S2
            pm = predict_measurement(x, S, lambda X: observer.predict(X, y, rows, ctx.A_end, ctx.u[:3]), sw,
                                     layout.residual)
    if to_track is not None:
        pm = _in_track_axes(pm, to_track)
    r = yv - pm.zm  # (B, m)
    rbar = w_prior @ r
    dr = r - rbar
    spread = np.einsum("b,bij->ij", w_prior, pm.Pzz + dr[:, :, None] * dr[:, None, :])  # (m, m)
    Pyy = spread + np.diag(R + known)
    nis = float(rbar @ np.linalg.solve(Pyy, rbar))
    refused = np.zeros(rows.size, dtype=bool)
    names: list[str] = []
    if gate is not None:
        for name, group in GATE_GROUPS.items():
            g = np.flatnonzero(_rows_in(rows, group))
            if g.size and rbar[g] @ np.linalg.solve(Pyy[np.ix_(g, g)], rbar[g]) > _gate_bound(gate, g.size):
                refused[g] = True
                names.append(name)
    horizontal = _rows_in(rows, GATE_GROUPS["fix"])
    rejected = bool(refused[horizontal].any()) if horizontal.any() else bool(refused.any())
    if refused.any():
        keep = np.flatnonzero(~refused)
        if keep.size == 0:
            return MeasurementResult(x, S, np.zeros(x.shape[0]), nis, rows.size, rejected, ns, 0,
                                     tuple(names))
        rows, yv, ref, R, r, rbar = rows[keep], yv[keep], ref[keep], R[keep], r[:, keep], rbar[keep]
        known = known[keep]
        spread = spread[np.ix_(keep, keep)]
        pm = _keep_rows(pm, keep)
    if cfg.adaptive:
        ns, R_vb = noise.vb_update(ns, model, cfg.settings, rows, ref, reported, rbar, np.diag(spread), known)
        R = np.where(np.isnan(R_vb), R, R_vb)
    R = R + known
    if isinstance(pm, _KernelPrediction):
        keep_rows = None if not refused.any() else keep

        def reference(f):  # the numpy reference's prediction for the filters f
            p = predict_measurement(x[f], S[f], lambda X: observer.predict(X, y, all_rows, ctx.A_end,
                                                                           ctx.u[:3]), sw, layout.residual)
            p = p if to_track is None else _in_track_axes(p, to_track)
            return p if keep_rows is None else _keep_rows(p, keep_rows)

        all_rows = observer.rows(y, ctx.A_end, ctx.u[:3])
        x_post, S_post, log_lik, n_fb = _correct_kernel(x, S, pm, yv, R, sw, layout, reference)
    else:
        x_post, S_post, Sy, n_fb = measurement_update(x, S, pm, yv, R[None, :], sw, layout.normalize)
        log_lik = log_normal(r, Sy)
    return MeasurementResult(x_post, S_post, log_lik, nis, rows.size, rejected, ns, n_fb, tuple(names))


def _along_track(ns: NoiseState, model: HybridModel, rows: np.ndarray, ctx: StepContext):
    """Where the fixes' age has a white part (noise.timing_noise) and the step has a fix and
    an input at ``CRUISE_SPEED`` or more: the map (m, m) that turns the fix's north / east rows
    into along / across the input's direction (the other rows unchanged), and the white age's
    variance per row (m,) [m^2], ``r V^2`` on the along-track row. Else (None, zeros)."""
    known = np.zeros(rows.size)
    if NORTH not in rows:  # no fix: most steps, without computing the split
        return None, known
    white = noise.timing_noise(ns, model)[1]
    if white <= 0.0:
        return None, known
    w = ctx.A_end @ ctx.u[:3]  # the input velocity in the model frame [m/s]
    v = float(np.hypot(w[0], w[1]))
    if v < CRUISE_SPEED:
        return None, known
    k = int(np.flatnonzero(rows == NORTH)[0])  # the fix's north row; its east row follows
    to_track = np.eye(rows.size)
    to_track[k:k + 2, k:k + 2] = np.array([[w[0], w[1]], [-w[1], w[0]]]) / v
    known[k] = white * v * v
    return to_track, known


def _variances_in_track_axes(ref: np.ndarray, to_track: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """Reference variances (m,) of independent rows as the diagonal of
    ``to_track diag(ref) to_track^T`` (exact for the fix's rows where north and east report the
    same variance, as ADS-B does); only the fix's two rows change (the others may be NaN)."""
    k = int(np.flatnonzero(rows == NORTH)[0])
    out = ref.copy()
    out[k:k + 2] = (to_track[k:k + 2, k:k + 2] ** 2) @ ref[k:k + 2]
    return out


def _in_track_axes(pm, to_track: np.ndarray):
    """The predicted measurement of rows mapped by ``to_track`` (m, m): means, deviations, spreads."""
    zm, Pzz, Pxz = pm.zm @ to_track.T, to_track @ pm.Pzz @ to_track.T, pm.Pxz @ to_track.T
    if isinstance(pm, _KernelPrediction):  # Dz by tiles (tiles, 2n+1, m, TILE)
        Dz = np.ascontiguousarray(np.einsum("jm,tpmx->tpjx", to_track, pm.Dz))
        return _KernelPrediction(zm, Dz, Pzz, Pxz)
    return PredictedMeasurement(zm, pm.Dz @ to_track.T, pm.Dx, Pzz, Pxz)


class _KernelPrediction(NamedTuple):
    """The compiled kernel's predicted measurement: zm, Pzz, Pxz as in PredictedMeasurement, the
    deviations Dz by tiles (kernels.predict_meas)."""

    zm: np.ndarray
    Dz: np.ndarray
    Pzz: np.ndarray
    Pxz: np.ndarray


def _keep_rows(pm, keep: np.ndarray):
    """The prediction restricted to the rows ``keep`` (the gate refused the others)."""
    if isinstance(pm, _KernelPrediction):
        return _KernelPrediction(pm.zm[:, keep], np.ascontiguousarray(pm.Dz[:, :, keep, :]),
                                 pm.Pzz[:, keep][:, :, keep], pm.Pxz[..., keep])
    return PredictedMeasurement(pm.zm[:, keep], pm.Dz[..., keep], pm.Dx, pm.Pzz[:, keep][:, :, keep],
                                pm.Pxz[..., keep])


def _correct_kernel(x, S, pm: _KernelPrediction, yv, R, sw: SigmaWeights, layout, reference):
    """measurement_update + log_normal by the compiled kernel; the numpy reference redoes the
    filters the kernels could not do (``reference(f)``: its prediction for the filters f).
    Returns (x_post, S_post, log_lik, fallbacks)."""
    x, S = _f64(x), _f64(S)
    B = x.shape[0]
    x_post, S_post = np.empty_like(x), np.empty_like(S)
    log_lik, ok = np.empty(B), np.empty(B, bool)
    kernels.correct(x, S, sw.gamma, _f64(pm.zm), pm.Dz, _f64(pm.Pzz), _f64(pm.Pxz), _f64(yv), _f64(R), sw.Wc,
                    layout.angles[0], x_post, S_post, log_lik, ok)
    n_fb = 0
    if not ok.all():
        f = np.flatnonzero(~ok)
        pf = reference(f)
        xf, Sf, Syf, n_fb = measurement_update(x[f], S[f], pf, yv, R[None, :], sw, layout.normalize)
        x_post[f], S_post[f], log_lik[f] = xf, Sf, log_normal(yv - pf.zm, Syf)
    return x_post, S_post, log_lik, n_fb


def _predict_measurement_kernel(observer: Observer, x, S, y: Measurement, rows, ctx: StepContext,
                                sw: SigmaWeights) -> _KernelPrediction:
    """predict_measurement with Observer.predict by the compiled kernel."""
    layout = observer.layout
    x, S = _f64(x), _f64(S)
    B, n = x.shape
    P = 2 * n + 1
    m = sum(2 if r == NORTH else 0 if r == EAST else 1 for r in rows)
    geo_mode, geo = _geodesy(observer, y, rows, x, S, sw.gamma)
    k_omega, k_bv, k_bb, k_psi = layout_indices(layout)
    v_meas = _f64(y.velocity) if y.velocity is not None else np.zeros(3)
    a_model = _f64(ctx.A_end @ y.acceleration) if y.acceleration is not None else np.zeros(3)
    tiles = -(-B // kernels.TILE)
    zm, Dz, Pzz, Pxz = _scratch((B, m), (tiles, P, m, kernels.TILE), (B, m, m), (B, n, m))
    kernels.predict_meas(x, S, sw.gamma, sw.Wm, sw.Wc, np.ascontiguousarray(rows, dtype=np.int64), geo_mode,
                         geo, k_bb, k_bv, k_omega, k_psi, _f64(ctx.A_end), v_meas, _f64(ctx.u[:3]), a_model,
                         zm, Dz, Pzz, Pxz)
    return _KernelPrediction(zm, Dz, Pzz, Pxz)


def _geodesy(observer: Observer, y: Measurement, rows, x: np.ndarray, S: np.ndarray, gamma: float):
    """The kernel's geodesy mode and parameters for this step's rows (kernels.geo_modes)."""
    datum = observer.datum
    if NORTH in rows:
        h_ref = y.h_m if np.isfinite(y.h_m) else datum.h_m
        m_r, n_r = radii_of_curvature(y.lat_deg)
        fix = [y.lat_deg, y.lon_deg, float(m_r) + h_ref, (float(n_r) + h_ref) * np.cos(np.radians(y.lat_deg))]
    else:
        fix = [0.0, 0.0, 0.0, 0.0]
    if observer.projection != "tangent_plane":
        lat1, lon1 = np.radians(datum.lat_deg), np.radians(datum.lon_deg)
        geo = np.array([lat1, lon1, np.sin(lat1), np.cos(lat1), MEAN_EARTH_RADIUS, datum.h_m] + fix)
        return kernels.GEO_GREAT_CIRCLE, geo
    geo = np.concatenate([datum_frame(datum), fix])
    if not any(k in rows for k in (NORTH, GNSS_UP, BARO)):
        return kernels.GEO_TANGENT, geo
    p0 = np.empty(3)
    radius = kernels.cloud_radius(x, S, gamma, p0)
    lat_ref = fix[0] if NORTH in rows else datum.lat_deg
    if kernels.poly_error_bound(radius, lat_ref) > POLY_TOLERANCE_M:
        return kernels.GEO_TANGENT, geo
    coef = np.empty(kernels.POLY_SIZE)
    kernels.fix_expansion(p0, geo, coef)
    return kernels.GEO_POLY, coef


@functools.lru_cache(maxsize=16)
def datum_frame(datum) -> np.ndarray:
    """The datum's ECEF origin (3,) and ECEF -> NED rotation (9,), for the kernels' geodesy."""
    x0, r = datum_ecef(datum)
    return np.concatenate([np.array(x0, float), r.ravel()])  # shared: callers must not modify it


def log_normal(r: np.ndarray, Sy: np.ndarray) -> np.ndarray:
    """log N(r; 0, Sy Sy^T) for r (B, m), lower factors Sy (B, m, m) -> (B,)."""
    z = np.linalg.solve(Sy, r[..., None])[..., 0]
    log_det = np.sum(np.log(np.abs(np.diagonal(Sy, axis1=-2, axis2=-1))), axis=-1)
    return -0.5 * np.sum(z * z, axis=-1) - log_det - 0.5 * r.shape[-1] * LOG_2PI

