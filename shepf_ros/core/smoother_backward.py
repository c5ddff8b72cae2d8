"""The backward pass of the smoother (:mod:`.smoother`): the kernels kept per step (their
packing) and one step of the pass. Numpy only.

**Backward pass** (Kim 1994's smoother for switching models, with the unscented RTS kernel per
mode). Given the smoothed ``alpha^s_k(q)``, ``x^s_k(q)``, ``P^s_k(q)`` of each mode at k:

* continuous state given ``m_k = q``: ``m_q = x0_q + G_q (x^s_k(q) - x_q^-)``,
  ``V_q = Sigma_q + G_q P^s_k(q) G_q^T`` (the unscented RTS step from the mode's prior);
* modes: ``P(m_{k-1} = j, m_k = q | Y) = alpha^s_k(q) Lambda_jq / sum_i Lambda_iq`` and
  ``alpha^s_{k-1}(j)`` its sum over q. This is exact for the mode chain given the filtered
  quantities (an HMM smoother); the approximation, Kim's, is that ``m_{k-1}`` given ``m_k`` and
  the whole recording depends on the data only through ``Y_{k-1}``;
* each mode j at k-1: the moments of the mixture of the ``N(m_q, V_q)`` with the weights of
  the pairs (j, q); the fused estimate: the mixture over q with weights ``alpha^s_k(q)``.

With one mode and no mixing this is exactly the unscented RTS smoother; on a linear model it is
the RTS smoother.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .linalg import chol_psd
from .smoother_forward import Transition, covariance, group_moments, solve_spd
from .state import StateLayout


class Packing:
    """The backward kernels of one step (the recorder's, :mod:`.smoother`), packed: float64
    ``[t, K, L, modes (K), src (L), dst (L), weight (L), x0 (K n), xp (K n)]`` and ``dtype``
    ``[G (K n n), chol(Sigma) (K T), chol(Pw) (K T), eps (L n), delta (L n)]``
    (T = n (n + 1) / 2, lower triangles packed)."""

    def __init__(self, n: int, M: int):
        self.n, self.M = n, M
        self.tril = np.tril_indices(n)
        self.nt = len(self.tril[0])

    def pack(self, t: float, tr: Transition, dtype) -> tuple[np.ndarray, np.ndarray]:
        K, L = tr.modes.size, tr.src.size
        c = np.bincount(tr.dst, weights=tr.weight, minlength=K)
        mu = tr.weight / np.where(c[tr.dst] > 0, c[tr.dst], 1.0)
        # each mode's mixture split into its pairs' means and a common within-pair spread
        between = np.zeros((3, K, self.n, self.n))
        for out, a, b in zip(between, (tr.eps, tr.delta, tr.eps), (tr.eps, tr.delta, tr.delta), strict=True):
            np.add.at(out, tr.dst, mu[:, None, None] * a[:, :, None] * b[:, None, :])
        P0w, Ppw, Cw = tr.P0 - between[0], tr.Pp - between[1], tr.C - between[2]
        G = np.swapaxes(solve_spd(Ppw, np.swapaxes(Cw, -1, -2)), -1, -2)  # Cw Ppw^-1
        Sigma = P0w - G @ np.swapaxes(Cw, -1, -2)
        chol = [chol_psd(0.5 * (A + np.swapaxes(A, -1, -2)))[:, self.tril[0], self.tril[1]]
                for A in (Sigma, Ppw)]
        f64 = np.concatenate([[t, K, L], tr.modes, tr.src, tr.dst, tr.weight, tr.x0.ravel(), tr.xp.ravel()])
        low = np.concatenate([G.ravel(), chol[0].ravel(), chol[1].ravel(), tr.eps.ravel(),
                              tr.delta.ravel()]).astype(dtype)
        return f64, low

    @staticmethod
    def t(f64: np.ndarray) -> float:
        return float(f64[0])

    def unpack(self, f64: np.ndarray, low: np.ndarray) -> Kernels:
        n, nt = self.n, self.nt
        K, L = int(f64[1]), int(f64[2])
        cuts = np.cumsum([3, K, L, L, L, K * n, K * n])
        modes, src, dst, weight, x0, xp = np.split(f64[:cuts[-1]], cuts[:-1])[1:]
        low = low.astype(float)
        cuts = np.cumsum([K * n * n, K * nt, K * nt, L * n, L * n])
        G, s_sigma, s_pw, eps, delta = np.split(low[:cuts[-1]], cuts[:-1])
        chol = np.zeros((2, K, n, n))
        chol[0][:, self.tril[0], self.tril[1]] = s_sigma.reshape(K, nt)
        chol[1][:, self.tril[0], self.tril[1]] = s_pw.reshape(K, nt)
        return Kernels(modes.astype(int), x0.reshape(K, n), xp.reshape(K, n), G.reshape(K, n, n),
                        covariance(chol[0]), covariance(chol[1]), src.astype(int), dst.astype(int), weight,
                        eps.reshape(L, n), delta.reshape(L, n))


class Kernels(NamedTuple):
    """One step's backward kernels: per mode q (K) ``x0``, ``xp``, ``G`` (within-pair gain),
    ``Sigma`` (conditional covariance), ``Pw`` (within-pair prediction covariance); per pair (L)
    ``src``, ``dst``, ``weight``, ``eps``, ``delta``."""

    modes: np.ndarray
    x0: np.ndarray
    xp: np.ndarray
    G: np.ndarray
    Sigma: np.ndarray
    Pw: np.ndarray
    src: np.ndarray
    dst: np.ndarray
    weight: np.ndarray
    eps: np.ndarray
    delta: np.ndarray


def backward_step(layout: StateLayout, kern: Kernels, xs: np.ndarray, Ps: np.ndarray, alpha_s: np.ndarray):
    """One step of the backward pass: the smoothed modes at k (``xs`` (M, n), ``Ps`` (M, n, n),
    ``alpha_s`` (M,)) and the kernels of the step k-1 -> k -> the smoothed modes at k-1 and the
    fused smoothed estimate at k-1: ``(xs, Ps, alpha_s, x, P)``."""
    q, dst, delta = kern.modes, kern.dst, kern.delta
    K, M, n = q.size, alpha_s.size, layout.dim
    a = alpha_s[q]
    c = np.bincount(dst, weights=kern.weight, minlength=K)
    ok = (a > 0) & (c > 0)
    if not ok.any():  # none of the smoothed mass is in this step's modes (underflow): filtered
        a, ok = c.copy(), c > 0
    mu = kern.weight / np.where(c > 0, c, 1.0)[dst]
    # what the data after k-1 say about x_k given q: the smoothed moments divided by the
    # predicted ones, in information form (Lam, eta), origin at q's prediction
    Pp = kern.Pw.copy()
    np.add.at(Pp, dst, mu[:, None, None] * delta[:, :, None] * delta[:, None, :])
    eye = np.eye(n)
    Ps_q = np.where(ok[:, None, None], Ps[q], Pp)  # a mode without smoothed mass: no message
    r = np.where(ok[:, None], layout.residual(xs[q], kern.xp), 0.0)
    Lam = _clip_psd(np.linalg.solve(Ps_q, eye) - np.linalg.solve(Pp, eye))
    eta = np.linalg.solve(Ps_q, r[..., None])[..., 0]  # (K, n)
    A = eye + Lam @ kern.Pw
    Mq = np.linalg.solve(A, Lam)
    Mq = 0.5 * (Mq + np.swapaxes(Mq, -1, -2))  # (Pw + B)^-1, B the backward covariance
    # which mode at k-1, given q at k: the pair's prior weight times the likelihood of the
    # backward message under the pair's prediction (the evidence the data after k-1 give about
    # m_{k-1} through x_k)
    Ainv_eta = np.linalg.solve(A, eta[..., None])[..., 0]
    logw = (np.log(np.maximum(kern.weight, 1e-300)) + np.einsum("li,li->l", delta, Ainv_eta[dst])
            - 0.5 * np.einsum("li,lij,lj->l", delta, Mq[dst], delta))
    top = np.full(K, -np.inf)
    np.maximum.at(top, dst, logw)
    pw = np.exp(logw - top[dst])
    pw = pw / np.bincount(dst, weights=pw, minlength=K)[dst] * np.where(ok, a, 0.0)[dst]  # (L,)
    # x_k given the pair: its prediction N(xp + delta, Pw) times the backward message
    u = np.linalg.solve(A[dst], (eta[dst] - np.einsum("lij,lj->li", Lam[dst], delta))[..., None])[..., 0]
    dx = np.einsum("lij,lj->li", kern.Pw[dst], u)  # smoothed x_k of the pair minus its prediction
    Ps_pair = kern.Pw - kern.Pw @ Mq @ kern.Pw  # (K, n, n), the same for the pairs into q
    m = layout.normalize(kern.x0[dst] + kern.eps + np.einsum("lij,lj->li", kern.G[dst], dx))
    V = (kern.Sigma + kern.G @ Ps_pair @ np.swapaxes(kern.G, -1, -2))[dst]
    alpha = np.bincount(kern.src, weights=pw, minlength=M)
    alpha = alpha / alpha.sum()
    xs_new, Ps_new, _ = group_moments(layout, m, V, pw, kern.src, M)
    xf, Pf, _ = group_moments(layout, m, V, pw, np.zeros(pw.size, int), 1)
    return xs_new, 0.5 * (Ps_new + np.swapaxes(Ps_new, -1, -2)), alpha, xf[0], 0.5 * (Pf[0] + Pf[0].T)


def _clip_psd(A: np.ndarray) -> np.ndarray:
    """The symmetric part of A (..., n, n) with its negative eigenvalues set to zero."""
    w, V = np.linalg.eigh(0.5 * (A + np.swapaxes(A, -1, -2)))
    return (V * np.maximum(w, 0.0)[..., None, :]) @ np.swapaxes(V, -1, -2)
