"""Particle resampling schemes (a registry) and Fearnhead & Clifford's optimal selection.

Each classical scheme maps normalised weights (C,) and a count n to n ancestor indices; all
are unbiased (the expected number of copies of particle i is ``n w_i``).
"""
from __future__ import annotations

import numpy as np

FLOAT_MAX = float(np.finfo(float).max)


def _from_positions(w: np.ndarray, positions: np.ndarray) -> np.ndarray:
    cdf = np.cumsum(w)
    cdf[-1] = 1.0
    return np.minimum(np.searchsorted(cdf, positions, side="right"), w.size - 1)


def systematic(w: np.ndarray, rng: np.random.Generator, n: int | None = None) -> np.ndarray:
    n = w.size if n is None else n
    return _from_positions(w, (rng.random() + np.arange(n)) / n)


def stratified(w: np.ndarray, rng: np.random.Generator, n: int | None = None) -> np.ndarray:
    n = w.size if n is None else n
    return _from_positions(w, (rng.random(n) + np.arange(n)) / n)


def multinomial(w: np.ndarray, rng: np.random.Generator, n: int | None = None) -> np.ndarray:
    n = w.size if n is None else n
    return _from_positions(w, np.sort(rng.random(n)))


def residual(w: np.ndarray, rng: np.random.Generator, n: int | None = None) -> np.ndarray:
    n = w.size if n is None else n
    copies = np.floor(n * w).astype(int)
    deterministic = np.repeat(np.arange(w.size), copies)
    rest = n - deterministic.size
    if rest == 0:
        return deterministic
    r = n * w - copies
    r /= r.sum()
    return np.concatenate([deterministic, _from_positions(r, np.sort(rng.random(rest)))])


SCHEMES = {"systematic": systematic, "multinomial": multinomial,
           "stratified": stratified, "residual": residual}  # the only list of the schemes' names


def optimal_selection(w: np.ndarray, n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Keep at most ``n`` of the candidates with weights w (C,) (Fearnhead & Clifford 2003).

    Finds ``c`` with ``sum min(c w_i, 1) = n``; candidates with ``c w_i >= 1`` survive with their
    weight, the others are selected by systematic sampling with probability ``c w_i`` and get
    weight ``1 / c``. Unbiased (E[new weight of i] = w_i), no duplicates. Returns
    ``(indices (<= n,), weights (<= n,))``, weights not normalised.
    """
    w = np.asarray(w, float)
    if w.size <= n:
        return np.arange(w.size), w.copy()
    order = np.argsort(w)[::-1]
    ws = w[order]
    tail = np.cumsum(ws[::-1])[::-1]  # tail[k] = sum of ws[k:]
    # the k largest are kept whole while c w_k >= 1 with c = (n - k) / tail[k], compared without
    # the division: a tail of subnormal weights (1e-320) would overflow c; k is the first that is not
    head = np.arange(n)  # n < C here
    whole = (tail[:n] > 0) & ((n - head) * ws[:n] >= tail[:n])  # (n,)
    k = int(np.argmin(whole)) if not whole.all() else n
    kept = order[:k]
    if k == n or not tail[k] > (n - k) / FLOAT_MAX:  # no place left, or nothing of weight (zero, or
        return kept, w[kept].copy()  # so small that c overflows): the k kept whole are the selection
    c = (n - k) / tail[k]
    rest = order[k:]
    p = c * w[rest]  # (C - k,) each < 1, sum = n - k
    u = rng.random()
    picks = np.searchsorted(np.cumsum(p), u + np.arange(n - k), side="right")
    picks = np.minimum(picks, rest.size - 1)
    chosen = rest[picks]
    return np.concatenate([kept, chosen]), np.concatenate([w[kept], np.full(chosen.size, 1.0 / c)])
