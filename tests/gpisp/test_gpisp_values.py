"""GPISP.add_values (value-only observations f(p) = v): a dense reference GP with true
value-only observations, finite differences, the behaviour of a free-space reading,
Observations/copy/save/load/extend, and bad input.

A value-only row is stored as a contact with a zero normal whose gradient observation, 0 with
noise VALUE_ONLY_GRADIENT_NOISE_REL = 1e3 prior gradient stds (sp / l), carries 1e-6 of a prior
gradient's information. Its pull on the field is then ~1e-6 x (the field's scale): the
posterior mean, gradient, V and grad V differ from the true value-only GP by ~1e-6 of each
field's max (measured here: <= 1.1e-6, and shrinking as REL^-2, see
test_the_gap_to_the_true_reference_shrinks_as_the_dummy_gradient_weakens). Relative to a
single entry the gap can be larger where the field crosses 0 (4.6e-5 at psi = 0.005), so the
reference tolerance is rtol 1e-5 plus atol 1e-5 x the field's max: a factor ~10 over the
dummy's effect, and orders below any real error (a wrong residual, a dropped observation or
a wrong noise moves the fields by >= 1e-3 of their scale).
"""

from __future__ import annotations

import numpy as np
import pytest
from gpisp_dense_reference import dkstar, gram, kstar

import uagrasp.gpisp.model  # noqa: F401 - gpisp.model below
from uagrasp import gpisp, kernels
from uagrasp.errors import InputError
from uagrasp.gpisp import GPISP, Observations

CENTRE = np.array([0.4, -0.65, 0.75])
RADIUS = 0.05


def sphere(rng: np.random.Generator, n: int, radius: float = RADIUS,
           upper: bool = False) -> tuple[np.ndarray, np.ndarray]:
    d = rng.normal(size=(n, 3))
    if upper:
        d[:, 2] = np.abs(d[:, 2]) + 0.3
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return CENTRE + radius * d, d


def free_points(rng: np.random.Generator, k: int) -> tuple[np.ndarray, np.ndarray]:
    """k points 1.4-2.4 radii from the centre (free space) and their distance to the sphere."""
    d = rng.normal(size=(k, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    r = rng.uniform(1.4, 2.4, k) * RADIUS
    return CENTRE + r[:, None] * d, r - RADIUS


def dense_value_posterior(x, cpts, cnrm, cvn, cgn, fpts, fvals, fvn, l, sp, mu0):
    """Mean, grad mean, V, grad V at x (M, 3) of the GP conditioned on contacts (f = 0 and
    grad f = n at cpts) and TRUE value-only observations f = fvals at fpts: the joint Gram
    matrix of the 4 nc contact observations and the nf free values, by dense solves."""
    nc, nf = len(cpts), len(fpts)
    pts = np.vstack([cpts, fpts])
    keep = np.concatenate([np.arange(4 * nc), 4 * nc + 4 * np.arange(nf)])  # drop free grads
    noise = np.concatenate([
        np.column_stack([np.broadcast_to(cvn, nc) ** 2]
                        + [np.broadcast_to(cgn, nc) ** 2] * 3).ravel(),
        np.broadcast_to(fvn, nf) ** 2,
    ])
    G = gram(pts, l, sp)[np.ix_(keep, keep)] + np.diag(noise)
    assert G.shape == (4 * nc + nf,) * 2
    resid = np.concatenate([np.column_stack([np.full(nc, -mu0), cnrm]).ravel(),
                            np.broadcast_to(fvals, nf) - mu0])
    alpha = np.linalg.solve(G, resid)
    out = []
    for xm in x:
        k = kstar(xm, pts, l, sp)[keep]
        dk = dkstar(xm, pts, l, sp)[keep]
        w = np.linalg.solve(G, k)
        out.append((mu0 + k @ alpha, dk.T @ alpha, sp * sp - k @ w, -2.0 * dk.T @ w))
    return tuple(np.array(v) for v in zip(*out))


@pytest.fixture
def kernel_path():
    previous = kernels.kernels()
    yield kernels.set_kernels
    kernels.set_kernels(previous)


def close(got, ref, name, scale=1e-5):
    """rtol 1e-5 with atol ``scale`` x the field's max (see the module docstring)."""
    np.testing.assert_allclose(got, ref, rtol=1e-5, atol=scale * np.abs(ref).max(),
                               err_msg=name)


# Orders of adds: ("c", a, b) adds contacts a:b, ("v", a, b) free points a:b.
LAYOUTS = {
    "contacts then values": [("c", 0, 12), ("v", 0, 5)],
    "values, contacts, values": [("v", 0, 2), ("c", 0, 12), ("v", 2, 5)],
    "values between contacts": [("c", 0, 6), ("v", 0, 5), ("c", 6, 12)],
    "planar batch of values": [("c", 0, 12), ("v", 0, 20)],
    "values only, planar": [("v", 0, 20)],
}


@pytest.mark.parametrize("path", ["numpy", "compiled"])
@pytest.mark.parametrize("layout", list(LAYOUTS), ids=list(LAYOUTS))
def test_value_only_posterior_matches_dense_reference(layout: str, path: str,
                                                       kernel_path) -> None:
    if path == "compiled" and not kernels.HAVE_NUMBA:
        pytest.skip("numba is not installed")
    kernel_path(path)
    rng = np.random.default_rng(100)
    cpts, cnrm = sphere(rng, 12)
    cvn = rng.uniform(0.5, 2.0, 12) * 1e-2
    cgn = rng.uniform(0.5, 2.0, 12) * 1.5
    fpts, fvals = free_points(rng, 20)
    fvn = rng.uniform(0.5, 2.0, 20) * 5e-3
    gp = GPISP(length_scale=0.08, signal_std=0.9, prior_mean=1.1)
    used_c, used_v = 0, 0
    for kind, a, b in LAYOUTS[layout]:
        if kind == "c":
            gp.add(cpts[a:b], cnrm[a:b], value_noise_std=cvn[a:b], gradient_noise_std=cgn[a:b])
            used_c = max(used_c, b)
        else:
            gp.add_values(fpts[a:b], fvals[a:b], value_noise_std=fvn[a:b])
            used_v = max(used_v, b)
    if "planar" in layout:
        assert any(run[2] for run in gp._runs)  # the planar storage path is exercised
    x = np.vstack([CENTRE + rng.normal(scale=0.07, size=(25, 3)),
                   cpts[:3] + 1e-3, fpts[:3] + 1e-3, CENTRE + [0.5, 0.0, 0.0]])
    mean, grad, var, vgrad = dense_value_posterior(
        x, cpts[:used_c], cnrm[:used_c], cvn[:used_c], cgn[:used_c], fpts[:used_v],
        fvals[:used_v], fvn[:used_v], gp.length_scale, gp.signal_std, gp.prior_mean)
    q = gp.query(x, clip_variance=False)
    close(q.mean, mean, "mean")
    close(q.gradient, grad, "gradient")
    close(q.variance, var, "variance")
    close(q.variance_gradient, vgrad, "variance_gradient")
    close(gp.query_mean(x), mean, "query_mean")
    close(gp.query_variance(x, clip_variance=False), var, "query_variance")
    mg = gp.query_mean_gradient(x)
    close(mg.mean, mean, "query_mean_gradient.mean")
    close(mg.gradient, grad, "query_mean_gradient.gradient")
    # the grid read uses the same coefficients: equal to point reads to round-off
    axes = [CENTRE[d] + np.linspace(-0.1, 0.1, 5) for d in range(3)]
    nodes = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    np.testing.assert_allclose(gp.query_mean_grid(*axes).ravel(), gp.query_mean(nodes),
                               rtol=0, atol=1e-12)


def test_the_gap_to_the_true_reference_shrinks_as_the_dummy_gradient_weakens(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """The ~1e-6 gap is the dummy gradient's information (REL^-2): at REL = 1e4 it is 100x
    smaller, within 1e-7 of each field's max (round-off in the dense solves is ~1e-10)."""
    rng = np.random.default_rng(110)
    cpts, cnrm = sphere(rng, 8)
    fpts, fvals = free_points(rng, 18)
    x = CENTRE + rng.normal(scale=0.07, size=(20, 3))
    ref = dense_value_posterior(x, cpts, cnrm, 1e-2, 1.5, fpts, fvals, 1e-2, 0.1, 1.0, 1.0)
    gaps = []
    for rel in (1e3, 1e4):
        monkeypatch.setattr(gpisp.model, "VALUE_ONLY_GRADIENT_NOISE_REL", rel)
        gp = GPISP()
        gp.add(cpts, cnrm)
        gp.add_values(fpts, fvals)
        q = gp.query(x, clip_variance=False)
        got = (q.mean, q.gradient, q.variance, q.variance_gradient)
        gaps.append(max(np.abs(g - r).max() / np.abs(r).max() for g, r in zip(got, ref)))
    assert gaps[1] < 1e-7
    assert 30 < gaps[0] / gaps[1] < 300


def test_the_gap_to_the_reference_is_the_dummy_gradient_alone() -> None:
    """Guard on the tolerance argument: the contact-style dense reference (free points with a
    real gradient observation 0 at the model's noise) equals the model to round-off, so the
    gap to the true value-only reference is the dummy gradient's information, nothing else.
    (gpisp_dense_reference.posterior observes f = 0 everywhere: free values 0 here.)"""
    from gpisp_dense_reference import posterior

    rng = np.random.default_rng(101)
    cpts, cnrm = sphere(rng, 10)
    fpts, _ = free_points(rng, 6)
    gp = GPISP()
    gp.add(cpts, cnrm)
    gp.add_values(fpts, 0.0)
    gn_free = gpisp.model.VALUE_ONLY_GRADIENT_NOISE_REL * gp.signal_std / gp.length_scale
    x = CENTRE + rng.normal(scale=0.07, size=(20, 3))
    q = gp.query(x, clip_variance=False)
    mean, grad, var, vgrad = posterior(
        x, np.vstack([cpts, fpts]), np.vstack([cnrm, np.zeros((6, 3))]), gp.length_scale,
        gp.signal_std, gp.prior_mean, gp.value_noise_std,
        np.concatenate([np.full(10, gp.gradient_noise_std), np.full(6, gn_free)]))
    np.testing.assert_allclose(q.mean, mean, rtol=0, atol=1e-10)
    np.testing.assert_allclose(q.gradient, grad, rtol=0, atol=1e-9 * np.abs(grad).max())
    np.testing.assert_allclose(q.variance, var, rtol=0, atol=1e-11)
    np.testing.assert_allclose(q.variance_gradient, vgrad, rtol=0,
                               atol=1e-9 * np.abs(vgrad).max())


@pytest.mark.parametrize("hyper", [{}, {"length_scale": 0.07, "value_noise_std": 1e-3,
                                        "gradient_noise_std": 0.05}],
                         ids=["defaults", "tight-noise"])
def test_derivatives_match_central_differences_with_value_observations(hyper: dict) -> None:
    """grad psi (both reads), the Hessian and grad V against central differences, h = 1e-5.

    The SE kernel's derivatives grow by ~1/l per order, so the truncation error h^2/6 |f^(3)|
    is ~h^2 / (6 l^2) ~ 3e-9 of each field's max (l >= 0.07 m; measured <= 1.7e-8), and the
    round-off eps |f| / h ~ 1e-11 of it. Tolerance 1e-7 of the field's max: a factor 6 over
    the measured error, while a wrong term (a sign, a missing 1/l^2, a value row's gradient
    read as a contact's) is O(1) relative.
    """
    rng = np.random.default_rng(102)
    cpts, cnrm = sphere(rng, 25)
    gp = GPISP(**hyper)
    gp.add(cpts, cnrm)
    fpts, fvals = free_points(rng, 20)
    gp.add_values(fpts[:3], fvals[:3])  # interleaved
    gp.add_values(fpts[3:], fvals[3:], value_noise_std=2e-3)  # planar
    x = np.vstack([CENTRE + rng.normal(scale=0.07, size=(25, 3)),
                   fpts[:6] + rng.normal(scale=5e-3, size=(6, 3)),
                   cpts[:4] + rng.normal(scale=5e-3, size=(4, 3))])
    h = 1e-5
    q = gp.query(x, clip_variance=False)
    hess = gp.query_mean_hessian(x)
    fd_mean, fd_var = np.empty((len(x), 3)), np.empty((len(x), 3))
    fd_hess = np.empty((len(x), 3, 3))
    for j in range(3):
        e = np.zeros(3)
        e[j] = h
        qp, qm = gp.query(x + e, clip_variance=False), gp.query(x - e, clip_variance=False)
        fd_mean[:, j] = (qp.mean - qm.mean) / (2 * h)
        fd_var[:, j] = (qp.variance - qm.variance) / (2 * h)
        fd_hess[:, j] = (gp.query_mean_gradient(x + e).gradient
                         - gp.query_mean_gradient(x - e).gradient) / (2 * h)
    for got, ref, name in (
        (q.gradient, fd_mean, "query().gradient"),
        (gp.query_mean_gradient(x).gradient, fd_mean, "query_mean_gradient"),
        (hess.gradient, fd_mean, "query_mean_hessian().gradient"),
        (q.variance_gradient, fd_var, "variance_gradient"),
        (hess.hessian, fd_hess, "hessian"),
    ):
        np.testing.assert_allclose(got, ref, rtol=0, atol=1e-7 * np.abs(ref).max(), err_msg=name)
    assert np.abs(q.variance_gradient).max() > 1e-3  # not a vacuous comparison
    np.testing.assert_allclose(hess.mean, q.mean, rtol=0, atol=1e-12)


def test_free_space_reading_pushes_the_belief_out_and_lowers_variance() -> None:
    """Contacts on the upper half of a sphere: below them the belief reads inside (psi < 0).
    A free-space reading v = 0.02 there is exact Gaussian conditioning on one value:
    psi' = psi + V/(V + s^2) (v - psi) and V' = V s^2/(V + s^2) at that point (to the dummy
    gradient's 1e-6), so psi' > 0 and V' < min(V, s^2); far away nothing changes."""
    rng = np.random.default_rng(103)
    cpts, cnrm = sphere(rng, 15, upper=True)
    gp = GPISP()
    gp.add(cpts, cnrm)
    p = CENTRE + np.array([[0.0, 0.0, 0.01]])
    far = CENTRE + np.array([[0.0, 1.0, 0.0]])
    before = gp.query(np.vstack([p, far]), clip_variance=False)
    psi, V = before.mean[0], before.variance[0]
    assert psi < 0.0 and V > 1e-5
    s, v = 0.01, 0.02
    gp.add_values(p, v, value_noise_std=s)
    after = gp.query(np.vstack([p, far]), clip_variance=False)
    assert after.mean[0] > 0.0
    assert after.variance[0] < min(V, s * s)
    np.testing.assert_allclose(after.mean[0], psi + V / (V + s * s) * (v - psi), rtol=1e-5)
    np.testing.assert_allclose(after.variance[0], V * s * s / (V + s * s), rtol=1e-5)
    np.testing.assert_allclose(after.mean[1], before.mean[1], atol=1e-12)
    np.testing.assert_allclose(after.variance[1], before.variance[1], atol=1e-12)


def mixed_gp(rng: np.random.Generator) -> tuple[GPISP, np.ndarray, np.ndarray, np.ndarray,
                                                np.ndarray]:
    """Contacts, a few value rows, more contacts, a planar batch of value rows."""
    cpts, cnrm = sphere(rng, 10)
    fpts, fvals = free_points(rng, 20)
    gp = GPISP(length_scale=0.08, signal_std=0.9, prior_mean=1.1)
    gp.add(cpts[:6], cnrm[:6])
    gp.add_values(fpts[:3], fvals[:3], value_noise_std=np.array([1e-3, 2e-3, 3e-3]))
    gp.add(cpts[6:], cnrm[6:], value_noise_std=0.03)
    gp.add_values(fpts[3:19], fvals[3:19])  # 16: planar
    gp.add_values(fpts[19:], 0.07)  # a scalar value
    return gp, cpts, cnrm, fpts, fvals


def assert_same_posterior(a: GPISP, b: GPISP, x: np.ndarray, atol: float = 1e-10) -> None:
    qa, qb = a.query(x, clip_variance=False), b.query(x, clip_variance=False)
    for name in ("mean", "gradient", "variance", "variance_gradient"):
        ref = getattr(qa, name)
        np.testing.assert_allclose(getattr(qb, name), ref, rtol=0,
                                   atol=atol * max(1.0, np.abs(ref).max()), err_msg=name)


def test_observations_record_values_and_surface() -> None:
    rng = np.random.default_rng(104)
    gp, cpts, cnrm, fpts, fvals = mixed_gp(rng)
    obs = gp.observations
    assert len(gp) == len(obs.points) == 30
    surface = np.array([True] * 6 + [False] * 3 + [True] * 4 + [False] * 17)
    np.testing.assert_array_equal(obs.surface, surface)
    np.testing.assert_array_equal(obs.surface_points, cpts)
    np.testing.assert_array_equal(obs.points[~surface], fpts)
    np.testing.assert_array_equal(obs.normals[~surface], 0.0)
    np.testing.assert_allclose(obs.normals[surface], cnrm, atol=1e-15)
    np.testing.assert_array_equal(obs.values[surface], 0.0)
    np.testing.assert_array_equal(obs.values[~surface], np.append(fvals[:19], 0.07))
    np.testing.assert_array_equal(obs.value_noise_std[6:9], [1e-3, 2e-3, 3e-3])
    np.testing.assert_array_equal(obs.value_noise_std[9:13], 0.03)
    np.testing.assert_array_equal(obs.value_noise_std[13:], gp.value_noise_std)
    gn_free = gpisp.model.VALUE_ONLY_GRADIENT_NOISE_REL * gp.signal_std / gp.length_scale
    np.testing.assert_allclose(obs.gradient_noise_std[~surface], gn_free)
    np.testing.assert_array_equal(obs.gradient_noise_std[surface], gp.gradient_noise_std)
    obs.values[:] = 9.0  # a copy
    assert not np.any(gp.observations.values == 9.0)
    gp.add_values(np.zeros((0, 3)), 1.0)  # adding nothing is a no-op
    assert len(gp) == 30


def test_observed_values_are_the_ones_given() -> None:
    rng = np.random.default_rng(105)
    fpts, fvals = free_points(rng, 4)
    gp = GPISP()
    gp.add_values(fpts, fvals)
    np.testing.assert_array_equal(gp.observations.values, fvals)
    assert not gp.observations.surface.any() and gp.observations.surface_points.shape == (0, 3)


def test_copy_is_independent_with_value_rows() -> None:
    rng = np.random.default_rng(106)
    gp = mixed_gp(rng)[0]
    x = CENTRE + rng.normal(scale=0.07, size=(15, 3))
    before = gp.query(x, clip_variance=False)
    twin = gp.copy()
    assert_same_posterior(gp, twin, x, atol=0.0)
    more, more_v = free_points(rng, 3)
    twin.add_values(more, more_v)
    assert len(gp) == 30 and len(twin) == 33
    np.testing.assert_array_equal(gp.query(x, clip_variance=False).mean, before.mean)
    np.testing.assert_array_equal(gp.observations.values, twin.observations.values[:30])
    twin_after = twin.query(x, clip_variance=False)
    gp.add_values(more[:1] + 0.01, 0.5)  # and the other way round
    np.testing.assert_array_equal(twin.query(x, clip_variance=False).mean, twin_after.mean)
    assert twin.observations.values[-1] == more_v[-1] and gp.observations.values[-1] == 0.5
    fresh = GPISP(length_scale=0.08, signal_std=0.9, prior_mean=1.1)
    fresh.extend(twin.observations)
    assert_same_posterior(fresh, twin, x)


def test_save_load_roundtrip_with_value_rows(tmp_path) -> None:
    rng = np.random.default_rng(107)
    gp = mixed_gp(rng)[0]
    path = tmp_path / "belief.npz"
    gp.save(path)
    back = GPISP.load(path)
    assert repr(back) == repr(gp)
    oa, ob = gp.observations, back.observations
    for name in ("points", "values", "value_noise_std", "gradient_noise_std"):
        np.testing.assert_array_equal(getattr(ob, name), getattr(oa, name), err_msg=name)
    np.testing.assert_allclose(ob.normals, oa.normals, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(ob.surface, oa.surface)
    x = np.vstack([CENTRE + rng.normal(scale=0.07, size=(20, 3)), oa.points[::3] + 1e-3])
    assert_same_posterior(gp, back, x)


def test_file_without_values_loads_as_contacts(tmp_path) -> None:
    rng = np.random.default_rng(108)
    cpts, cnrm = sphere(rng, 18)
    ref = GPISP(length_scale=0.09)
    ref.add(cpts, cnrm, value_noise_std=0.02)
    obs = ref.observations
    old = tmp_path / "old.npz"
    np.savez(old, format_version=np.int64(1),
             hyper=np.array([ref.length_scale, ref.signal_std, ref.prior_mean,
                             ref.value_noise_std, ref.gradient_noise_std]),
             points=obs.points, normals=obs.normals, value_noise_std=obs.value_noise_std,
             gradient_noise_std=obs.gradient_noise_std)
    back = GPISP.load(old)
    assert len(back) == 18
    np.testing.assert_array_equal(back.observations.values, 0.0)
    assert back.observations.surface.all()
    x = CENTRE + rng.normal(scale=0.07, size=(20, 3))
    assert_same_posterior(ref, back, x)
    fpts, fvals = free_points(rng, 2)  # and it keeps working
    back.add_values(fpts, fvals)
    ref.add_values(fpts, fvals)
    assert_same_posterior(ref, back, x)


def test_extend_reproduces_a_gp_with_value_rows() -> None:
    rng = np.random.default_rng(109)
    gp = mixed_gp(rng)[0]
    x = np.vstack([CENTRE + rng.normal(scale=0.07, size=(20, 3)),
                   gp.observations.points[::4] + 1e-3])
    whole = GPISP(length_scale=0.08, signal_std=0.9, prior_mean=1.1)
    whole.extend(gp.observations)
    assert_same_posterior(gp, whole, x)
    obs = gp.observations
    pieces = GPISP(length_scale=0.08, signal_std=0.9, prior_mean=1.1)
    for rows in (slice(0, 1), slice(1, 8), slice(8, 30)):
        pieces.extend(Observations(obs.points[rows], obs.normals[rows],
                                   obs.value_noise_std[rows], obs.gradient_noise_std[rows],
                                   obs.values[rows]))
    assert_same_posterior(gp, pieces, x)
    np.testing.assert_array_equal(pieces.observations.values, obs.values)
    np.testing.assert_array_equal(pieces.observations.surface, obs.surface)


GOOD = CENTRE[None] + 0.2
BAD_ADD_VALUES = [
    ({"points": np.array([[np.nan, 0.0, 0.0]]), "values": 0.1}, "points"),
    ({"points": np.array([[0.0, np.inf, 0.0]]), "values": 0.1}, "points"),
    ({"points": np.zeros((2, 2)), "values": 0.1}, "points"),
    ({"points": np.zeros(3), "values": 0.1}, "points"),
    ({"points": [["a", "b", "c"]], "values": 0.1}, "points"),
    ({"points": GOOD, "values": np.nan}, "values"),
    ({"points": np.vstack([GOOD, GOOD + 0.1]), "values": np.array([0.1, np.inf])}, "values"),
    ({"points": np.vstack([GOOD, GOOD + 0.1]), "values": np.array([0.1, 0.2, 0.3])},
     "values"),
    ({"points": np.vstack([GOOD, GOOD + 0.1]), "values": np.zeros((2, 2))}, "values"),
    ({"points": np.zeros((0, 3)), "values": np.nan}, "values"),
    ({"points": GOOD, "values": "far"}, "values"),
    ({"points": GOOD, "values": 0.1, "value_noise_std": -1e-3}, "value_noise_std"),
    ({"points": GOOD, "values": 0.1, "value_noise_std": np.nan}, "value_noise_std"),
    ({"points": np.vstack([GOOD, GOOD + 0.1]), "values": 0.1,
      "value_noise_std": np.array([1e-3, 1e-3, 1e-3])}, "value_noise_std"),
    ({"points": np.vstack([GOOD, GOOD + 0.1]), "values": 0.1,
      "value_noise_std": np.array([1e-3, -1e-3])}, "value_noise_std"),
]


@pytest.mark.parametrize("kwargs, match", BAD_ADD_VALUES)
def test_add_values_bad_input_raises_named_input_error(kwargs: dict, match: str) -> None:
    gp = GPISP()
    gp.add(CENTRE[None], np.array([[0.0, 0.0, 1.0]]))
    x = CENTRE + np.array([[0.0, 0.0, 0.05], [0.1, 0.0, 0.0]])
    before = gp.query(x)
    with pytest.raises(InputError, match=match):
        gp.add_values(**kwargs)
    assert len(gp) == 1  # nothing half-added
    np.testing.assert_array_equal(gp.query(x).mean, before.mean)
