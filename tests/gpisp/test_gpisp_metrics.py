"""Shape metrics against shapes with known answers."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
import trimesh

from uagrasp import gpisp
from uagrasp.errors import InputError
from uagrasp.gpisp import GPISP, approximation_error, chamfer, evaluate, iou, surface_variance
from uagrasp.gpisp.metrics import sample_surface, volumes

R = 0.05
C = np.array([0.2, -0.6, 0.8])


def sphere(radius: float = R, centre: np.ndarray = C) -> trimesh.Trimesh:
    m = trimesh.creation.icosphere(subdivisions=5, radius=radius)
    m.apply_translation(centre)
    return m


def box(extents, centre=C) -> trimesh.Trimesh:
    m = trimesh.creation.box(extents)
    m.apply_translation(centre)
    return m


def lens_volume(r: float, d: float) -> float:
    """Intersection volume of two spheres of radius r whose centres are d apart (d < 2r)."""
    return np.pi * (4 * r + d) * (2 * r - d) ** 2 / 12


def fitted(truth: trimesh.Trimesh, n: int, seed: int) -> GPISP:
    """A belief of ``n`` contacts sampled on ``truth`` with generator seed ``seed``."""
    pts, nrm = sample_surface(truth, n, np.random.default_rng(seed))
    gp = GPISP()
    gp.add(pts, nrm)
    return gp


def test_belief_equal_to_truth() -> None:
    truth = sphere()
    assert approximation_error(truth, truth) == pytest.approx(0.0, abs=1e-9)
    assert iou(truth, truth) == pytest.approx(1.0, abs=1e-9)
    vb, vt, vc = volumes(truth, truth)
    assert vb == pytest.approx(vt) and vc == pytest.approx(vt)


@pytest.mark.parametrize("d", [0.01, 0.03, 0.07])
def test_shifted_sphere_gives_the_analytic_lens(d: float) -> None:
    truth = sphere()
    belief = sphere(centre=C + [d, 0.0, 0.0])
    v = 4 / 3 * np.pi * R**3
    vc = lens_volume(R, d)
    # an icosphere of 20480 faces holds ~0.05 % less volume than the sphere
    assert volumes(belief, truth)[2] == pytest.approx(vc, rel=2e-3)
    assert approximation_error(belief, truth) == pytest.approx(2 - 2 * vc / v, abs=2e-3)
    assert iou(belief, truth) == pytest.approx(vc / (2 * v - vc), abs=2e-3)


def test_shifted_boxes_are_exact() -> None:
    a, b, c, s = 0.12, 0.05, 0.06, 0.03
    truth = box((a, b, c))
    belief = box((a, b, c), centre=C + [s, 0.0, 0.0])
    assert approximation_error(belief, truth) == pytest.approx(2 * s / a, abs=1e-9)
    assert iou(belief, truth) == pytest.approx((a - s) / (a + s), abs=1e-9)


def test_over_estimation_is_penalised() -> None:
    truth = box((0.1, 0.1, 0.1))
    bigger = box((0.2, 0.1, 0.1))  # contains the truth, twice its volume
    assert approximation_error(bigger, truth) == pytest.approx(1.0, abs=1e-9)
    far = sphere(centre=C + [1.0, 0, 0])
    vb = volumes(far, truth)[0]
    assert approximation_error(far, truth) == pytest.approx(1 + vb / 1e-3, rel=1e-9)
    assert iou(far, truth) == 0.0


def test_empty_belief() -> None:
    truth = sphere()
    empty = trimesh.Trimesh()
    assert approximation_error(empty, truth) == 1.0
    assert iou(empty, truth) == 0.0
    assert chamfer(empty, truth) == float("inf")
    m = evaluate(GPISP(), truth)  # the prior has no zero level set
    assert m.approximation_error == 1.0 and m.iou == 0.0 and m.chamfer == float("inf")
    assert m.surface_variance == pytest.approx(GPISP().max_variance)
    assert len(m.mesh.faces) == 0


def test_chamfer_of_concentric_spheres() -> None:
    inner, outer = sphere(0.05), sphere(0.06)
    assert chamfer(inner, outer, n_samples=4000, rng=1) == pytest.approx(0.01, abs=5e-4)
    same = chamfer(inner, inner, n_samples=4000, rng=np.random.default_rng(2))
    assert same < 2e-3  # only the sampling gap (~0.5 * sqrt(area / n) = 1.4 mm)
    shifted = chamfer(box((0.1, 0.1, 0.1)), box((0.1, 0.1, 0.1), C + [0.02, 0, 0]), 6000)
    assert 0.003 < shifted < 0.02


def test_sample_surface_is_area_uniform_and_on_the_surface() -> None:
    ext = np.array([0.3, 0.1, 0.05])
    m = box(ext)
    pts, nrm = sample_surface(m, 20000, np.random.default_rng(3))
    local = np.abs(pts - C)
    on_face = np.isclose(local, ext / 2, atol=1e-12)
    assert np.all(on_face.any(axis=1))
    areas = np.array([ext[1] * ext[2], ext[0] * ext[2], ext[0] * ext[1]]) * 2
    frac = on_face.mean(axis=0)
    np.testing.assert_allclose(frac, areas / areas.sum(), atol=0.015)
    np.testing.assert_allclose(np.abs(nrm).max(axis=1), 1.0)
    a, _ = sample_surface(m, 10, 7)
    b, _ = sample_surface(m, 10, 7)
    np.testing.assert_array_equal(a, b)  # seeded, no global state


def test_surface_variance() -> None:
    truth = sphere()
    assert surface_variance(GPISP(signal_std=0.3), truth) == pytest.approx(0.09)
    gp = fitted(truth, 30, 4)
    samples, _ = sample_surface(truth, 500, np.random.default_rng(5))
    ref = np.mean(gp.query(samples).variance)
    assert (surface_variance(gp, truth, 500, np.random.default_rng(5))
            == pytest.approx(ref, rel=1e-12))
    assert 0 < ref < gp.max_variance


def test_mesh_metrics_match_monte_carlo_of_the_continuous_belief() -> None:
    """eps from the marching-cubes mesh vs eps by sampling psi < 0 directly (no mesh at all)."""
    truth = box((0.08, 0.06, 0.05))
    gp = fitted(truth, 60, 6)
    lo, hi = C - 0.07, C + 0.07
    belief = gpisp.zero_level_mesh(gp, lo, hi, 71)
    rng = np.random.default_rng(7)
    x = rng.uniform(lo, hi, size=(400_000, 3))
    inside_b = gp.query_mean(x) < 0
    inside_t = np.all(np.abs(x - C) <= np.array([0.04, 0.03, 0.025]), axis=1)
    vol = np.prod(hi - lo)
    vb, vc, vt = inside_b.mean() * vol, (inside_b & inside_t).mean() * vol, truth.volume
    eps_mc = 1 - (2 * vc - vb) / vt
    # Monte Carlo standard error here is ~0.004 in eps; mesh vs MC differed by 0.001
    assert approximation_error(belief, truth) == pytest.approx(eps_mc, abs=0.01)
    assert iou(belief, truth) == pytest.approx(vc / (vb + vt - vc), abs=0.01)


def test_learning_a_sphere_from_more_contacts_lowers_eps_and_omega() -> None:
    truth = sphere(0.04)
    pts, nrm = sample_surface(truth, 120, np.random.default_rng(8))
    gp = GPISP()
    eps, omega = [], []
    done = 0
    for n in (1, 5, 15, 40, 120):  # nested sets: the same contacts, more of them
        gp.add(pts[done:n], nrm[done:n])
        done = n
        m = evaluate(gp, truth, n_samples=1000, rng=9)
        eps.append(m.approximation_error)
        omega.append(m.surface_variance)
    assert eps[0] > 0.9 and eps[-1] < 0.05
    assert all(b < a + 0.01 for a, b in itertools.pairwise(eps))
    assert all(b < a for a, b in itertools.pairwise(omega))  # more data never adds variance


def test_evaluate_agrees_with_the_single_metrics() -> None:
    truth = box((0.1, 0.06, 0.06))
    gp = fitted(truth, 80, 10)
    lo, hi = C - 0.12, C + 0.12
    m = evaluate(gp, truth, lower=lo, upper=hi, spacing=0.004, n_samples=800, rng=11)
    assert m.mesh.is_watertight
    assert m.approximation_error == pytest.approx(approximation_error(m.mesh, truth), abs=1e-12)
    assert m.iou == pytest.approx(iou(m.mesh, truth), abs=1e-12)
    assert m.true_volume == pytest.approx(truth.volume, rel=1e-9)
    g = np.random.default_rng(11)
    om = surface_variance(gp, truth, 800, g)
    assert m.surface_variance == pytest.approx(om, rel=1e-12)
    assert m.chamfer == pytest.approx(chamfer(m.mesh, truth, 800, g), rel=1e-12)
    assert 0 < m.chamfer < 0.01 and 0 < m.approximation_error < 0.3


def test_truth_must_be_a_closed_outward_mesh() -> None:
    good = sphere()
    holed = good.copy()
    holed.update_faces(np.arange(len(holed.faces)) != 0)
    inverted = good.copy()
    inverted.invert()
    for bad, match in ((holed, "not a closed"), (inverted, "inside out"),
                       (trimesh.Trimesh(), "empty"), ("sphere", "trimesh")):
        with pytest.raises(InputError, match=match):
            approximation_error(good, bad)
        with pytest.raises(InputError, match="truth"):
            evaluate(GPISP(), bad)
    with pytest.raises(InputError, match="belief"):
        iou(holed, good)
    with pytest.raises(InputError, match="rng"):
        chamfer(good, good, rng=1.5)
    with pytest.raises(InputError, match="lower and upper"):
        evaluate(GPISP(), good, lower=C)
    with pytest.raises(InputError, match="spacing"):
        evaluate(GPISP(), good, spacing=-1.0)
