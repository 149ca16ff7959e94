"""Kernel blocks against the naive reference and against finite differences of k itself."""

from __future__ import annotations

import numpy as np
import pytest
from gpisp_dense_reference import dkstar, k_blocks, kstar

from uagrasp.gpisp import kernel

L, SP = 0.1, 0.7


def _k(a: np.ndarray, b: np.ndarray) -> float:
    r = a - b
    return SP * SP * np.exp(-(r @ r) / (2 * L * L))


def test_reference_blocks_are_the_derivatives_of_k() -> None:
    """The hand-written derivative covariances equal central differences of k (a, b)."""
    rng = np.random.default_rng(0)
    h = 1e-5
    for _ in range(5):
        a, b = rng.normal(scale=0.08, size=(2, 3))
        blk = k_blocks(a, b, L, SP)
        I = np.eye(3)
        dk_db = np.array([(_k(a, b + h * I[j]) - _k(a, b - h * I[j])) / (2 * h) for j in range(3)])
        dk_da = np.array([(_k(a + h * I[i], b) - _k(a - h * I[i], b)) / (2 * h) for i in range(3)])
        d2 = np.array([[(_k(a + h * I[i], b + h * I[j]) - _k(a + h * I[i], b - h * I[j])
                         - _k(a - h * I[i], b + h * I[j]) + _k(a - h * I[i], b - h * I[j]))
                        / (4 * h * h) for j in range(3)] for i in range(3)])
        assert blk[0, 0] == pytest.approx(_k(a, b), rel=1e-14)
        np.testing.assert_allclose(blk[0, 1:], dk_db, rtol=1e-6, atol=1e-8)
        np.testing.assert_allclose(blk[1:, 0], dk_da, rtol=1e-6, atol=1e-8)
        np.testing.assert_allclose(blk[1:, 1:], d2, rtol=1e-4, atol=1e-4)


def test_obs_cov_matches_reference_and_is_symmetric() -> None:
    rng = np.random.default_rng(1)
    a = rng.normal(scale=0.1, size=(4, 3))
    b = rng.normal(scale=0.1, size=(3, 3))
    K = kernel.obs_cov(a, b, L, SP)
    assert K.shape == (16, 12)
    for s in range(4):
        for t in range(3):
            np.testing.assert_allclose(K[4 * s : 4 * s + 4, 4 * t : 4 * t + 4],
                                       k_blocks(a[s], b[t], L, SP), rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(kernel.obs_cov(b, a, L, SP), K.T, rtol=1e-12, atol=1e-14)
    Kaa = kernel.obs_cov(a, a, L, SP)
    assert np.all(np.linalg.eigvalsh(Kaa) > -1e-10)  # a covariance: positive semi-definite


def test_sq_exp_matches_reference() -> None:
    rng = np.random.default_rng(2)
    x = rng.normal(scale=0.1, size=(300, 3))
    xs = rng.normal(scale=0.1, size=(7, 3))
    ref = np.array([kstar(xm, xs, L, SP) for xm in x])
    np.testing.assert_allclose(kernel.sq_exp(x, xs, L, SP), ref[:, ::4], rtol=1e-12, atol=1e-15)
    # coincident points: the GEMM expansion must not exceed k(x, x) = sp^2
    assert np.max(kernel.sq_exp(xs, xs, L, SP)) <= SP * SP


def test_mean_gradient_expansion_equals_direct_sum() -> None:
    rng = np.random.default_rng(4)
    xs = rng.normal(scale=0.1, size=(9, 3))
    alpha = rng.normal(scale=50.0, size=36)  # alpha is large when G is ill-conditioned
    x = rng.normal(scale=0.1, size=(40, 3))
    C = kernel.mean_gradient_coefficients(xs, alpha, L)
    E = kernel.sq_exp(x, xs, L, SP)
    dpsi, grad = kernel.mean_gradient_from(x, E, C, L)
    ref_psi = np.array([kstar(xm, xs, L, SP) @ alpha for xm in x])
    ref_grad = np.array([dkstar(xm, xs, L, SP).T @ alpha for xm in x])
    np.testing.assert_allclose(dpsi, ref_psi, rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(grad, ref_grad, rtol=1e-10, atol=1e-9)


def test_obs_cov_fills_a_strided_block_in_place() -> None:
    rng = np.random.default_rng(5)
    a = rng.normal(scale=0.1, size=(40, 3))  # several row blocks
    b = rng.normal(scale=0.1, size=(30, 3))
    buf = np.zeros((200, 200), order="F")
    block = buf[10:170, 20:140]
    got = kernel.obs_cov(a, b, L, SP, out=block)
    assert got is block
    np.testing.assert_allclose(buf[10:170, 20:140], kernel.obs_cov(a, b, L, SP), rtol=1e-15)
    assert not buf[:10].any() and not buf[170:].any() and not buf[:, :20].any()
    with pytest.raises(ValueError):
        kernel.obs_cov(a, b, L, SP, out=np.zeros((4, 4)))


def test_obs_cov_upper_only_fills_the_upper_block_triangle() -> None:
    rng = np.random.default_rng(6)
    a = rng.normal(scale=0.1, size=(300, 3))  # several row blocks
    full = kernel.obs_cov(a, a, L, SP)
    part = np.full_like(full, np.nan)
    kernel.obs_cov(a, a, L, SP, out=part, upper_only=True)
    iu = np.triu_indices(1200)
    np.testing.assert_array_equal(part[iu], full[iu])  # everything the factorisation reads
    assert np.isnan(part).any()  # and some of the lower triangle was skipped


def _planar_order(n_points: int) -> np.ndarray:
    """Indices taking an interleaved (4 per point) axis to the planar order [f..., dx..., ...]."""
    return np.arange(4 * n_points).reshape(n_points, 4).T.ravel()


@pytest.mark.parametrize("a_planar, b_planar", [(False, True), (True, False), (True, True)])
def test_obs_cov_planar_layouts_permute_the_interleaved_matrix(a_planar, b_planar) -> None:
    rng = np.random.default_rng(7)
    a = rng.normal(scale=0.1, size=(45, 3))  # several row blocks
    b = rng.normal(scale=0.1, size=(13, 3))
    full = kernel.obs_cov(a, b, L, SP)
    rows = _planar_order(45) if a_planar else np.arange(180)
    cols = _planar_order(13) if b_planar else np.arange(52)
    got = kernel.obs_cov(a, b, L, SP, a_planar=a_planar, b_planar=b_planar)
    np.testing.assert_array_equal(got, full[np.ix_(rows, cols)])
    buf = np.zeros((300, 100), order="F")  # and into a strided block of a buffer
    kernel.obs_cov(a, b, L, SP, out=buf[5:185, 7:59], a_planar=a_planar, b_planar=b_planar)
    np.testing.assert_array_equal(buf[5:185, 7:59], got)


def test_obs_cov_planar_upper_only_fills_the_upper_triangle() -> None:
    rng = np.random.default_rng(8)
    a = rng.normal(scale=0.1, size=(70, 3))
    full = kernel.obs_cov(a, a, L, SP, a_planar=True, b_planar=True)
    part = np.full_like(full, np.nan)
    kernel.obs_cov(a, a, L, SP, out=part, upper_only=True, a_planar=True, b_planar=True)
    iu = np.triu_indices(280)
    np.testing.assert_array_equal(part[iu], full[iu])
    assert np.isnan(part).any()
    with pytest.raises(ValueError, match="same layout"):
        kernel.obs_cov(a, a, L, SP, upper_only=True, a_planar=True)


def test_contract_dk_moments_equals_the_direct_contraction() -> None:
    """The GEMM expansion against the dense derivative contraction, with large weights
    (G^-1 k* reaches ~1e4 when the noise is small) and points near and far from xs."""
    rng = np.random.default_rng(9)
    xs = rng.normal(scale=0.08, size=(17, 3))
    x = np.vstack([rng.normal(scale=0.1, size=(60, 3)), xs + 1e-4,
                   xs[:3] + rng.normal(scale=0.3, size=(3, 3))])
    M = x.shape[0]
    w = rng.normal(scale=1e4, size=(M, 68))
    E = np.array([kstar(xm, xs, L, SP) for xm in x])[:, ::4]
    P = np.stack([E * w.reshape(M, 17, 4)[:, :, c] for c in range(4)])
    got = kernel.contract_dk_moments(x, P, kernel.contraction_coefficients(xs), L)
    dense = np.array([dkstar(xm, xs, L, SP).T @ wm for xm, wm in zip(x, w)])
    scale = np.abs(dense).max()
    # the expansion's round-off: ~(|x|^2 / l^2) eps times the largest term, here < 1e-12
    np.testing.assert_allclose(got, dense, rtol=0, atol=1e-12 * scale)
