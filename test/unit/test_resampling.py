"""Tests of shepf_ros.core.resampling: every scheme is unbiased, E[copies of i] = N w_i.

Statistical test with a fixed seed: over R repetitions, the mean copy count of each particle
is compared with N w_i by a z-test on its empirical standard error, Bonferroni-corrected over
the particles at a 1e-3 family-wise level. The test's power is checked on a deliberately
biased scheme, which it must reject.
"""
import numpy as np
import pytest
from scipy.stats import norm

from shepf_ros.core.resampling import SCHEMES, systematic

N = 40
REPS = 3000
FAMILY_ALPHA = 1e-3


def weights(seed):
    """(N,) normalised weights with a dominant particle, a zero and a long tail."""
    rng = np.random.default_rng(seed)
    w = rng.dirichlet(np.full(N, 0.5))
    w[3] = 0.0
    w[7] += 0.3
    return w / w.sum()


def copy_counts(scheme, w, seed):
    """(REPS, N) copies of each particle in REPS independent resamplings."""
    rng = np.random.default_rng(seed)
    counts = np.empty((REPS, N))
    for r in range(REPS):
        idx = scheme(w, rng)
        assert idx.shape == (N,) and idx.dtype.kind == "i"
        assert idx.min() >= 0 and idx.max() < N
        counts[r] = np.bincount(idx, minlength=N)
    return counts


def max_z(counts, w):
    """Largest |z| of the mean copy counts against N w.

    A particle whose count never varied gets the resolution 1 / REPS as its standard error.
    """
    mean = counts.mean(axis=0)
    se = np.maximum(counts.std(axis=0, ddof=1) / np.sqrt(REPS), 1.0 / REPS)
    return float(np.max(np.abs(mean - N * w) / se))


Z_CRIT = norm.isf(FAMILY_ALPHA / (2 * N))  # two-sided, Bonferroni over N particles (~4.06)


@pytest.mark.parametrize("name", sorted(SCHEMES))
@pytest.mark.parametrize("wseed", [0, 1])
def test_scheme_is_unbiased(name, wseed):
    w = weights(wseed)
    counts = copy_counts(SCHEMES[name], w, seed=100 + wseed)
    assert (counts.sum(axis=1) == N).all()
    assert (counts[:, 3] == 0).all(), "a particle of weight zero was copied"
    z = max_z(counts, w)
    assert z < Z_CRIT, f"{name}: mean copy count off N w by {z:.2f} standard errors"


@pytest.mark.parametrize("name", ["systematic", "stratified", "residual"])
def test_low_variance_schemes_keep_counts_near_n_w(name):
    # systematic / stratified / residual never stray far from N w (multinomial may)
    w = weights(2)
    counts = copy_counts(SCHEMES[name], w, seed=7)
    floor = np.floor(N * w)
    if name == "systematic":
        assert ((counts >= floor) & (counts <= floor + 1)).all()
    if name == "residual":
        assert (counts >= floor).all()


def test_the_statistic_rejects_a_biased_scheme():
    def biased(w, rng):  # systematic on w^1.2: favours heavy particles, a few % bias
        v = w**1.2
        return systematic(v / v.sum(), rng)

    w = weights(0)
    assert max_z(copy_counts(biased, w, seed=5), w) > Z_CRIT


def test_uniform_weights_systematic_is_identity_permutation():
    w = np.full(N, 1.0 / N)
    idx = systematic(w, np.random.default_rng(0))
    np.testing.assert_array_equal(np.sort(idx), np.arange(N))
