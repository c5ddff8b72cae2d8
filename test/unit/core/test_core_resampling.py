"""Resampling (core.resampling): Fearnhead & Clifford's optimal selection and the classical schemes.

Oracles: the defining properties, checked by seeded Monte Carlo (z-tests with the empirical
standard error over independent repetitions) and by a bisection for F&C's threshold c written
here. With R repetitions and K tested components, |z| < 4.5 per component fails a correct
implementation with probability below K * 7e-6 (normal tails; R is large enough for the CLT).
"""
from __future__ import annotations

import numpy as np
import pytest

from shepf_ros.core.resampling import SCHEMES, optimal_selection

Z_MAX = 4.5


def fc_threshold(w, n):
    """c with sum_i min(c w_i, 1) = n, by bisection (monotone in c)."""
    lo, hi = 0.0, n / w.min()
    for _ in range(200):
        c = 0.5 * (lo + hi)
        lo, hi = (c, hi) if np.minimum(c * w, 1.0).sum() < n else (lo, c)
    return 0.5 * (lo + hi)


def z_scores(samples, expected):
    """(R, K) samples of quantities with known means (K,) -> z (K,), the exact ones separately."""
    mean = samples.mean(axis=0)
    se = samples.std(axis=0, ddof=1) / np.sqrt(samples.shape[0])
    exact = np.ptp(samples, axis=0) == 0  # the same value in every repetition
    np.testing.assert_array_equal(samples[0, exact], expected[exact])
    return (mean[~exact] - expected[~exact]) / se[~exact]


def test_optimal_selection_is_unbiased_keeps_the_large_weights_and_never_duplicates():
    rng = np.random.default_rng(0)
    C, n, R = 25, 8, 20000
    w = rng.gamma(1.0, size=C) + 0.05
    w[:3] *= 8.0  # a few large weights, kept whole
    w /= w.sum()
    c = fc_threshold(w, n)
    whole = np.flatnonzero(c * w >= 1.0)
    assert 1 <= whole.size < n  # some candidates are kept whole, the rest are sampled
    assert R * c * w.min() > 100  # every sampled candidate is drawn often enough for the CLT
    new = np.zeros((R, C))
    for r in range(R):
        idx, wn = optimal_selection(w, n, rng)
        assert idx.size == wn.size <= n
        assert np.unique(idx).size == idx.size  # no duplicates
        new[r, idx] = wn
        # the large ones survive exactly, with their own weight
        assert set(whole) <= set(idx.tolist())
        np.testing.assert_array_equal(new[r, whole], w[whole])
        # the others come back with weight 1/c; the total is conserved exactly
        rest = ~np.isin(idx, whole)
        np.testing.assert_allclose(wn[rest], 1.0 / c, rtol=1e-12)
        assert abs(wn.sum() - 1.0) < 1e-12
    z = z_scores(new, w)
    assert np.abs(z).max() < Z_MAX, f"biased selection, |z| = {np.abs(z).max():.2f}"


def test_optimal_selection_with_enough_room_keeps_everything():
    w = np.array([0.5, 0.2, 0.3])
    idx, wn = optimal_selection(w, 3, np.random.default_rng(0))
    np.testing.assert_array_equal(np.sort(idx), [0, 1, 2])
    np.testing.assert_array_equal(wn[np.argsort(idx)], w)


@pytest.mark.parametrize("scheme", sorted(SCHEMES))
@pytest.mark.parametrize("n", [7, 40])
def test_classical_schemes_are_unbiased_for_any_count(scheme, n):
    rng = np.random.default_rng(1)
    C, R = 15, 4000
    w = rng.gamma(1.0, size=C) + 0.05
    w /= w.sum()
    counts = np.zeros((R, C))
    for r in range(R):
        idx = SCHEMES[scheme](w, rng, n)
        assert idx.shape == (n,) and idx.min() >= 0 and idx.max() < C
        counts[r] = np.bincount(idx, minlength=C)
        if scheme == "systematic":  # each count is floor or ceil of n w_i
            assert np.all(counts[r] >= np.floor(n * w)) and np.all(counts[r] <= np.ceil(n * w))
        if scheme == "residual":
            assert np.all(counts[r] >= np.floor(n * w))
    z = z_scores(counts, n * w)
    assert np.abs(z).max() < Z_MAX, f"{scheme}: biased counts, |z| = {np.abs(z).max():.2f}"


@pytest.mark.parametrize("w, n", [
    ([0.6, 0.4, 0.0], 2),  # as many non-zero weights as places
    ([0.5, 0.3, 0.2, 0.0, 0.0], 4),  # fewer non-zero weights than places
    ([0.5, 0.3, 0.2, 0.0, 0.0], 3),
    ([0.0, 0.7, 0.0, 0.3, 0.0, 0.0], 5),
])
def test_optimal_selection_with_underflowed_weights_keeps_every_nonzero_candidate(w, n):
    """Candidates whose weight underflowed to zero (exp of a very negative log weight in
    rbpf.step) while at most n others are non-zero: every non-zero candidate has c w >= 1 for
    any admissible c, so all of them must be kept with their own weight, and no zero one."""
    w = np.asarray(w, float)
    idx, wn = optimal_selection(w, n, np.random.default_rng(0))
    nz = np.flatnonzero(w)
    np.testing.assert_array_equal(np.sort(idx), nz)
    np.testing.assert_array_equal(wn[np.argsort(idx)], w[nz])


def test_optimal_selection_with_a_subnormal_tail_keeps_the_weighty_and_warns_of_nothing():
    """Weights of 1e-320 beside normal ones (exp of log weights 740 below the largest): c =
    (n - k) / tail overflows if divided out. Closed form: with n = 3 places and weights (0.6,
    0.4, 1e-320 x 4), c = 1 / 1e-320 is past the largest float, so the selection is the two whole
    candidates (c w >= 1 for them at any admissible c), weights their own, no others, and no
    overflow."""
    tiny = 1e-320
    w = np.array([tiny, 0.6, tiny, 0.4, tiny, tiny])
    with np.errstate(all="raise"):
        idx, wn = optimal_selection(w, 3, np.random.default_rng(0))
    np.testing.assert_array_equal(np.sort(idx), [1, 3])
    np.testing.assert_array_equal(wn[np.argsort(idx)], [0.6, 0.4])
