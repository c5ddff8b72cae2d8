"""Smoothing the hybrid estimate: a recorder of the forward pass and the backward pass, for a whole
recording (:meth:`SmoothingRecorder.smooth`) or a sliding window (:class:`FixedLagSmoother`).
Numpy only; the same backward pass serves the Gaussian methods and the particle method.

**Forward pass.** With ``record=True`` a hybrid step (``imm.step``, ``rbpf.step``) also returns a
:class:`Transition`, what the step k-1 -> k tells the smoother. For each mode q propagated at k:
the moments of ``x_{k-1}`` given ``m_k = q`` (the mixed prior of eq. 19 in the Gaussian bank; in
the particle filter the mixture of the candidates that enter q, weighted by their prior
weights), the predicted moments of ``x_k`` given q, and their cross-covariance, from the sigma
points of the time update ``C = sum_i Wc_i (X_i - x_{k-1}) (f(X_i) - x_k^-)^T`` (plus, for a
mixture, the spread of the components' means); the joint mode probabilities
``Lambda_jq = P(m_{k-1} = j, m_k = q | Y_{k-1})`` (transition rows times mode probabilities; for
the particles the candidates' prior weights summed per pair of modes, so each particle's own
guard probability is in them); and the filtered moments of each mode at k.

**Recorder.** Per step and propagated mode it keeps the backward kernel of the unscented RTS
smoother (Saerkkae 2008), ``G_q = C_q (P_q^-)^-1`` and the conditional covariance
``Sigma_q = P0_q - G_q C_q^T`` of ``x_{k-1}`` given ``x_k`` (as a Cholesky factor), with the
means ``x0_q``, ``x_q^-`` and the column ``Lambda_:q``: ``2n`` doubles, ``n^2 + n (n + 1) / 2``
numbers of the chosen ``dtype`` (float32 by default: a factor, so always a covariance) and M
doubles per mode, whatever the number of particles. The filtered per-mode moments are kept for
the last step only (the backward pass starts there). A filter restart (``Transition.start``)
opens a new segment; segments are smoothed apart.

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
the RTS smoother. Why per-mode summaries for the particles (and not forward-filtering
backward-simulation over the particles): the particles are mode histories, and what the
backward pass needs of them is which mode when (``Lambda``, with every particle's own switching
probability) and each mode's Gaussian kernel, whose spread includes the particles' disagreement
within the mode. Storing the particles themselves would cost N / M times as much (300 particles,
6 modes: 50x, ~10 GB for a 2-hour flight) and backward simulation would add Monte-Carlo noise.
"""
from __future__ import annotations

import math
from collections import deque
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from .linalg import chol_psd
from .state import StateLayout


class Transition(NamedTuple):
    """What one forward step k-1 -> k gives the smoother (module docstring).

    Per mode q propagated at k (``modes`` (K,)): ``x0``, ``P0`` (K, n), (K, n, n) moments of
    ``x_{k-1}`` given q; ``xp``, ``Pp`` predicted moments of ``x_k`` given q; ``C`` (K, n, n)
    their cross-covariance. Per pair of modes (j at k-1, q at k) with a nonzero probability
    (L pairs): ``src`` (L,) j, ``dst`` (L,) the index of q in ``modes``, ``weight`` (L,)
    ``P(m_{k-1} = j, m_k = q | Y_{k-1})``, ``eps`` (L, n) the mean of the part of q's prior that
    comes from j minus ``x0_q``, ``delta`` (L, n) the same for the prediction. Filtered at k:
    ``x``, ``P`` (M, n), (M, n, n), ``alpha`` (M,) of every mode (rows with ``alpha == 0`` are
    not used); ``start``: the step left the filter's initial state.
    """

    modes: np.ndarray
    x0: np.ndarray
    P0: np.ndarray
    xp: np.ndarray
    Pp: np.ndarray
    C: np.ndarray
    src: np.ndarray
    dst: np.ndarray
    weight: np.ndarray
    eps: np.ndarray
    delta: np.ndarray
    x: np.ndarray
    P: np.ndarray
    alpha: np.ndarray
    start: bool = False


@dataclass
class SmoothedEstimate:
    """Smoothed estimate at ``t`` [s]: ``x`` (n,), ``P`` (n, n) (frame and layout of the
    filter's estimate), ``mode_probabilities`` (M,) in model-file order."""

    t: float
    x: np.ndarray
    P: np.ndarray
    mode_probabilities: np.ndarray
    mode_names: tuple[str, ...]
    state_names: tuple[str, ...]

    @property
    def map_mode(self) -> int:
        return int(np.argmax(self.mode_probabilities))

    @property
    def map_mode_name(self) -> str:
        return self.mode_names[self.map_mode]


def covariance(S: np.ndarray) -> np.ndarray:
    """``S S^T`` of lower factors (..., n, n)."""
    return S @ np.swapaxes(S, -1, -2)


def group_moments(layout: StateLayout, x: np.ndarray, P: np.ndarray, w: np.ndarray, group: np.ndarray,
                  n_groups: int):
    """Moments of the mixtures ``sum_{c in g} w_c N(x_c, P_c)`` of each group g (weights
    normalised within the group): means (G, n), covariances (G, n, n), and each component's
    deviation (C, n) from its group's mean. Groups without a component are zero."""
    n = x.shape[-1]
    mean, cov, dev = np.zeros((n_groups, n)), np.zeros((n_groups, n, n)), np.zeros_like(x)
    for g in np.unique(group):
        sel = np.flatnonzero(group == g)
        total = w[sel].sum()
        wg = w[sel] / total if total > 0 else np.full(sel.size, 1.0 / sel.size)
        mean[g] = layout.mean(x[sel], wg, axis=0)
        d = layout.residual(x[sel], mean[g][None])
        cov[g] = np.einsum("c,cij->ij", wg, P[sel] + d[:, :, None] * d[:, None, :])
        dev[sel] = d
    return mean, cov, dev


def mixture_transition(layout: StateLayout, n_modes: int, src: np.ndarray, dst: np.ndarray, w: np.ndarray,
                       x0: np.ndarray, P0: np.ndarray, xp: np.ndarray, Pp: np.ndarray,
                       C: np.ndarray) -> tuple[np.ndarray, ...]:
    """The per-mode summary of a step's candidates (candidate c: from mode ``src[c]`` into
    ``dst[c]`` with prior weight ``w[c]``, its prior ``x0, P0``, prediction ``xp, Pp`` and their
    cross-covariance ``C``): the first eleven fields of a :class:`Transition` (modes entered,
    their moments, the pairs of modes)."""
    modes = np.unique(dst)
    K = modes.size
    col = np.searchsorted(modes, dst)
    m0, c0, d0 = group_moments(layout, x0, P0, w, col, K)
    mp, cp, dp = group_moments(layout, xp, Pp, w, col, K)
    Cq = np.zeros_like(c0)
    for i in range(K):
        sel = np.flatnonzero(col == i)
        spread = d0[sel][:, :, None] * dp[sel][:, None, :]
        Cq[i] = np.einsum("c,cij->ij", _normalised(w[sel]), C[sel] + spread)
    pair, inverse = np.unique(src * K + col, return_inverse=True)  # pairs (j, q), sorted
    weight = np.bincount(inverse, weights=w, minlength=pair.size)
    eps, delta = np.zeros((pair.size, x0.shape[1])), np.zeros((pair.size, x0.shape[1]))
    for i in range(pair.size):  # the pair's share of q's mixture: its mean offsets
        sel = np.flatnonzero(inverse == i)
        wi = _normalised(w[sel])
        eps[i], delta[i] = wi @ d0[sel], wi @ dp[sel]
    return modes, m0, c0, mp, cp, Cq, pair // K, pair % K, weight, eps, delta


def gaussian_transition(layout: StateLayout, mix: np.ndarray, x_prev: np.ndarray, ia: np.ndarray,
                        x0: np.ndarray, P0: np.ndarray, xp: np.ndarray, Pp: np.ndarray, C: np.ndarray,
                        x: np.ndarray, P: np.ndarray, alpha: np.ndarray, tol: float) -> Transition:
    """The :class:`Transition` of a Gaussian bank's step: ``mix`` (M, M) the joint probabilities
    ``gamma_jq alpha_j``, ``x_prev`` (M, n) the modes' filtered means at k-1, ``ia`` (K,) the
    modes propagated, with their mixed priors ``x0, P0``, predictions ``xp, Pp``, cross ``C``;
    filtered ``x, P, alpha`` at k. Mixing weights below ``tol`` are no pair (as in the mixing).
    The offset of the prediction from mode j is linearised: ``delta = F eps`` with the
    statistically linearised transition ``F = C^T P0^-1`` of the mode's time update."""
    sub = mix[:, ia]
    mu = sub / np.where(sub.sum(axis=0) > 0, sub.sum(axis=0), 1.0)
    src, dst = np.nonzero(mu > tol)
    eps = layout.residual(x_prev[src], x0[dst])
    F_T = _solve_spd(P0, C)  # (K, n, n) = P0^-1 C = F^T
    delta = np.einsum("li,lij->lj", eps, F_T[dst])
    return Transition(ia, x0, P0, xp, Pp, C, src, dst, sub[src, dst], eps, delta, x, P, alpha)


def _normalised(w: np.ndarray) -> np.ndarray:
    total = w.sum()
    return w / total if total > 0 else np.full(w.size, 1.0 / w.size)


# ------------------------------------------------------------------------------- storage
class _Layout:
    """Packing of one step: float64 ``[t, K, L, modes (K), src (L), dst (L), weight (L),
    x0 (K n), xp (K n)]`` and ``dtype`` ``[G (K n n), chol(Sigma) (K T), chol(Pw) (K T),
    eps (L n), delta (L n)]`` (T = n (n + 1) / 2, lower triangles packed)."""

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
        G = np.swapaxes(_solve_spd(Ppw, np.swapaxes(Cw, -1, -2)), -1, -2)  # Cw Ppw^-1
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

    def unpack(self, f64: np.ndarray, low: np.ndarray) -> _Kernels:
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
        return _Kernels(modes.astype(int), x0.reshape(K, n), xp.reshape(K, n), G.reshape(K, n, n),
                        covariance(chol[0]), covariance(chol[1]), src.astype(int), dst.astype(int), weight,
                        eps.reshape(L, n), delta.reshape(L, n))


class _Kernels(NamedTuple):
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


def _solve_spd(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """``A^-1 B`` for symmetric positive (semi-)definite A (..., n, n); a singular A by least
    squares (a state with no variance gets no gain)."""
    try:
        return np.linalg.solve(A, B)
    except np.linalg.LinAlgError:
        return np.linalg.pinv(A, hermitian=True) @ B


class _Segment:
    """The steps of one filter run (between restarts) and the filtered modes of its last step."""

    def __init__(self):
        self.steps: deque[tuple[np.ndarray, np.ndarray]] = deque()
        self.terminal: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        self.ended = False


class SmoothingRecorder:
    """Keeps what the backward pass needs of every step (module docstring) and runs it.

    ``layout``: the state layout (angles); ``mode_names``: the model's modes; ``dtype`` of the
    kernels' matrices (float32 halves the memory; float64 for exact comparisons). Feed it with
    :meth:`add` (a time and a :class:`Transition`) or :meth:`add_estimate` (an ``Estimate`` of an
    estimator with ``record_transitions`` on; its ``transition`` is taken off it).
    """

    def __init__(self, layout: StateLayout, mode_names: Sequence[str], dtype=np.float32):
        self.layout = layout
        self.mode_names = tuple(mode_names)
        self.dtype = np.dtype(dtype)
        self._pack = _Layout(layout.dim, len(self.mode_names))
        self.segments: list[_Segment] = []

    # -------------------------------------------------------------------- input
    def add(self, t: float, tr: Transition) -> None:
        if tr.start or not self.segments or self.segments[-1].ended:
            if self.segments:
                self.segments[-1].ended = True
            self.segments.append(_Segment())
        seg = self.segments[-1]
        seg.steps.append(self._pack.pack(float(t), tr, self.dtype))
        seg.terminal = (tr.x.copy(), tr.P.copy(), tr.alpha.copy())

    def add_estimate(self, est) -> None:
        tr = getattr(est, "transition", None)
        if tr is None:
            raise ValueError("estimate has no transition record: create the estimator with "
                             "record_transitions=True")
        self.add(est.t, tr)
        est.transition = None

    def end_segment(self) -> None:
        """The running filter stopped (its next step will have ``start``)."""
        if self.segments:
            self.segments[-1].ended = True

    @property
    def steps(self) -> int:
        return sum(len(s.steps) for s in self.segments)

    @property
    def nbytes(self) -> int:
        """Bytes of the stored arrays (numpy's per-array overhead, ~100 bytes a step, not included)."""
        return sum(a.nbytes + b.nbytes for s in self.segments for a, b in s.steps)

    # ------------------------------------------------------------------- output
    def iter_smoothed(self) -> Iterator[tuple[float, np.ndarray, np.ndarray, np.ndarray]]:
        """``(t, x (n,), P (n, n), alpha (M,))`` of every recorded step, newest first."""
        for seg in reversed(self.segments):
            yield from _backward(seg, self._pack, self.layout)

    def smooth(self) -> list[SmoothedEstimate]:
        """Smoothed estimates of every recorded step, in time order."""
        out = [SmoothedEstimate(t, x, P, a, self.mode_names, self.layout.names)
               for t, x, P, a in self.iter_smoothed()]
        out.reverse()
        return out


def _backward(seg: _Segment, pack: _Layout, layout: StateLayout):
    """The backward pass over one segment, newest step first (module docstring)."""
    steps = seg.steps
    if not steps or seg.terminal is None:
        return
    x, P, alpha = seg.terminal
    alpha = np.where(np.isfinite(alpha) & (alpha > 0), alpha, 0.0)
    alpha = alpha / alpha.sum()
    live = np.flatnonzero(alpha > 0)
    xf, Pf, _ = group_moments(layout, x[live], P[live], alpha[live], np.zeros(live.size, int), 1)
    yield pack.t(steps[-1][0]), xf[0], Pf[0], alpha
    for i in range(len(steps) - 1, 0, -1):
        x, P, alpha, xf, Pf = backward_step(layout, pack.unpack(*steps[i]), x, P, alpha)
        yield pack.t(steps[i - 1][0]), xf, Pf, alpha


def backward_step(layout: StateLayout, kern: _Kernels, xs: np.ndarray, Ps: np.ndarray, alpha_s: np.ndarray):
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


class FixedLagSmoother:
    """A sliding-window smoother: every recorded step is returned smoothed once the newest step
    is ``lag_s`` [s] later (or its filter run has ended), from a backward pass over the steps
    not yet returned. Memory: the window (``lag_s`` of steps)."""

    def __init__(self, layout: StateLayout, mode_names: Sequence[str], lag_s: float, dtype=np.float64):
        if not lag_s > 0:
            raise ValueError(f"lag_s must be > 0, got {lag_s}")
        self.lag_s = float(lag_s)
        self._rec = SmoothingRecorder(layout, mode_names, dtype)

    def add_estimate(self, est) -> None:
        self._rec.add_estimate(est)

    def add(self, t: float, tr: Transition) -> None:
        self._rec.add(t, tr)

    def end_segment(self) -> None:
        self._rec.end_segment()

    @property
    def window(self) -> int:
        """Steps held."""
        return self._rec.steps

    def pop_due(self) -> list[SmoothedEstimate]:
        """The smoothed estimates now due, in time order (each step once)."""
        rec, out = self._rec, list[SmoothedEstimate]()
        segs = rec.segments
        if not segs:
            return out
        t_new = rec._pack.t(segs[-1].steps[-1][0]) if segs[-1].steps else -math.inf
        for seg in list(segs):
            if not seg.steps:
                continue
            last_t = rec._pack.t(seg.steps[-1][0])
            cut = last_t if seg.ended else t_new - self.lag_s
            due = sum(1 for f64, _ in seg.steps if rec._pack.t(f64) <= cut)
            if due == 0:
                continue
            skip = len(seg.steps) - due  # the newest ones, not due
            got = []
            for k, (t, x, P, a) in enumerate(_backward(seg, rec._pack, rec.layout)):
                if k >= skip:
                    got.append(SmoothedEstimate(t, x, P, a, rec.mode_names, rec.layout.names))
            got.reverse()
            out += got
            for _ in range(due):
                seg.steps.popleft()
        self._rec.segments = [s for s in segs if s.steps or not s.ended]
        return out
