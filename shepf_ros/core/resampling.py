"""Particle resampling schemes: each maps normalised weights (N,) to ancestor indices (N,).

All four are unbiased: the expected number of copies of particle i is ``N w_i``.
"""
from __future__ import annotations

import numpy as np


def _from_positions(w: np.ndarray, positions: np.ndarray) -> np.ndarray:
    cdf = np.cumsum(w)
    cdf[-1] = 1.0
    return np.minimum(np.searchsorted(cdf, positions, side="right"), w.size - 1)


def systematic(w: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    n = w.size
    return _from_positions(w, (rng.random() + np.arange(n)) / n)


def stratified(w: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    n = w.size
    return _from_positions(w, (rng.random(n) + np.arange(n)) / n)


def multinomial(w: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    return _from_positions(w, np.sort(rng.random(w.size)))


def residual(w: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    n = w.size
    copies = np.floor(n * w).astype(int)
    deterministic = np.repeat(np.arange(n), copies)
    rest = n - deterministic.size
    if rest == 0:
        return deterministic
    r = n * w - copies
    r /= r.sum()
    return np.concatenate([deterministic, _from_positions(r, np.sort(rng.random(rest)))])


SCHEMES = {"systematic": systematic, "stratified": stratified,
           "multinomial": multinomial, "residual": residual}
