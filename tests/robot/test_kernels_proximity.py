"""The compiled kinematics and proximity kernels (robot/_jit.py) against their numpy reference.

``UAGRASP_KERNELS`` / ``uagrasp.kernels.set_kernels`` select the path of
``ProximityModel.compute_knots``; the numpy path (robot/batched.py, robot/knot_plan.py) is
the oracle. Both must agree to rounding (1e-10, relative to the metre and radian scales of
the quantities) on random configurations of every robot preset, separated and penetrating,
with and without ``within``; the exact kernels also on constructed degenerate rows.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
import trimesh
from robot_helpers import witnesses_on_surfaces

from uagrasp import kernels
from uagrasp.robot import (
    Box,
    Capsule,
    Kinematics,
    MeshShape,
    ProximityModel,
    Sphere,
    WorldObject,
    batched,
    default_table,
    pose,
)
from uagrasp.robots import load_robot

pytestmark = pytest.mark.skipif(not kernels.HAVE_NUMBA, reason="numba is not installed")

RTOL = 1e-10
GJK_TOLERANCE = 1e-9  # coal's (robot/proximity.py), the reference of the convex pairs
FIELDS = ("distance", "point_robot", "point_other", "normal", "gradient")


@pytest.fixture
def path():
    """Restores the selected path after a test that switches it."""
    previous = kernels.kernels()
    yield kernels.set_kernels
    kernels.set_kernels(previous)


def _both(model: ProximityModel, knots, within, path) -> tuple:
    out = []
    for name in ("numpy", "compiled"):
        path(name)
        out.append(model.compute_knots(knots, within=within))
    return tuple(out)


def _agree(a, b, model: ProximityModel | None = None, within: float | None = None,
           Q: np.ndarray | None = None) -> None:
    """b (compiled) agrees with a (numpy). Below ``within`` the distances are exact in both;
    beyond it each path reports a lower bound >= within (the broad phase's, or for a convex
    pair GJK's separating plane: at most the reference's). A convex pair (GJK on the compiled
    path, coal on the numpy path) has no unique witnesses where two faces are parallel: there
    its witnesses must lie on both surfaces (coal says so), d apart along n."""
    np.testing.assert_array_equal(a.near, b.near)
    if within is not None:
        far = ~a.near
        assert np.all(b.distance[far] >= within) and np.all(a.distance[far] >= within)
        assert np.all(b.distance[far] <= a.distance[far] + RTOL)
    free = np.zeros(a.distance.shape, dtype=bool)  # rows whose witnesses are not compared
    if model is not None:
        convex = model._build_plan().convex
        free[:, convex] = True
    moved = np.zeros(a.distance.shape, dtype=bool)  # rows with other (valid) witnesses
    for field in FIELDS:
        x, y = getattr(a, field), getattr(b, field)
        np.testing.assert_array_equal(np.isnan(x), np.isnan(y), err_msg=field)
        ok = ~np.isnan(x)
        if field == "distance" and within is not None:
            ok &= a.near
        if field in ("point_robot", "point_other", "normal"):
            differ = np.zeros(ok.shape, dtype=bool)
            differ[ok] = ~np.isclose(y[ok], x[ok], rtol=RTOL, atol=RTOL)
            differ = differ.any(axis=-1) if differ.ndim == 3 else differ
            assert not np.any(differ & ~free), field
            if differ.any():
                witnesses_on_surfaces(model, Q, b, differ)
            moved |= differ
        if field in ("point_robot", "point_other", "normal", "gradient"):
            ok &= ~moved[..., None]
        # The convex pairs' numbers are coal's to its GJK tolerance (GJK ends at the exact
        # simplex here); the closed-form pairs' agree to rounding.
        loose = free[..., None] if ok.ndim == 3 else free
        np.testing.assert_allclose(y[ok & ~loose], x[ok & ~loose], rtol=RTOL, atol=RTOL,
                                   err_msg=field)
        np.testing.assert_allclose(y[ok & loose], x[ok & loose], rtol=0, atol=GJK_TOLERANCE,
                                   err_msg=f"{field} (convex pairs)")
    np.testing.assert_allclose(b.point_other, b.point_robot + b.distance[..., None] * b.normal,
                               rtol=0, atol=1e-12)


@pytest.mark.parametrize("name", ["schunk_sdh", "panda", "panda_allegro"])
def test_compiled_compute_knots_equals_numpy_on_every_preset(name: str, path) -> None:
    robot = load_robot(name)
    kin = Kinematics(robot)
    hand = kin.state(robot.home).positions[kin.frame_names.index(robot.hand.wrist)]
    ball = MeshShape(trimesh.creation.icosphere(subdivisions=2, radius=0.05), "ball-mesh")
    scene = [default_table(),
             WorldObject("sphere", Sphere(0.05), pose(hand + [0.0, 0.0, 0.1])),
             WorldObject("capsule", Capsule(0.03, 0.15), pose(hand + [0.1, 0.0, 0.0], 0.4)),
             WorldObject("box", Box((0.12, 0.2, 0.1)), pose(hand + [-0.1, 0.05, 0.0], 0.5)),
             WorldObject("mesh", ball, pose(hand + [0.0, 0.13, 0.0]))]
    models = [ProximityModel(robot, scene), ProximityModel(robot, self_pairs=robot.self_pairs)]
    rng = np.random.default_rng(7)
    # Generic postures: at home some links are parallel to the palm's faces to 1e-9, where the
    # witness is not unique (both paths return a valid one, with equal distances).
    Q = np.array([robot.random_q(rng, margin=0.02) for _ in range(24)])
    batch = kin.batch(Q)
    penetrating = 0
    for model in models:
        for knots in (Q, batch):  # the planner's knots (placements reused) and plain arrays
            for within in (None, 0.05, 0.3):
                a, b = _both(model, knots, within, path)
                _agree(a, b, model, within, Q)
                penetrating += int(np.sum(a.distance < 0))
    assert penetrating > 0


def _random_rows(rng: np.random.Generator, N: int) -> dict[str, np.ndarray]:
    """Capsule-capsule and capsule-box rows, about half of them penetrating, and degenerate
    ones: zero-length segments (spheres), parallel and crossing axes, a segment along a box
    face, along a box edge, and inside the box parallel to an axis."""
    a0 = rng.uniform(-0.2, 0.2, (N, 3))
    a1 = a0 + rng.uniform(-0.2, 0.2, (N, 3))
    b0 = rng.uniform(-0.2, 0.2, (N, 3))
    b1 = b0 + rng.uniform(-0.2, 0.2, (N, 3))
    a1[:20] = a0[:20]  # spheres
    b1[20:40] = b0[20:40] + 2.0 * (a1[20:40] - a0[20:40])  # parallel
    b0[40:60] = 0.5 * (a0[40:60] + a1[40:60])  # crossing axes (the axes meet)
    b1[40:60] = b0[40:60] + rng.uniform(-0.1, 0.1, (20, 3))
    ra, rb = rng.uniform(0.0, 0.05, N), rng.uniform(0.0, 0.05, N)
    R = np.array([pin.Quaternion(*(q / np.linalg.norm(q))).toRotationMatrix()
                  for q in rng.normal(size=(N, 4))])
    R[60:100] = np.eye(3)
    half = rng.uniform(0.02, 0.15, (N, 3))
    c = rng.uniform(-0.1, 0.1, (N, 3))
    c[60:100] = 0.0
    h = half[60:100]
    a0[60:70], a1[60:70] = [-0.3, 0.0, 0.0], [0.3, 0.0, 0.0]  # through, along x
    a0[60:70, 2] = a1[60:70, 2] = h[:10, 2]  # on the top face
    a0[70:80], a1[70:80] = -h[10:20] * [2, -1, -1], h[10:20] * [2, 1, 1]  # along an edge
    a0[80:90], a1[80:90] = -0.5 * h[20:30], 0.5 * h[20:30] * [1, -1, 1]  # inside
    a0[90:100, 1:], a1[90:100, 1:] = 0.0, 0.0  # on an axis, inside
    a0[90:100, 0], a1[90:100, 0] = -0.5 * h[30:40, 0], 0.5 * h[30:40, 0]
    box = np.tile(np.eye(4), (N, 1, 1))
    box[:, :3, :3], box[:, :3, 3] = R, c
    return {"a0": a0, "a1": a1, "ra": ra, "b0": b0, "b1": b1, "rb": rb, "R": R, "c": c,
            "half": half, "box": box}


def test_compiled_pair_kernels_equal_numpy_on_random_and_degenerate_rows() -> None:
    from uagrasp.robot import _jit

    rng = np.random.default_rng(3)
    x = _random_rows(rng, 400)
    ref = (batched.capsule_capsule(x["a0"], x["a1"], x["ra"], x["b0"], x["b1"], x["rb"]),
           batched.capsule_box(x["a0"], x["a1"], x["ra"], x["R"], x["c"], x["half"]))
    inside = 0
    for kind in (0, 1):
        got = _jit.pair_rows(kind, x["a0"], x["a1"], x["ra"], x["b0"], x["b1"], x["rb"],
                             x["box"], x["half"])
        # Rows 40-70 (axes that meet, a segment on a face) have no unique witness: there the
        # distances agree and the compiled witnesses are consistent (p_b = p_a + d n).
        unique = np.ones(len(x["a0"]), dtype=bool)
        unique[40:70] = False
        for want, have, field in zip(ref[kind], got, ("distance", "pa", "pb", "normal")):
            rows = slice(None) if field == "distance" else unique
            np.testing.assert_allclose(have[rows], want[rows], rtol=RTOL, atol=RTOL,
                                       err_msg=f"kind {kind}: {field}")
        d, pa, pb, n = got
        np.testing.assert_allclose(pb, pa + d[:, None] * n, rtol=0, atol=1e-12)
        np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0, rtol=0, atol=1e-12)
        inside += int(np.sum(got[0] < 0))
    assert inside > 100


@pytest.mark.parametrize("name", ["schunk_sdh", "panda", "panda_allegro"])
def test_compiled_knot_kinematics_equal_numpy_on_every_preset(name: str, path) -> None:
    robot = load_robot(name)
    kin = Kinematics(robot, robot.hand.task_frames)
    rng = np.random.default_rng(9)
    Q = np.array([robot.random_q(rng) for _ in range(21)])
    path("numpy")
    ref = kin.batch(Q)
    path("compiled")
    got = kin.batch(Q)
    for field in ("positions", "rotations", "jacobians", "twists", "placements", "q"):
        np.testing.assert_allclose(getattr(got, field), getattr(ref, field), rtol=RTOL,
                                   atol=RTOL, err_msg=field)
    assert np.abs(got.jacobians).max() > 0.1  # real Jacobians, not zeros
