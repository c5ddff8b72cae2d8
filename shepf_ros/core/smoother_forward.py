"""What a recorded forward step gives the smoother (:mod:`.smoother`): the record
:class:`Transition` and the helpers the hybrid steps build it with. Numpy only.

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
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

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


def covariance(S: np.ndarray) -> np.ndarray:
    """``S S^T`` of lower factors (..., n, n)."""
    return S @ np.swapaxes(S, -1, -2)


def group_moments(layout: StateLayout, x: np.ndarray, P: np.ndarray, w: np.ndarray, group: np.ndarray,
                  n_groups: int):
    """Moments of the mixtures ``sum_{c in g} w_c N(x_c, P_c)`` of each group g (weights
    normalised within the group): means (G, n), covariances (G, n, n), and each component's
    deviation (C, n) from its group's mean. Groups without a component are zero. The means are
    StateLayout.mean's (angles as wrapped offsets from the group's first component)."""
    return _moments(layout, x, P, Grouping.of(w, group, n_groups))


class Grouping(NamedTuple):
    """Components (C,) in groups: ``W`` (G, C) their weights normalised within each group
    (:func:`group_weights`), ``group`` (C,), and the groups ``present`` with the index of the
    ``first`` component of each."""

    W: np.ndarray
    group: np.ndarray
    present: np.ndarray
    first: np.ndarray

    @classmethod
    def of(cls, w: np.ndarray, group: np.ndarray, n_groups: int) -> Grouping:
        present, first = np.unique(group, return_index=True)
        return cls(group_weights(w, group, n_groups), group, present, first)


def _moments(layout: StateLayout, x: np.ndarray, P: np.ndarray, g: Grouping):
    """:func:`group_moments` of components x (C, n), P (C, n, n) grouped by ``g``."""
    ref = np.zeros((g.W.shape[0], x.shape[-1]))
    ref[g.present] = x[g.first]
    mean = layout.normalize(ref + g.W @ layout.residual(x, ref[g.group]))
    dev = layout.residual(x, mean[g.group])
    return mean, weighted_sum(g.W, P, dev, dev), dev


def group_weights(w: np.ndarray, group: np.ndarray, n_groups: int) -> np.ndarray:
    """(G, C): the weights w (C,) of each group's components normalised within the group
    (uniform where they sum to zero), zero outside it."""
    total = np.bincount(group, weights=w, minlength=n_groups)[group]
    count = np.bincount(group, minlength=n_groups)[group]
    W = np.zeros((n_groups, w.size))
    W[group, np.arange(w.size)] = np.where(total > 0, w / np.where(total > 0, total, 1.0), 1.0 / count)
    return W


def weighted_sum(W: np.ndarray, P: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``sum_c W_gc (P_c + a_c b_c^T)`` (G, n, n) of W (G, C), P (C, n, n), a, b (C, n): one
    matrix product over the flattened terms."""
    G, (C, n) = W.shape[0], a.shape
    terms = a[:, :, None] * b[:, None, :]  # (C, n, n)
    terms += P
    return (W @ terms.reshape(C, n * n)).reshape(G, n, n)


def mixture_transition(layout: StateLayout, n_modes: int, src: np.ndarray, dst: np.ndarray, w: np.ndarray,
                       x0: np.ndarray, P0: np.ndarray, xp: np.ndarray, Pp: np.ndarray,
                       C: np.ndarray) -> tuple[np.ndarray, ...]:
    """The per-mode summary of a step's candidates (candidate c: from mode ``src[c]`` into
    ``dst[c]`` with prior weight ``w[c]``, its prior ``x0, P0``, prediction ``xp, Pp`` and their
    cross-covariance ``C``): the first eleven fields of a :class:`Transition` (modes entered,
    their moments, the pairs of modes)."""
    modes, col, g = mode_groups(w, dst)
    m0, c0, d0 = _moments(layout, x0, P0, g)
    mp, cp, dp = _moments(layout, xp, Pp, g)
    Cq = weighted_sum(g.W, C, d0, dp)
    return (modes, m0, c0, mp, cp, Cq, *mode_pairs(src, col, modes.size, w, d0, dp))


def mode_groups(w: np.ndarray, dst: np.ndarray) -> tuple[np.ndarray, np.ndarray, Grouping]:
    """The modes entered (K,) by candidates entering ``dst`` (C,) with weights w (C,), each
    candidate's column in them (C,), and the candidates grouped by it."""
    modes = np.unique(dst)
    col = np.searchsorted(modes, dst)
    return modes, col, Grouping.of(w, col, modes.size)


def mode_pairs(src: np.ndarray, col: np.ndarray, K: int, w: np.ndarray, d0: np.ndarray, dp: np.ndarray):
    """The pairs (mode j at k-1, column q of the modes entered) of candidates from ``src`` (C,)
    into ``col`` (C,) with weights w, deviations d0, dp (C, n) from their mode's prior and
    prediction: ``src``, ``dst``, ``weight``, ``eps``, ``delta`` of a :class:`Transition`."""
    pair, inverse = np.unique(src * K + col, return_inverse=True)  # pairs (j, q), sorted
    weight = np.bincount(inverse, weights=w, minlength=pair.size)
    Wp = group_weights(w, inverse, pair.size)  # the pair's share of q's mixture: its mean offsets
    return pair // K, pair % K, weight, Wp @ d0, Wp @ dp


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
    F_T = solve_spd(P0, C)  # (K, n, n) = P0^-1 C = F^T
    delta = np.einsum("li,lij->lj", eps, F_T[dst])
    return Transition(ia, x0, P0, xp, Pp, C, src, dst, sub[src, dst], eps, delta, x, P, alpha)


def solve_spd(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """``A^-1 B`` for symmetric positive (semi-)definite A (..., n, n); a singular A by least
    squares (a state with no variance gets no gain)."""
    try:
        return np.linalg.solve(A, B)
    except np.linalg.LinAlgError:
        return np.linalg.pinv(A, hermitian=True) @ B
