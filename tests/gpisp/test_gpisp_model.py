"""GPISP posterior: dense reference, finite differences, incremental updates, bad input, I/O."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg
from gpisp_dense_reference import gram, kstar, posterior

import uagrasp.gpisp._blas
import uagrasp.gpisp.model  # noqa: F401 - monkeypatched below as gpisp.model
from uagrasp import gpisp
from uagrasp.errors import InputError, UagraspError
from uagrasp.gpisp import GPISP, tangential

CENTRE = np.array([0.4, -0.65, 0.75])  # a world position like the experiment's table top


def sphere_contacts(rng: np.random.Generator, n: int, radius: float = 0.05,
                    centre: np.ndarray = CENTRE) -> tuple[np.ndarray, np.ndarray]:
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return centre + radius * d, d


def probe_points(rng: np.random.Generator, m: int, scale: float = 0.08) -> np.ndarray:
    return CENTRE + rng.normal(scale=scale, size=(m, 3))


HYPERS = [
    {},  # the defaults
    {"length_scale": 0.07, "signal_std": 0.6, "prior_mean": 0.8, "value_noise_std": 1e-3,
         "gradient_noise_std": 0.05},
]


def sphere_gp(rng: np.random.Generator, n: int) -> tuple[GPISP, np.ndarray, np.ndarray]:
    """A default GPISP on ``n`` sphere contacts, with the contacts (points, normals)."""
    pts, nrm = sphere_contacts(rng, n)
    gp = GPISP()
    gp.add(pts, nrm)
    return gp, pts, nrm


@pytest.mark.parametrize("hyper", HYPERS, ids=["defaults", "tight-noise"])
def test_posterior_matches_dense_reference(hyper: dict) -> None:
    rng = np.random.default_rng(10)
    pts, nrm = sphere_contacts(rng, 20)
    vnoise = rng.uniform(0.5, 2.0, 20) * (hyper.get("value_noise_std", 1e-2))
    gnoise = rng.uniform(0.5, 2.0, 20) * (hyper.get("gradient_noise_std", 1.5))
    gp = GPISP(**hyper)
    gp.add(pts, nrm, value_noise_std=vnoise, gradient_noise_std=gnoise)
    x = np.vstack([probe_points(rng, 25), pts[:3] + 1e-3, CENTRE + [0.5, 0.0, 0.0]])
    q = gp.query(x, clip_variance=False)
    mean, grad, var, vgrad = posterior(x, pts, nrm, gp.length_scale, gp.signal_std,
                                       gp.prior_mean, vnoise, gnoise)
    np.testing.assert_allclose(q.mean, mean, atol=1e-9)
    np.testing.assert_allclose(q.gradient, grad, atol=1e-7 * max(1.0, np.abs(grad).max()))
    np.testing.assert_allclose(q.variance, var, atol=1e-10)
    np.testing.assert_allclose(q.variance_gradient, vgrad,
                               atol=1e-7 * max(1.0, np.abs(vgrad).max()))


@pytest.mark.parametrize("hyper", HYPERS, ids=["defaults", "tight-noise"])
def test_gradients_match_central_differences(hyper: dict) -> None:
    rng = np.random.default_rng(11)
    pts, nrm = sphere_contacts(rng, 40)
    gp = GPISP(**hyper)
    gp.add(pts, nrm)
    x = np.vstack([probe_points(rng, 30), pts[:5] + rng.normal(scale=5e-3, size=(5, 3))])
    q = gp.query(x, clip_variance=False)
    h = 1e-6
    fd_mean = np.empty_like(q.gradient)
    fd_var = np.empty_like(q.gradient)
    for j in range(3):
        e = np.zeros(3)
        e[j] = h
        qp, qm = gp.query(x + e, clip_variance=False), gp.query(x - e, clip_variance=False)
        fd_mean[:, j] = (qp.mean - qm.mean) / (2 * h)
        fd_var[:, j] = (qp.variance - qm.variance) / (2 * h)
    np.testing.assert_allclose(q.gradient, fd_mean, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(q.variance_gradient, fd_var, rtol=1e-5, atol=1e-6)
    # the cheap query gives the same mean and gradient
    mg = gp.query_mean_gradient(x)
    np.testing.assert_allclose(mg.mean, q.mean, atol=1e-12)
    np.testing.assert_allclose(mg.gradient, q.gradient, atol=1e-10)


def test_sign_of_variance_gradient_points_away_from_contacts() -> None:
    """The lab's 2011 code had +2 (G^-1 k)^T dk: V must grow moving away from a lone contact."""
    gp = GPISP()
    gp.add(CENTRE[None], np.array([[0.0, 0.0, 1.0]]))
    x = CENTRE + np.array([[0.03, 0.0, 0.0], [0.0, -0.02, 0.01]])
    q = gp.query(x)
    outward = x - CENTRE
    assert np.all(np.einsum("ij,ij->i", q.variance_gradient, outward) > 0)


def test_incremental_adds_equal_a_refit() -> None:
    rng = np.random.default_rng(12)
    pts, nrm = sphere_contacts(rng, 130, radius=0.06)
    vn = rng.uniform(0.005, 0.02, 130)
    ref = GPISP()
    ref.add(pts, nrm, value_noise_std=vn)
    inc = GPISP()
    sizes = [1, 1, 3, 7, 60, 2, 56]  # single points, a batch above one block, buffer growth
    start = 0
    for k in sizes:
        inc.add(pts[start : start + k], nrm[start : start + k],
                value_noise_std=vn[start : start + k])
        start += k
    assert start == 130 and len(inc) == 130
    x = np.vstack([probe_points(rng, 50), pts[::10]])
    a, b = ref.query(x, clip_variance=False), inc.query(x, clip_variance=False)
    np.testing.assert_allclose(b.mean, a.mean, rtol=0, atol=1e-10)
    np.testing.assert_allclose(b.variance, a.variance, rtol=0, atol=1e-10)
    np.testing.assert_allclose(b.gradient, a.gradient, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(b.variance_gradient, a.variance_gradient, rtol=1e-9, atol=1e-9)
    np.testing.assert_array_equal(inc.observations.points, ref.observations.points)


def test_inverse_factor_is_accurate_where_variance_is_tiny() -> None:
    """Near contacts V ~ 1e-8: it must agree with a Cholesky solve to a few digits, relatively."""
    rng = np.random.default_rng(13)
    pts, nrm = sphere_contacts(rng, 60, radius=0.04)
    gp = GPISP(value_noise_std=1e-4, gradient_noise_std=0.01)
    gp.add(pts, nrm)
    l, sp = gp.length_scale, gp.signal_std
    G = gram(pts, l, sp) + np.diag(np.tile([1e-8, 1e-4, 1e-4, 1e-4], 60))
    cho = scipy.linalg.cho_factor(G, lower=True)
    x = pts[:10] + rng.normal(scale=1e-3, size=(10, 3))
    ks = np.array([kstar(xm, pts, l, sp) for xm in x])
    v_ref = sp * sp - np.einsum("ij,ij->i", ks, scipy.linalg.cho_solve(cho, ks.T).T)
    v = gp.query_variance(x, clip_variance=False)
    assert np.max(v_ref) < 1e-5
    np.testing.assert_allclose(v, v_ref, rtol=1e-3, atol=1e-12)


def test_prior_without_contacts() -> None:
    gp = GPISP(signal_std=0.5, prior_mean=2.0)
    x = probe_points(np.random.default_rng(0), 7)
    q = gp.query(x)
    np.testing.assert_array_equal(q.mean, 2.0)
    np.testing.assert_array_equal(q.gradient, 0.0)
    np.testing.assert_array_equal(q.variance, 0.25)
    np.testing.assert_array_equal(q.variance_gradient, 0.0)
    assert gp.max_variance == 0.25
    np.testing.assert_array_equal(gp.query_mean(x), 2.0)
    np.testing.assert_array_equal(gp.query_mean_gradient(x).gradient, 0.0)
    assert gp.query(np.zeros((0, 3))).mean.shape == (0,)


def test_variance_bounds_contacts_and_far_field() -> None:
    rng = np.random.default_rng(14)
    pts, nrm = sphere_contacts(rng, 80, radius=0.05)
    # Tight noise and near-duplicates: the hardest case for round-off in V = sp^2 - |L^-1 k|^2.
    pts = np.vstack([pts, pts[:10] + 1e-7])
    nrm = np.vstack([nrm, nrm[:10]])
    gp = GPISP(value_noise_std=1e-4, gradient_noise_std=0.01)
    gp.add(pts, nrm)
    near = pts + rng.normal(scale=1e-3, size=pts.shape)
    x = np.vstack([pts, near, probe_points(rng, 200, 0.2)])
    raw = gp.query(x, clip_variance=False).variance
    assert raw.min() >= -1e-10, "negative variance beyond round-off"
    v = gp.query(x).variance
    assert np.all((v >= 0.0) & (v <= gp.max_variance))
    assert np.max(gp.query_variance(pts)) < 1e-6  # small at contacts (noise 1e-4: V <= 1e-8)
    far = gp.query_variance(CENTRE + np.array([[1.0, 0, 0], [0, -1.0, 0.5]]))
    np.testing.assert_allclose(far, gp.max_variance, rtol=1e-10)


def test_small_noise_interpolates_contacts() -> None:
    rng = np.random.default_rng(15)
    pts, nrm = sphere_contacts(rng, 30, radius=0.05)
    gp = GPISP(value_noise_std=1e-5, gradient_noise_std=1e-4)
    gp.add(pts, nrm)
    mg = gp.query_mean_gradient(pts)
    assert np.max(np.abs(mg.mean)) < 1e-4
    np.testing.assert_allclose(mg.gradient, nrm, atol=1e-3)
    assert gp.query_mean(CENTRE[None])[0] < 0.0  # the inside reads inside


def test_duplicate_contacts_with_zero_noise_do_not_break() -> None:
    p = CENTRE[None] + np.zeros((3, 3))
    n = np.tile([[0.0, 0.0, 1.0]], (3, 1))
    gp = GPISP()
    gp.add(p, n, value_noise_std=0.0, gradient_noise_std=0.0)  # the noise floor applies
    gp.add(p[:1], n[:1], value_noise_std=0.0, gradient_noise_std=0.0)
    q = gp.query(np.vstack([p[:1], p[:1] + 0.01]), clip_variance=False)
    assert np.all(np.isfinite(q.mean)) and np.all(np.isfinite(q.variance_gradient))
    assert abs(q.mean[0]) < 1e-6
    assert q.variance.min() >= -1e-10
    assert len(gp) == 4


def test_less_precise_sensor_leaves_more_variance() -> None:
    a = np.array([[0.0, 0.0, 0.0], [0.3, 0.0, 0.0]]) + CENTRE
    n = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, 1.0]])
    gp = GPISP()
    gp.add(a, n, value_noise_std=np.array([1e-3, 5e-2]))
    v = gp.query_variance(a)
    assert v[1] > 100 * v[0]
    assert gp.observations.value_noise_std.tolist() == [1e-3, 5e-2]
    assert gp.observations.gradient_noise_std.tolist() == [gp.gradient_noise_std] * 2


def test_normals_are_normalised() -> None:
    rng = np.random.default_rng(16)
    pts, nrm = sphere_contacts(rng, 10)
    a, b = GPISP(), GPISP()
    a.add(pts, nrm)
    b.add(pts, nrm * rng.uniform(0.1, 10.0, (10, 1)))
    x = probe_points(rng, 5)
    np.testing.assert_allclose(b.query(x).mean, a.query(x).mean, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(b.observations.normals, axis=1), 1.0)


GOOD = np.array([[0.0, 0.0, 0.0]])
UP = np.array([[0.0, 0.0, 1.0]])


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"points": np.array([[np.nan, 0, 0]]), "normals": UP}, "points"),
        ({"points": np.array([[np.inf, 0, 0]]), "normals": UP}, "points"),
        ({"points": GOOD, "normals": np.zeros((1, 3))}, "normals"),
        ({"points": GOOD, "normals": np.array([[0, np.nan, 1.0]])}, "normals"),
        ({"points": GOOD, "normals": np.array([[1e-14, 0, 0]])}, "normals"),
        ({"points": np.zeros((2, 3)), "normals": np.tile(UP, (3, 1))}, "normals"),
        ({"points": np.zeros((2, 2)), "normals": np.zeros((2, 2)) + 1}, "points"),
        ({"points": np.zeros(3), "normals": UP[0]}, "points"),
        ({"points": GOOD, "normals": UP, "value_noise_std": -1e-3}, "value_noise_std"),
        ({"points": GOOD, "normals": UP, "gradient_noise_std": -0.1}, "gradient_noise_std"),
        ({"points": GOOD, "normals": UP, "gradient_noise_std": np.nan}, "gradient_noise_std"),
        ({"points": np.zeros((2, 3)), "normals": np.tile(UP, (2, 1)),
              "value_noise_std": np.array([1e-3, 1e-3, 1e-3])}, "value_noise_std"),
        ({"points": [["a", "b", "c"]], "normals": UP}, "points"),
    ],
)
def test_bad_input_raises_named_input_error(kwargs: dict, match: str) -> None:
    gp = GPISP()
    with pytest.raises(InputError, match=match):
        gp.add(**kwargs)
    assert len(gp) == 0  # nothing half-added


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"length_scale": 0.0}, "length_scale"),
        ({"length_scale": -0.1}, "length_scale"),
        ({"signal_std": float("nan")}, "signal_std"),
        ({"prior_mean": float("inf")}, "prior_mean"),
        ({"value_noise_std": -1.0}, "value_noise_std"),
        ({"gradient_noise_std": [0.1, 0.2]}, "gradient_noise_std"),
    ],
)
def test_bad_hyperparameters(kwargs: dict, match: str) -> None:
    with pytest.raises(InputError, match=match):
        GPISP(**kwargs)


def test_bad_query_points() -> None:
    gp = GPISP()
    gp.add(GOOD, UP)
    for bad in (np.array([[np.nan, 0, 0]]), np.zeros((3, 2)), np.zeros(3)):
        with pytest.raises(InputError, match="points"):
            gp.query(bad)
        with pytest.raises(InputError, match="points"):
            gp.query_mean_gradient(bad)
    assert issubclass(InputError, UagraspError) and issubclass(InputError, ValueError)


def test_query_variants_and_chunking_agree(monkeypatch: pytest.MonkeyPatch) -> None:
    rng = np.random.default_rng(17)
    gp, pts, _ = sphere_gp(rng, 50)
    x = probe_points(rng, 700)
    q = gp.query(x)
    np.testing.assert_allclose(gp.query_mean(x), q.mean, atol=1e-12)
    np.testing.assert_allclose(gp.query_variance(x), q.variance, atol=1e-14)
    monkeypatch.setattr(gpisp.model, "_QUERY_CHUNK_BYTES", 8 * 4 * 50 * 100)  # ~100 points
    assert len(gp._chunks(len(x))) > 1
    qc = gp.query(x)
    # The chunked and the whole query compute the same sums in other BLAS blockings (and, on
    # another CPU, other kernels), so they agree to rounding, not bit for bit. Each entry is a
    # sum over the 4N = 200 rows of k*, and V = sigma_p^2 - |L^-1 k*|^2 and grad V are
    # differences of terms as large as the field itself: rounding is about 4N eps max|field|.
    # The factor 100 covers the triangular solves' growth; a real bug is orders larger.
    eps = np.finfo(float).eps
    for name in ("mean", "gradient", "variance", "variance_gradient"):
        whole, chunked = getattr(q, name), getattr(qc, name)
        atol = 100 * 4 * len(pts) * eps * np.abs(whole).max()
        np.testing.assert_allclose(chunked, whole, rtol=0, atol=atol, err_msg=name)
    np.testing.assert_allclose(gp.query_mean(x), q.mean, atol=1e-12)


def test_copy_free_blas_path_equals_fallback(monkeypatch: pytest.MonkeyPatch) -> None:
    rng = np.random.default_rng(18)
    pts, nrm = sphere_contacts(rng, 30)
    x = probe_points(rng, 20)
    fast = GPISP()
    fast.add(pts[:20], nrm[:20])
    fast.add(pts[20:], nrm[20:])
    qf = fast.query(x)
    monkeypatch.setattr(gpisp._blas, "_use_fast", False)
    slow = GPISP()
    slow.add(pts[:20], nrm[:20])
    slow.add(pts[20:], nrm[20:])
    qs = slow.query(x)
    np.testing.assert_allclose(qs.mean, qf.mean, atol=1e-12)
    np.testing.assert_allclose(qs.variance, qf.variance, atol=1e-12)
    np.testing.assert_allclose(qs.variance_gradient, qf.variance_gradient, atol=1e-9)


def test_trmm_on_buffer_blocks() -> None:
    rng = np.random.default_rng(19)
    buf = np.zeros((50, 50), order="F")
    A = np.tril(rng.normal(size=(30, 30)))
    buf[:30, :30] = A
    buf[:30, 30:] = 1e300  # the strictly upper part and beyond must never be read
    for right in (False, True):
        for trans in (False, True):
            B = rng.normal(size=(5, 30) if right else (30, 5))
            out = np.asfortranarray(B.copy())
            gpisp._blas.trmm_lower(buf[:30, :30], out, transpose=trans, right=right)
            op = A.T if trans else A
            np.testing.assert_allclose(out, B @ op if right else op @ B, atol=1e-12)
    with pytest.raises(ValueError):
        gpisp._blas.trmm_lower(buf[:30, :30], np.zeros((29, 2), order="F"), transpose=False)
    with pytest.raises(TypeError):
        gpisp._blas.trmm_lower(buf[:30, :30], np.zeros((30, 2)), transpose=False)  # C order


def test_save_load_roundtrip(tmp_path) -> None:
    rng = np.random.default_rng(20)
    pts, nrm = sphere_contacts(rng, 25)
    gp = GPISP(length_scale=0.08, signal_std=0.9, prior_mean=1.1)
    gp.add(pts[:20], nrm[:20])
    gp.add(pts[20:], nrm[20:], value_noise_std=0.03, gradient_noise_std=np.linspace(1, 2, 5))
    path = tmp_path / "belief.npz"
    gp.save(path)
    back = GPISP.load(path)
    assert repr(back) == repr(gp)
    ob, oa = back.observations, gp.observations
    for name in ("points", "normals", "value_noise_std", "gradient_noise_std"):
        np.testing.assert_array_equal(getattr(ob, name), getattr(oa, name))
    x = probe_points(rng, 10)
    np.testing.assert_allclose(back.query(x).variance, gp.query(x).variance, atol=1e-10)
    np.testing.assert_allclose(back.query(x).mean, gp.query(x).mean, atol=1e-10)
    empty = tmp_path / "empty.npz"
    GPISP().save(empty)
    assert len(GPISP.load(empty)) == 0


def test_load_rejects_bad_files(tmp_path) -> None:
    with pytest.raises(InputError, match="missing.npz"):
        GPISP.load(tmp_path / "missing.npz")
    other = tmp_path / "other.npz"
    np.savez(other, x=np.zeros(3))
    with pytest.raises(InputError, match="not a GPISP file"):
        GPISP.load(other)
    pickled = tmp_path / "pickled.npz"
    np.savez(pickled, format_version=np.array(1), hyper=np.array([{"a": 1}], dtype=object),
             points=np.zeros((0, 3)), normals=np.zeros((0, 3)), value_noise_std=np.zeros(0),
             gradient_noise_std=np.zeros(0))
    with pytest.raises(InputError):
        GPISP.load(pickled)  # object arrays would need pickle: refused
    text = tmp_path / "text.npz"
    text.write_text("not a zip")
    with pytest.raises(InputError):
        GPISP.load(text)


def test_copy_is_independent() -> None:
    rng = np.random.default_rng(21)
    pts, nrm = sphere_contacts(rng, 12)
    gp = GPISP()
    gp.add(pts[:6], nrm[:6])
    twin = gp.copy()
    twin.add(pts[6:], nrm[6:])
    assert len(gp) == 6 and len(twin) == 12
    x = probe_points(rng, 5)
    ref = GPISP()
    ref.add(pts[:6], nrm[:6])
    np.testing.assert_allclose(gp.query(x).variance, ref.query(x).variance, atol=1e-14)


def test_observations_are_copies_in_order() -> None:
    gp = GPISP()
    gp.add(GOOD, UP)
    gp.add(GOOD + 0.1, -UP * 3)
    obs = gp.observations
    np.testing.assert_array_equal(obs.points, [[0, 0, 0], [0.1, 0.1, 0.1]])
    np.testing.assert_array_equal(obs.normals, [[0, 0, 1], [0, 0, -1]])
    obs.points[0] = 5.0
    assert gp.observations.points[0, 0] == 0.0
    assert "2 contacts" in repr(gp) and gp.n_contacts == 2


def test_tangential_projection() -> None:
    rng = np.random.default_rng(22)
    v = rng.normal(size=(50, 3))
    n = rng.normal(size=(50, 3)) * rng.uniform(0.1, 10, (50, 1))
    vt = tangential(v, n)
    np.testing.assert_allclose(np.einsum("ij,ij->i", vt, n), 0.0, atol=1e-12)
    ref = v - (np.einsum("ij,ij->i", n, v) / np.einsum("ij,ij->i", n, n))[:, None] * n
    np.testing.assert_allclose(vt, ref, atol=1e-14)
    np.testing.assert_allclose(tangential(vt, n), vt, atol=1e-14)  # idempotent
    n[3] = 0.0
    np.testing.assert_array_equal(tangential(v, n)[3], v[3])  # no surface direction: unchanged
    np.testing.assert_allclose(tangential(v[0], n[0]), vt[0])
    with pytest.raises(InputError):
        tangential(v, n[:3])
    with pytest.raises(InputError):
        tangential(v[:, :2], n[:, :2])


def test_tangential_variance_gradient_on_a_belief() -> None:
    rng = np.random.default_rng(23)
    gp, pts, nrm = sphere_gp(rng, 15)
    q = gp.query(pts + 0.01 * nrm)
    vt = tangential(q.variance_gradient, q.gradient)
    np.testing.assert_allclose(np.einsum("ij,ij->i", vt, q.gradient), 0.0,
                               atol=1e-12 * np.abs(q.variance_gradient).max())


def test_public_names() -> None:
    for name in ("GPISP", "Query", "MeanGradient", "Observations", "tangential",
                 "zero_level_mesh", "approximation_error", "surface_variance", "iou", "chamfer",
                 "ShapeMetrics", "evaluate"):
        assert name in gpisp.__all__ and hasattr(gpisp, name)


def test_failed_factorisation_raises_and_leaves_the_model_intact(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    from uagrasp.errors import SolverError

    rng = np.random.default_rng(24)
    pts, nrm = sphere_contacts(rng, 40)
    gp = GPISP()
    gp.add(pts[:30], nrm[:30])
    x = probe_points(rng, 8)
    before = gp.query(x)
    monkeypatch.setattr(gpisp.model, "NOISE_FLOOR_REL", 0.0)
    dup = np.repeat(pts[30:31], 3, axis=0)
    with pytest.raises(SolverError, match="positive definite"):
        gp.add(dup, np.repeat(nrm[30:31], 3, axis=0), value_noise_std=0.0, gradient_noise_std=0.0)
    assert len(gp) == 30
    after = gp.query(x)
    np.testing.assert_array_equal(after.mean, before.mean)
    np.testing.assert_array_equal(after.variance, before.variance)
    gp.add(pts[30:], nrm[30:])  # and it keeps working
    ref = GPISP()
    ref.add(pts, nrm)
    np.testing.assert_allclose(gp.query(x).mean, ref.query(x).mean, atol=1e-10)


def test_empty_query_batches() -> None:
    gp = GPISP()
    gp.add(GOOD, UP)
    q = gp.query(np.zeros((0, 3)))
    assert q.mean.shape == (0,) and q.variance_gradient.shape == (0, 3)
    assert gp.query_mean_gradient(np.zeros((0, 3))).gradient.shape == (0, 3)
    assert gp.query_mean(np.zeros((0, 3))).shape == (0,)
    gp.add(np.zeros((0, 3)), np.zeros((0, 3)))  # adding nothing is a no-op
    assert len(gp) == 1


@pytest.mark.parametrize("sizes", [[60], [5, 3, 40, 1, 20], [1] * 12 + [30]],
                         ids=["one planar batch", "mixed runs", "singles then a batch"])
def test_observation_layouts_give_the_same_posterior(sizes: list[int]) -> None:
    """Batches of PLANAR_MIN_BATCH or more are stored planar, smaller ones interleaved: the
    posterior must not depend on it (against the dense reference, near contacts too)."""
    rng = np.random.default_rng(25)
    n = sum(sizes)
    pts, nrm = sphere_contacts(rng, n)
    gp = GPISP(value_noise_std=1e-3, gradient_noise_std=0.05)
    start = 0
    for k in sizes:
        gp.add(pts[start : start + k], nrm[start : start + k])
        start += k
    planar = [run[2] for run in gp._runs]
    assert any(planar) == any(k >= gpisp.model.PLANAR_MIN_BATCH for k in sizes)
    x = np.vstack([probe_points(rng, 40), pts[::7] + 1e-3 * rng.normal(size=(len(pts[::7]), 3))])
    q = gp.query(x, clip_variance=False)
    mean, grad, var, vgrad = posterior(x, pts, nrm, gp.length_scale, gp.signal_std,
                                       gp.prior_mean, 1e-3, 0.05)
    np.testing.assert_allclose(q.mean, mean, atol=1e-9)
    np.testing.assert_allclose(q.variance, var, atol=1e-10)
    np.testing.assert_allclose(q.gradient, grad, atol=1e-7 * np.abs(grad).max())
    np.testing.assert_allclose(q.variance_gradient, vgrad, atol=1e-7 * np.abs(vgrad).max())
    np.testing.assert_allclose(gp.query_variance(x, clip_variance=False), q.variance, atol=1e-14)
    mg = gp.query_mean_gradient(x)
    np.testing.assert_allclose(mg.mean, q.mean, atol=1e-12)
    np.testing.assert_allclose(mg.gradient, q.gradient, atol=1e-9 * np.abs(grad).max())


def test_query_reuses_its_work_space_and_copies_do_not_share_it(kernel_path) -> None:
    kernel_path("numpy")  # the BLAS path's work space (small compiled queries need none)
    rng = np.random.default_rng(26)
    gp, pts, nrm = sphere_gp(rng, 30)
    x = probe_points(rng, 50)
    first = gp.query(x)
    assert len(gp._scratch) == 1
    again = gp.query(x)  # same buffer, same answer
    np.testing.assert_array_equal(again.variance_gradient, first.variance_gradient)
    twin = gp.copy()
    assert twin._scratch == [] and len(gp._scratch) == 1
    gp.add(pts[:3] + 0.01, nrm[:3])  # more contacts: the buffer grows
    bigger = gp.query(x)
    ref = GPISP()
    ref.add(np.vstack([pts, pts[:3] + 0.01]), np.vstack([nrm, nrm[:3]]))
    np.testing.assert_allclose(bigger.variance, ref.query(x).variance, atol=1e-12)
    np.testing.assert_array_equal(twin.query(x).variance, first.variance)


@pytest.fixture
def kernel_path():
    """uagrasp.kernels.set_kernels, restored after the test."""
    from uagrasp import kernels

    previous = kernels.kernels()
    yield kernels.set_kernels
    kernels.set_kernels(previous)


@pytest.mark.parametrize("hyper", HYPERS, ids=["defaults", "tight-noise"])
def test_mean_hessian_matches_central_differences_on_both_paths(hyper: dict, kernel_path,
                                                                monkeypatch) -> None:
    """query_mean_hessian: the analytic Hessian against central differences of grad psi, its
    mean and gradient equal to query_mean_gradient's, the compiled path equal to the numpy
    reference (1e-10 relative), whole and in chunks."""
    from uagrasp import kernels

    rng = np.random.default_rng(19)
    pts, nrm = sphere_contacts(rng, 40)
    gp = GPISP(**hyper)
    gp.add(pts, nrm)
    x = np.vstack([probe_points(rng, 150), pts[:5] + rng.normal(scale=5e-3, size=(5, 3))])
    out = {}
    for path in ("numpy", "compiled") if kernels.HAVE_NUMBA else ("numpy",):
        kernel_path(path)
        out[path] = r = gp.query_mean_hessian(x)
        mg = gp.query_mean_gradient(x)
        np.testing.assert_allclose(r.mean, mg.mean, rtol=0, atol=1e-12)
        np.testing.assert_allclose(r.gradient, mg.gradient, rtol=0, atol=1e-10)
        h = 1e-6
        fd = np.empty_like(r.hessian)
        for j in range(3):
            e = np.zeros(3)
            e[j] = h
            fd[:, j] = (gp.query_mean_gradient(x + e).gradient
                        - gp.query_mean_gradient(x - e).gradient) / (2 * h)
        scale = np.abs(r.hessian).max()
        np.testing.assert_allclose(r.hessian, fd, rtol=0, atol=1e-6 * scale)
        np.testing.assert_array_equal(r.hessian, np.swapaxes(r.hessian, 1, 2))
        monkeypatch.setattr(gpisp.model, "_QUERY_CHUNK_BYTES", 8 * 4 * 40 * 64)  # 64 points
        assert len(gp._chunks(len(x))) > 1
        chunked = gp.query_mean_hessian(x)
        monkeypatch.undo()
        np.testing.assert_allclose(chunked.hessian, r.hessian, rtol=0, atol=1e-12 * scale)
    if "compiled" in out:
        for name in ("mean", "gradient", "hessian"):
            ref, got = getattr(out["numpy"], name), getattr(out["compiled"], name)
            np.testing.assert_allclose(got, ref, rtol=0, atol=1e-10 * np.abs(ref).max(),
                                       err_msg=name)
    empty = GPISP().query_mean_hessian(x)
    assert np.all(empty.mean == 1.0) and not empty.hessian.any()


def test_compiled_small_posterior_equals_numpy_on_mixed_layouts(kernel_path) -> None:
    """A query of a few points (the planner's variance reads) takes the compiled posterior:
    it equals the numpy/BLAS path with interleaved and planar runs of contacts alike."""
    from uagrasp import kernels

    if not kernels.HAVE_NUMBA:
        pytest.skip("numba is not installed")
    rng = np.random.default_rng(23)
    gp = GPISP()
    for n in (20, 3, 17):  # planar, interleaved, planar runs (PLANAR_MIN_BATCH = 16)
        pts, nrm = sphere_contacts(rng, n)
        gp.add(pts, nrm)
    assert len(gp._runs) == 3 and {r[2] for r in gp._runs} == {True, False}
    x = np.vstack([probe_points(rng, 12), gp.observations.points[:3] + 1e-4])
    assert len(x) * 16 * gp.n_contacts ** 2 <= gpisp.model.COMPILED_QUERY_WORK
    out = {}
    for path in ("numpy", "compiled"):
        kernel_path(path)
        out[path] = gp.query(x, clip_variance=False)
    for name in ("mean", "gradient", "variance", "variance_gradient"):
        ref, got = getattr(out["numpy"], name), getattr(out["compiled"], name)
        # V = sp^2 - |L^-1 k*|^2: rounding is relative to sp^2, not to V (1e-8 near contacts)
        scale = max(1.0, np.abs(ref).max())
        np.testing.assert_allclose(got, ref, rtol=0, atol=1e-12 * scale, err_msg=name)
    assert out["numpy"].variance.min() < 1e-3  # some points near contacts
