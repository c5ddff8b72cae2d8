"""Mode transition probabilities: state-dependent guards (paper eqs. 14-17) and constant rates (IMM).

``gamma[b, j]`` is the probability that filter ``b``, in mode ``src[b]`` at step k-1, is in mode
``j`` at step k; rows sum to one. A guard ``src -> dst`` fires when ``L f(x, u) - mu >= 0`` on
the features ``f`` (model_file.FEATURES); its probability per ``dt_nominal`` (the paper's step,
0.1 s) is ``p = a + b Phi(L f(xhat) - mu; Sigma + L J P J^T L^T)`` with ``J`` the features'
Jacobian. Over a step of ``dt`` it is ``1 - (1 - p)^(dt / dt_nominal)``, so that the switching
hazard per second does not depend on how many samples (steps) the data happen to have. The
stay probability is ``1 - sum``, clipped to [0, 1], and the row renormalised.
"""
from __future__ import annotations

import numpy as np
from scipy.linalg import expm
from scipy.special import ndtr, owens_t

from . import kernels
from .dynamics import kinematics
from .frames import wrap_deg
from .hybrid_model import FEATURES, Guard, GuardTable, HybridModel
from .mode_kind import LATERAL, VERTICAL
from .observation import Observer

RAD2DEG = 180.0 / np.pi


def bivariate_normal_cdf(h: np.ndarray, k: np.ndarray, rho: np.ndarray) -> np.ndarray:
    """P(X <= h, Y <= k) for standard normals with correlation rho (Owen's T form), elementwise."""
    h, k, rho = np.broadcast_arrays(*(np.asarray(v, float) for v in (h, k, rho)))
    rho = np.clip(rho, -1.0, 1.0)
    s = np.sqrt(np.maximum(1.0 - rho * rho, 1e-300))
    tiny = 1e-300
    hs = np.where(h == 0.0, np.where(k > 0, tiny, -tiny), h)
    ks = np.where(k == 0.0, np.where(h > 0, tiny, -tiny), k)
    ah = (ks - rho * hs) / (hs * s)
    ak = (hs - rho * ks) / (ks * s)
    delta = np.where((hs * ks > 0) | ((hs * ks == 0) & (hs + ks >= 0)), 0.0, 0.5)
    out = 0.5 * (ndtr(hs) + ndtr(ks)) - owens_t(hs, ah) - owens_t(ks, ak) - delta
    both_zero = (h == 0.0) & (k == 0.0)
    out = np.where(both_zero, 0.25 + np.arcsin(rho) / (2.0 * np.pi), out)
    degenerate = np.abs(rho) >= 1.0 - 1e-12
    out = np.where(degenerate & (rho > 0), ndtr(np.minimum(h, k)), out)
    out = np.where(degenerate & (rho < 0), np.maximum(0.0, ndtr(h) - ndtr(-k)), out)
    return np.clip(out, 0.0, 1.0)


def normal_cdf(z: np.ndarray, C: np.ndarray) -> np.ndarray:
    """``P(Z <= z)`` for ``Z ~ N(0, C)``, batched: z (K, r), C (K, r, r) -> (K,)."""
    sd = np.sqrt(np.diagonal(C, axis1=-2, axis2=-1))  # (K, r)
    u = z / sd
    r = z.shape[-1]
    if r == 1:
        return ndtr(u[:, 0])
    corr = C / (sd[:, :, None] * sd[:, None, :])
    if r == 2:
        return bivariate_normal_cdf(u[:, 0], u[:, 1], corr[:, 0, 1])
    from scipy.stats import multivariate_normal  # here: the rare case pays scipy.stats' import

    out = np.empty(z.shape[0])
    for i in range(z.shape[0]):  # rare (guards on three or more features); scipy's QMC, seeded
        if np.allclose(corr[i], np.eye(r), atol=1e-12):
            out[i] = np.prod(ndtr(u[i]))
        else:
            out[i] = multivariate_normal(mean=np.zeros(r), cov=C[i]).cdf(z[i], rng=np.random.default_rng(0))
    return out


def guard_features(x: np.ndarray, P: np.ndarray, u: np.ndarray, A: np.ndarray, observer: Observer,
                   read: np.ndarray | None = None):
    """Guard features of filters x (B, n), P (B, n, n): ``f`` (B, 6) and covariance (B, 6, 6).

    ``read`` (u,): the feature indices the guards read (``HybridModel.guard_features_read``;
    None: all); the others are 0 in ``f`` and in their rows and columns of the covariance (no
    guard's L sees them: the geodetic height of a model whose guards act on rates is not
    computed)."""
    layout = observer.layout
    B, n = x.shape
    read = np.arange(len(FEATURES)) if read is None else read
    wanted = np.zeros(len(FEATURES), bool)
    wanted[read] = True
    f = np.zeros((B, len(FEATURES)))
    J = np.zeros((B, len(FEATURES), n))
    f[:, 0], f[:, 1] = x[:, 0], x[:, 1]
    J[:, 0, 0] = J[:, 1, 1] = 1.0
    if wanted[2] and observer.projection == "tangent_plane":
        f[:, 2] = observer.datum.h_m - observer.geodetic(x)[2]
        J[:, 2, :3] = A[:, 2]  # d(h0 - h)/dp = the local down axis in the datum's axes
    elif wanted[2]:
        f[:, 2] = x[:, 2]
        J[:, 2, 2] = 1.0
    f[:, 3] = x[:, 3] * RAD2DEG
    J[:, 3, 3] = RAD2DEG
    if layout.has("omega"):
        f[:, 4] = RAD2DEG * x[:, layout.index("omega")]
        J[:, 4, layout.index("omega")] = RAD2DEG
    elif wanted[4]:
        w, a = kinematics(x, u, A, layout, np.zeros(B, bool))
        V2 = np.maximum(w[:, 0] ** 2 + w[:, 1] ** 2, 1e-12)
        f[:, 4] = RAD2DEG * (w[:, 0] * a[:, 1] - w[:, 1] * a[:, 0]) / V2
    climb = -u[2] * np.ones(B)
    if layout.has("bv_d"):
        climb = climb + x[:, layout.index("bv_d")]
        J[:, 5, layout.index("bv_d")] = 1.0
    f[:, 5] = climb
    f[:, ~wanted] = 0.0
    Jr = J[:, read]  # (B, u, n)
    Cf = np.zeros((B, len(FEATURES), len(FEATURES)))
    Cf[:, read[:, None], read[None, :]] = Jr @ P @ np.swapaxes(Jr, -1, -2)
    return f, Cf


def guard_matrix(model: HybridModel, src: np.ndarray, f: np.ndarray, Cf: np.ndarray,
                 dt: float) -> np.ndarray:
    """Transition rows (B, M) over dt [s] of filters in modes src (B,) with guard features
    f (B, 6), Cf (B, 6, 6).

    Mode guards act on the mode; lateral / vertical guards on the sub-modes, and a mode change's
    probability is then the product of the two axes' (each axis's stay probability included).
    """
    k = dt / model.dt_nominal
    modes, lateral, vertical = model.guard_tables
    if model.lateral_guards or model.vertical_guards:  # then no mode guards (a model file gives one kind)
        lat, ver = model.lateral_index, model.vertical_index
        G_lat = _guard_rows(model.lateral_guards, lateral, lat[src], len(LATERAL), f, Cf, k)  # (B, 2)
        G_ver = _guard_rows(model.vertical_guards, vertical, ver[src], len(VERTICAL), f, Cf, k)  # (B, 3)
        gamma = G_lat[:, lat] * G_ver[:, ver]
        return gamma / gamma.sum(axis=1, keepdims=True)
    return _guard_rows(model.guards, modes, src, len(model.modes), f, Cf, k)


def _guard_rows(guards: tuple[Guard, ...], table: GuardTable, src: np.ndarray, M: int, f: np.ndarray,
                Cf: np.ndarray, k: float) -> np.ndarray:
    """Rows (B, M) over M states (modes or sub-modes) of filters in src (B,), stay included,
    over k nominal steps; ``table`` is ``guards`` as arrays (the compiled kernel's input)."""
    if kernels.enabled() and guards:
        p = np.empty((src.shape[0], len(guards)))  # (B, G) per nominal step; 0 where g leaves no src
        kernels.guard_probabilities(np.ascontiguousarray(src, np.int64), f, Cf, table.src, table.rows,
                                    table.L, table.mu, table.Sigma, table.angle, table.a, table.b, p)
        for i in np.flatnonzero(np.isnan(p).any(axis=0)):  # left to the reference (kernels.guards)
            sel = np.flatnonzero(np.isnan(p[:, i]))
            p[sel, i] = _fire_probability(guards[i], f[sel], Cf[sel])
        return _with_stay((1.0 - (1.0 - p) ** k) @ np.eye(M)[table.dst], src)
    gamma = np.zeros((src.shape[0], M))
    for g in guards:
        sel = np.flatnonzero(src == g.src)
        if sel.size:
            gamma[sel, g.dst] += 1.0 - (1.0 - _fire_probability(g, f[sel], Cf[sel])) ** k
    return _with_stay(gamma, src)


def _fire_probability(g: Guard, f: np.ndarray, Cf: np.ndarray) -> np.ndarray:
    """Guard g's firing probability per nominal step (K,) at features f (K, 6), Cf (K, 6, 6)."""
    cols = g.columns  # (c,): L's other columns are 0, so only these features enter
    z = f[:, cols] @ g.L_read.T - g.mu  # (K, r)
    if g.angle_rows.any():
        z = np.where(g.angle_rows, wrap_deg(z), z)
    C = g.Sigma + g.L_read @ Cf[:, cols[:, None], cols] @ g.L_read.T  # (K, r, r)
    return np.clip(g.a + g.b * normal_cdf(z, C), 0.0, 1.0)


def constant_rate_matrix(model: HybridModel, src: np.ndarray, dt: float) -> np.ndarray:
    """IMM transition rows (B, M) over dt [s] from the model's generator of rates [1/s]."""
    if model.imm_rates is None:
        raise ValueError(f"model {model.name!r} has no imm_rates")
    T = np.clip(expm(model.imm_rates * dt), 0.0, 1.0)
    T /= T.sum(axis=1, keepdims=True)
    return T[src]


def _with_stay(gamma: np.ndarray, src: np.ndarray) -> np.ndarray:
    rows = np.arange(src.size)
    gamma[rows, src] = 0.0
    gamma[rows, src] = np.clip(1.0 - gamma.sum(axis=1), 0.0, 1.0)
    return gamma / gamma.sum(axis=1, keepdims=True)
