"""Tests of shepf_ros.core.linalg: ``tria`` and the batched Cholesky rank-1 update / downdate.

Oracles: ``numpy.linalg.cholesky`` of the updated matrix (the lower factor with positive
diagonal is unique, so the factors themselves must agree) and the eigenvalue-clipped nearest
positive semi-definite matrix for the fallback of a downdate that loses definiteness.
"""
import numpy as np
import pytest

from shepf_ros.core.linalg import cholupdate, tria


def random_spd(rng, batch, n):
    """(batch, n, n) well-conditioned symmetric positive definite matrices."""
    A = rng.standard_normal((batch, n, n))
    return A @ np.swapaxes(A, -1, -2) + n * np.eye(n)


def assert_lower_positive(S):
    assert np.all(np.triu(S, k=1) == 0.0), "factor is not lower triangular"
    assert np.all(np.diagonal(S, axis1=-2, axis2=-1) > 0), "factor diagonal is not positive"


@pytest.mark.parametrize("n", [1, 4, 7])
def test_update_matches_cholesky_of_updated_matrix(n):
    rng = np.random.default_rng(10 + n)
    P = random_spd(rng, 64, n)  # (64, n, n)
    S = np.linalg.cholesky(P)
    v = 3.0 * rng.standard_normal((64, n))
    S1, n_fb = cholupdate(S, v, 1.0)
    expected = np.linalg.cholesky(P + v[:, :, None] * v[:, None, :])
    assert n_fb == 0
    assert_lower_positive(S1)
    np.testing.assert_allclose(S1, expected, rtol=1e-11, atol=1e-11 * np.abs(expected).max())
    np.testing.assert_array_equal(S, np.linalg.cholesky(P))  # input not modified


@pytest.mark.parametrize("n", [1, 4, 7])
def test_downdate_matches_cholesky_of_downdated_matrix(n):
    rng = np.random.default_rng(20 + n)
    P = random_spd(rng, 64, n)
    S = np.linalg.cholesky(P)
    # v = c S z with |z| = 1 gives v^T P^-1 v = c^2 < 1: P - v v^T stays positive definite.
    z = rng.standard_normal((64, n))
    z /= np.linalg.norm(z, axis=1, keepdims=True)
    c = rng.uniform(0.1, 0.95, (64, 1))
    v = c * np.einsum("bij,bj->bi", S, z)
    S1, n_fb = cholupdate(S, v, -1.0)
    expected = np.linalg.cholesky(P - v[:, :, None] * v[:, None, :])
    assert n_fb == 0
    assert_lower_positive(S1)
    # conditioning of P - v v^T grows like 1 / (1 - c^2) <= ~10
    np.testing.assert_allclose(S1, expected, rtol=1e-9, atol=1e-10 * np.abs(expected).max())


def test_mixed_signs_per_batch_member():
    rng = np.random.default_rng(3)
    n = 4
    P = random_spd(rng, 10, n)
    S = np.linalg.cholesky(P)
    z = rng.standard_normal((10, n))
    z /= np.linalg.norm(z, axis=1, keepdims=True)
    v = 0.7 * np.einsum("bij,bj->bi", S, z)
    sign = np.where(np.arange(10) % 2 == 0, 1.0, -1.0)  # (10,)
    S1, n_fb = cholupdate(S, v, sign)
    expected = np.linalg.cholesky(P + sign[:, None, None] * v[:, :, None] * v[:, None, :])
    assert n_fb == 0
    np.testing.assert_allclose(S1, expected, rtol=1e-10, atol=1e-10 * np.abs(expected).max())


def test_batch_shape_two_leading_dims():
    rng = np.random.default_rng(4)
    P = random_spd(rng, 12, 4).reshape(3, 4, 4, 4)  # (modes, particles, n, n)
    S = np.linalg.cholesky(P)
    v = rng.standard_normal((3, 4, 4))
    S1, n_fb = cholupdate(S, v, 1.0)
    expected = np.linalg.cholesky(P + v[..., :, None] * v[..., None, :])
    assert S1.shape == (3, 4, 4, 4) and n_fb == 0
    np.testing.assert_allclose(S1, expected, rtol=1e-11, atol=1e-11 * np.abs(expected).max())


def nearest_psd(A):
    """Frobenius-nearest positive semi-definite matrix: eigenvalues clipped at zero."""
    w, V = np.linalg.eigh(0.5 * (A + np.swapaxes(A, -1, -2)))
    return (V * np.maximum(w, 0.0)[..., None, :]) @ np.swapaxes(V, -1, -2)


def test_downdate_losing_definiteness_takes_counted_fallback():
    rng = np.random.default_rng(5)
    n, batch = 4, 20
    P = random_spd(rng, batch, n)
    S = np.linalg.cholesky(P)
    z = rng.standard_normal((batch, n))
    z /= np.linalg.norm(z, axis=1, keepdims=True)
    broken = np.zeros(batch, bool)
    broken[[1, 7, 8, 15]] = True
    c = np.where(broken, 1.5, 0.5)[:, None]  # c > 1: P - v v^T has a negative eigenvalue
    v = c * np.einsum("bij,bj->bi", S, z)
    target = P - v[:, :, None] * v[:, None, :]
    assert (np.linalg.eigvalsh(target[broken]).min(axis=1) < 0).all()

    S1, n_fb = cholupdate(S, v, -1.0)

    assert n_fb == broken.sum()
    assert np.isfinite(S1).all()
    assert np.all(np.triu(S1, k=1) == 0.0)
    # healthy members are exact downdates
    np.testing.assert_allclose(S1[~broken], np.linalg.cholesky(target[~broken]), rtol=1e-9,
                               atol=1e-10 * np.abs(S1).max())
    # broken ones: the factor of (nearly) the nearest PSD matrix, not garbage
    SS = S1[broken] @ np.swapaxes(S1[broken], -1, -2)
    ref = nearest_psd(target[broken])
    scale = np.abs(target[broken]).max(axis=(1, 2), keepdims=True)
    assert np.abs(SS - ref).max() <= 1e-6 * scale.max()


def test_downdate_of_zero_factor_is_finite():
    S = np.zeros((2, 3, 3))
    v = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    S1, n_fb = cholupdate(S, v, -1.0)
    assert np.isfinite(S1).all()
    assert n_fb >= 1


@pytest.mark.parametrize("shape", [(4, 9), (4, 12), (7, 7), (1, 5)])
def test_tria_lower_positive_and_reproduces_product(shape):
    rng = np.random.default_rng(sum(shape))
    A = rng.standard_normal((30,) + shape)  # (30, n, m), m >= n
    S = tria(A)
    n = shape[0]
    assert S.shape == (30, n, n)
    assert_lower_positive(S)
    AAt = A @ np.swapaxes(A, -1, -2)
    np.testing.assert_allclose(S @ np.swapaxes(S, -1, -2), AAt, rtol=1e-12, atol=1e-12 * np.abs(AAt).max())
    # full-rank A A^T has exactly one such factor: its Cholesky factor
    np.testing.assert_allclose(S, np.linalg.cholesky(AAt), rtol=1e-10, atol=1e-12 * np.abs(S).max())


def test_tria_with_fewer_columns_than_rows():
    rng = np.random.default_rng(8)
    A = rng.standard_normal((5, 4, 2))  # rank 2
    S = tria(A)
    assert S.shape == (5, 4, 4)
    assert np.all(np.triu(S, k=1) == 0.0)
    assert np.all(np.diagonal(S, axis1=-2, axis2=-1) >= 0)
    AAt = A @ np.swapaxes(A, -1, -2)
    np.testing.assert_allclose(S @ np.swapaxes(S, -1, -2), AAt, atol=1e-12 * np.abs(AAt).max())
