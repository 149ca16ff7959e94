"""Batched distances (robot/batched.py) and ProximityModel.compute_knots against coal.

coal is the oracle: every kernel is compared with ``coal.distance`` on random poses (separated
and penetrating) and on constructed degenerate ones (parallel segments, crossing axes, a
segment on a box face, witnesses on an edge or a corner); penetration depths are also checked
without coal (shifting by the depth just separates). compute_knots must equal the per-knot
``compute`` (which goes through coal), its gradients central differences, its broad phase must
bound every distance from below, and the batched kinematics must equal Pinocchio's.
"""

from __future__ import annotations

import coal
import numpy as np
import pinocchio as pin
import pytest
import trimesh
from robot_helpers import flex_hand, witnesses_on_surfaces

from uagrasp import kernels
from uagrasp.errors import InputError
from uagrasp.robot import (
    Box,
    Capsule,
    Cylinder,
    Kinematics,
    MeshShape,
    ProximityModel,
    Robot,
    Sphere,
    WorldObject,
    batched,
    default_table,
    pose,
)
from uagrasp.robots import load_robot

TOL = 1e-9  # metres: distances and unique witnesses against coal (GJK/EPA tolerance 1e-9)
# coal's witnesses also depend on its earlier calls at that level: 150 box-box distances
# before moved one capsule-box witness of test_capsule_box_matches_coal by 1.2e-9 m (measured;
# tests/robot/test_kernels_gjk.py runs such calls). Witnesses and normals get this margin.
WITNESS_TOL = 1e-8


def _rotation(rng: np.random.Generator) -> np.ndarray:
    q = rng.normal(size=4)
    return pin.Quaternion(q / np.linalg.norm(q)).toRotationMatrix()


def _coal(geom_a, R_a, t_a, geom_b, R_b, t_b):
    """coal's (distance, p_a, p_b, normal) at the GJK/EPA tolerance ProximityModel uses."""
    request, result = coal.DistanceRequest(), coal.DistanceResult()
    request.gjk_tolerance = request.epa_tolerance = 1e-9
    d = coal.distance(geom_a, coal.Transform3s(R_a, t_a), geom_b, coal.Transform3s(R_b, t_b),
                      request, result)
    return (d, np.array(result.getNearestPoint1()), np.array(result.getNearestPoint2()),
            np.array(result.normal))


def _capsule(rng: np.random.Generator, spread: float):
    """A random capsule: (R, centre, radius, length, end points a0, a1)."""
    R, c = _rotation(rng), rng.uniform(-spread, spread, 3)
    r, length = rng.uniform(0.005, 0.06), rng.uniform(0.0, 0.25)
    return R, c, r, length, c - R[:, 2] * length / 2, c + R[:, 2] * length / 2


def _assert_consistent(sep: batched.Separation) -> None:
    """Unit normals and p_b = p_a + d n, separated and penetrating alike."""
    np.testing.assert_allclose(np.linalg.norm(sep.normal, axis=-1), 1.0, atol=1e-12)
    np.testing.assert_allclose(sep.point_b, sep.point_a + sep.distance[..., None] * sep.normal,
                               atol=1e-12)


def _compare(sep: batched.Separation, reference: list, witnesses: np.ndarray | None = None
             ) -> None:
    d, pa, pb, n = (np.array([r[i] for r in reference]) for i in range(4))
    np.testing.assert_allclose(sep.distance, d, rtol=0, atol=TOL)
    w = np.ones(len(d), dtype=bool) if witnesses is None else witnesses
    for mine, theirs in ((sep.point_a, pa), (sep.point_b, pb), (sep.normal, n)):
        np.testing.assert_allclose(mine[w], theirs[w], rtol=0, atol=WITNESS_TOL)


# --- kernels against coal ------------------------------------------------------------------

@pytest.mark.parametrize("seed", [1, 2])
def test_capsule_capsule_matches_coal(seed: int) -> None:
    rng = np.random.default_rng(seed)
    A = [_capsule(rng, 0.1) for _ in range(400)]
    B = [_capsule(rng, 0.1) for _ in range(400)]
    sep = batched.capsule_capsule(np.array([a[4] for a in A]), np.array([a[5] for a in A]),
                                  np.array([a[2] for a in A]), np.array([b[4] for b in B]),
                                  np.array([b[5] for b in B]), np.array([b[2] for b in B]))
    ref = [_coal(coal.Capsule(a[2], a[3]), a[0], a[1], coal.Capsule(b[2], b[3]), b[0], b[1])
           for a, b in zip(A, B)]
    assert 50 < np.sum(sep.distance < 0) < 350  # both regimes are exercised
    _assert_consistent(sep)
    # Witnesses are unique where the axes do not meet (they never do in random draws).
    _compare(sep, ref)


@pytest.mark.parametrize("seed", [3, 4])
def test_capsule_sphere_matches_coal(seed: int) -> None:
    rng = np.random.default_rng(seed)
    A = [_capsule(rng, 0.1) for _ in range(300)]
    centers, radii = rng.uniform(-0.1, 0.1, (300, 3)), rng.uniform(0.005, 0.08, 300)
    sep = batched.capsule_sphere(np.array([a[4] for a in A]), np.array([a[5] for a in A]),
                                 np.array([a[2] for a in A]), centers, radii)
    ref = [_coal(coal.Capsule(a[2], a[3]), a[0], a[1], coal.Sphere(r), np.eye(3), c)
           for a, c, r in zip(A, centers, radii)]
    assert 50 < np.sum(sep.distance < 0) < 250
    _assert_consistent(sep)
    _compare(sep, ref)


@pytest.mark.parametrize("seed", [5, 6, 7])
def test_capsule_box_matches_coal(seed: int) -> None:
    rng = np.random.default_rng(seed)
    n = 500
    A = [_capsule(rng, 0.12) for _ in range(n)]
    R_box = np.array([_rotation(rng) for _ in range(n)])
    c_box, half = rng.uniform(-0.03, 0.03, (n, 3)), rng.uniform(0.005, 0.1, (n, 3))
    sep = batched.capsule_box(np.array([a[4] for a in A]), np.array([a[5] for a in A]),
                              np.array([a[2] for a in A]), R_box, c_box, half)
    ref = [_coal(coal.Capsule(a[2], a[3]), a[0], a[1], coal.Box(*(2 * h)), R, c)
           for a, R, c, h in zip(A, R_box, c_box, half)]
    d = sep.distance
    deep = np.array([_segment_meets_box(a[4], a[5], R, c, h)
                     for a, R, c, h in zip(A, R_box, c_box, half)])
    # Separated, capsule-only penetration, and the axis inside the box (the SAT branch).
    assert np.sum(d > 0) > 50 and np.sum((d < 0) & ~deep) > 50 and deep.sum() > 50
    _assert_consistent(sep)
    _compare(sep, ref)


def _segment_meets_box(a0, a1, R, c, h) -> bool:
    t = np.linspace(0.0, 1.0, 2001)[:, None]
    local = (a0 + t * (a1 - a0) - c) @ R
    return bool(np.any(np.all(np.abs(local) < h, axis=1)))


@pytest.mark.parametrize("seed", [8, 9])
def test_penetration_depth_is_the_smallest_separating_shift(seed: int) -> None:
    """Without coal: shifting the capsule by d n (|d| against n) makes it touch the box, and a
    shift 0.1 mm short of that leaves it penetrating; for deep (axis inside) cases too."""
    rng = np.random.default_rng(seed)
    checked = 0
    for _ in range(200):
        _, _, r, _, a0, a1 = _capsule(rng, 0.05)
        R_box, half = _rotation(rng), rng.uniform(0.02, 0.1, 3)
        sep = batched.capsule_box(a0, a1, r, R_box, np.zeros(3), half)
        if sep.distance > -1e-3:
            continue
        unit = sep.normal * np.sign(sep.distance)  # against n (d < 0)
        depth = -float(sep.distance)
        for short in (0.0, 1e-4):  # the full shift touches, one 0.1 mm short still penetrates
            shift = (depth - short) * unit
            moved = batched.capsule_box(a0 + shift, a1 + shift, r, R_box, np.zeros(3), half)
            assert moved.distance == pytest.approx(-short, abs=1e-12)
        checked += 1
    assert checked > 50


def test_capsule_box_degenerate_configurations_match_coal() -> None:
    """Constructed cases: a segment parallel to a face (touching, inside), perpendicular
    through a face, along a box axis inside, pointing at a corner, beside an edge, a sphere
    (zero length) inside; the distance against coal, the witness where it is unique."""
    h = np.array([0.1, 0.06, 0.04])
    r = 0.02
    cases = {  # name: (a0, a1, unique witness)
        "parallel_touching_top": (np.array([-0.05, 0.0, 0.06]), np.array([0.05, 0.0, 0.06]),
                                  False),
        "parallel_on_top_face": (np.array([-0.05, 0.01, 0.04]), np.array([0.05, 0.01, 0.04]),
                                 False),
        "parallel_inside_near_top": (np.array([-0.3, 0.0, 0.035]),
                                     np.array([0.02, 0.0, 0.035]), False),
        "perpendicular_through_top": (np.array([0.01, 0.02, 0.1]), np.array([0.01, 0.02, 0.03]),
                                      True),
        "along_x_inside": (np.array([-0.05, 0.01, 0.0]), np.array([0.05, 0.01, 0.0]), False),
        "at_corner": (h + 0.03, h + 0.1, True),
        "beside_edge": (np.array([-0.05, 0.07, 0.05]), np.array([0.05, 0.07, 0.05]), False),
        "crossing_edge": (np.array([0.09, 0.08, 0.0]), np.array([0.12, 0.03, 0.0]), False),
        "sphere_inside": (np.array([0.01, 0.0, 0.01]), np.array([0.01, 0.0, 0.01]), True),
        "through_centre_diagonal": (-h * 1.5, h * 1.5, False),
    }
    for name, (a0, a1, unique) in cases.items():
        for R in (np.eye(3), pin.rpy.rpyToMatrix(0.3, -0.2, 0.7)):
            c = np.array([0.2, -0.1, 0.5])
            w0, w1 = R @ a0 + c, R @ a1 + c
            sep = batched.capsule_box(w0, w1, r, R, c, h)
            axis = w1 - w0
            length = float(np.linalg.norm(axis))
            Rc = _frame_along(axis) if length > 0 else np.eye(3)
            ref = _coal(coal.Capsule(r, length), Rc, (w0 + w1) / 2, coal.Box(*(2 * h)), R, c)
            assert sep.distance == pytest.approx(ref[0], abs=TOL), name
            assert np.linalg.norm(sep.normal) == pytest.approx(1.0)
            np.testing.assert_allclose(sep.point_b, sep.point_a + sep.distance * sep.normal,
                                       atol=1e-12)
            # p_b on the box surface, p_a on the capsule's surface.
            local = R.T @ (sep.point_b - c)
            assert np.max(np.abs(local) - h) == pytest.approx(0.0, abs=1e-12), name
            s, _ = batched.segment_closest_parameters(w0, axis, sep.point_a, np.zeros(3))
            assert np.linalg.norm(sep.point_a - (w0 + s * axis)) == pytest.approx(r), name
            if unique:
                np.testing.assert_allclose(sep.point_b, ref[2], atol=1e-7, err_msg=name)
                np.testing.assert_allclose(sep.normal, ref[3], atol=1e-7, err_msg=name)
        if name == "at_corner":
            np.testing.assert_allclose(batched.capsule_box(a0, a1, r, np.eye(3), np.zeros(3),
                                                           h).point_b, h, atol=1e-15)


def _frame_along(axis: np.ndarray) -> np.ndarray:
    """A rotation whose z column is along axis (coal's capsule axis)."""
    zc = axis / np.linalg.norm(axis)
    x = np.cross(zc, [1.0, 0.0, 0.0] if abs(zc[0]) < 0.9 else [0.0, 1.0, 0.0])
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(zc, x), zc])


def test_capsule_capsule_degenerate_configurations() -> None:
    """Parallel (overlapping and end to end), crossing and collinear axes, coincident
    spheres: the distance against coal; a unit normal perpendicular to both crossing axes."""
    ra, rb = 0.02, 0.03
    x, y = np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0])
    cases = {  # (a0, a1, b0, b1, unique witness)
        "parallel_overlapping": (-0.1 * x, 0.1 * x, 0.04 * y - 0.05 * x, 0.04 * y + 0.2 * x,
                                 False),
        "parallel_end_to_end": (-0.1 * x, 0.1 * x, 0.15 * x + 0.01 * y, 0.3 * x + 0.01 * y,
                                True),
        "crossing": (-0.1 * x, 0.1 * x, -0.1 * y, 0.1 * y, False),
        "collinear": (-0.1 * x, 0.1 * x, 0.05 * x, 0.3 * x, False),
        "coincident_spheres": (0.01 * y, 0.01 * y, 0.01 * y, 0.01 * y, False),
        "near_parallel": (-0.1 * x, 0.1 * x, 0.05 * y - 0.1 * x,
                          0.05 * y + 0.1 * x + 1e-9 * y, False),
    }
    for name, (a0, a1, b0, b1, unique) in cases.items():
        sep = batched.capsule_capsule(a0, a1, ra, b0, b1, rb)
        ga = coal.Capsule(ra, float(np.linalg.norm(a1 - a0))) if np.any(a1 != a0) \
            else coal.Sphere(ra)
        gb = coal.Capsule(rb, float(np.linalg.norm(b1 - b0))) if np.any(b1 != b0) \
            else coal.Sphere(rb)
        Ra = _frame_along(a1 - a0) if np.any(a1 != a0) else np.eye(3)
        Rb = _frame_along(b1 - b0) if np.any(b1 != b0) else np.eye(3)
        ref = _coal(ga, Ra, (a0 + a1) / 2, gb, Rb, (b0 + b1) / 2)
        assert sep.distance == pytest.approx(ref[0], abs=TOL), name
        assert np.linalg.norm(sep.normal) == pytest.approx(1.0), name
        np.testing.assert_allclose(sep.point_b, sep.point_a + sep.distance * sep.normal,
                                   atol=1e-12)
        if unique:
            np.testing.assert_allclose(sep.point_a, ref[1], atol=1e-7, err_msg=name)
            np.testing.assert_allclose(sep.normal, ref[3], atol=1e-7, err_msg=name)
    crossing = batched.capsule_capsule(-0.1 * x, 0.1 * x, ra, -0.1 * y, 0.1 * y, rb)
    assert crossing.distance == pytest.approx(-(ra + rb))
    assert abs(crossing.normal @ x) < 1e-12 and abs(crossing.normal @ y) < 1e-12


def test_kernels_take_any_batch_shape() -> None:
    rng = np.random.default_rng(10)
    a0, a1 = rng.normal(size=(4, 5, 3)), rng.normal(size=(4, 5, 3))
    R = np.array([_rotation(rng) for _ in range(20)]).reshape(4, 5, 3, 3)
    sep = batched.capsule_box(a0, a1, 0.01, R, np.zeros((4, 5, 3)), np.full(3, 0.2))
    flat = batched.capsule_box(a0.reshape(-1, 3), a1.reshape(-1, 3), 0.01, R.reshape(-1, 3, 3),
                               np.zeros((20, 3)), np.full(3, 0.2))
    assert sep.distance.shape == (4, 5) and sep.normal.shape == (4, 5, 3)
    np.testing.assert_array_equal(sep.distance.reshape(-1), flat.distance)
    cc = batched.capsule_capsule(a0, a1, 0.01, a1, a0 + 1.0, 0.02)
    assert cc.distance.shape == (4, 5) and cc.point_b.shape == (4, 5, 3)


# --- batched kinematics --------------------------------------------------------------------

@pytest.mark.parametrize("name", ["schunk_sdh", "panda", "panda_allegro"])
def test_batched_kinematics_equals_pinocchio(name: str) -> None:
    """Joint placements and WORLD twist columns (mimic and prismatic joints included)."""
    robot = load_robot(name)
    bk = batched.BatchedKinematics(robot)
    rng = np.random.default_rng(11)
    Q = np.array([robot.random_q(rng) for _ in range(6)])
    T = bk.placements(Q)
    cols = bk.twists(T)
    data = robot.model.createData()
    for k, q in enumerate(Q):
        pin.computeJointJacobians(robot.model, data, q)
        for j in range(robot.model.njoints):
            np.testing.assert_allclose(T[k, j], data.oMi[j].homogeneous, rtol=0, atol=1e-12)
        np.testing.assert_allclose(cols[k, :, :-1], data.J, rtol=0, atol=1e-12)
        assert np.all(cols[k, :, -1] == 0.0)


@pytest.mark.parametrize("name", ["schunk_sdh", "panda", "panda_allegro"])
def test_kinematics_states_equal_state_per_knot(name: str) -> None:
    robot = load_robot(name)
    kin = Kinematics(robot, frames=[robot.model.frames[-1].name])  # an extra frame too
    rng = np.random.default_rng(18)
    Q = np.array([robot.random_q(rng) for _ in range(5)])
    for state, ref in zip(kin.states(Q), (kin.state(q) for q in Q)):
        assert state.frame_names == ref.frame_names
        for field in ("q", "positions", "rotations", "jacobians", "dof_columns"):
            np.testing.assert_allclose(getattr(state, field), getattr(ref, field), rtol=0,
                                       atol=1e-12, err_msg=field)
    bad = Q.copy()
    bad[3, 0] = robot.upper[0] + 0.1
    with pytest.raises(InputError, match=r"Q\[3\]"):
        kin.states(bad)
    with pytest.raises(InputError, match="Q"):
        kin.states(Q[:, :-1])


# --- compute_knots -------------------------------------------------------------------------

def _scene() -> list[WorldObject]:
    """The table and one obstacle of every kind near the hand's workspace; the mesh is a
    closed ~1k-face sphere (coal BVH with its hull broad phase)."""
    ball = MeshShape(trimesh.creation.icosphere(subdivisions=3, radius=0.05), "ball-mesh")
    return [default_table(),
            WorldObject("sphere", Sphere(0.06), pose((0.05, -0.62, 0.82))),
            WorldObject("capsule", Capsule(0.03, 0.15), pose((0.1, -0.55, 0.9), 0.4)),
            WorldObject("box", Box((0.12, 0.2, 0.1)), pose((-0.05, -0.6, 0.76), 0.5)),
            WorldObject("cylinder", Cylinder(0.04, 0.12), pose((-0.12, -0.5, 0.85))),
            WorldObject("mesh", ball, pose((0.0, -0.7, 0.95)))]


def _near_scene_q(robot: Robot, rng: np.random.Generator) -> np.ndarray:
    """Random arm postures near home and fingers flexed: the hand among the obstacles, some
    bodies in them, finger pairs close (the Schunk); anywhere in the limits for the others."""
    if robot.name != "schunk_sdh":
        return robot.random_q(rng, margin=0.02)
    span = robot.upper - robot.lower
    q = np.clip(robot.home + rng.uniform(-0.5, 0.5, robot.nv), robot.lower + 0.02 * span,
                robot.upper - 0.02 * span)
    return flex_hand(robot, q, rng)


@pytest.fixture(scope="module")
def scene_model(robot: Robot) -> ProximityModel:
    return ProximityModel(robot, _scene(), self_pairs=robot.self_pairs)


@pytest.mark.parametrize("name", ["schunk_sdh", "panda"])
def test_compute_knots_equals_per_knot_compute(name: str, robot: Robot) -> None:
    """Every pair at every knot: distance, witnesses, normal and dd/dq as compute() gives them
    (primitive pairs batched, the others through coal in both)."""
    robot = robot if name == "schunk_sdh" else load_robot(name)
    kin = Kinematics(robot)
    model = ProximityModel(robot, _scene(), self_pairs=robot.self_pairs)
    rng = np.random.default_rng(12)
    states = [kin.state(_near_scene_q(robot, rng)) for _ in range(12)]
    batch = model.compute_knots(states)
    assert batch.distance.shape == (12, model.size)
    assert batch.gradient.shape == (12, model.size, robot.nv) and batch.near.all()
    assert np.sum(batch.distance < 0) >= 2  # penetrating pairs are among them
    # Convex pairs (box-box, hulls) go through GJK on the compiled path: where two faces are
    # parallel their witnesses are not unique, and any valid pair is right.
    convex = np.zeros(model.size, dtype=bool)
    convex[model._build_plan().convex] = kernels.compiled()
    moved = np.zeros(batch.distance.shape, dtype=bool)
    for k, state in enumerate(states):
        ref = model.compute(state)
        np.testing.assert_allclose(batch.distance[k], ref.distance, rtol=0, atol=TOL)
        same = np.ones(model.size, dtype=bool)
        for field in ("point_robot", "point_other", "normal"):
            same &= np.all(np.abs(getattr(batch, field)[k] - getattr(ref, field)) <= 1e-9, axis=1)
        assert np.all(same | convex), model.names[int(np.flatnonzero(~(same | convex))[0])]
        moved[k] = ~same
        np.testing.assert_allclose(batch.gradient[k][same], ref.gradient[same], rtol=0,
                                   atol=1e-8)
        assert batch.knot(k).names == ref.names
    if moved.any():
        witnesses_on_surfaces(model, np.array([s.q for s in states]), batch, moved)


def test_compute_knots_with_within_matches_the_hinge_inputs(robot: Robot, kin: Kinematics,
                                                            scene_model: ProximityModel
                                                            ) -> None:
    """within = w: the near pairs are compute()'s pairs closer than w, exact with witnesses
    and gradients; the others hold a lower bound >= w and zero gradient rows."""
    rng = np.random.default_rng(13)
    Q = np.array([_near_scene_q(robot, rng) for _ in range(6)])
    w = 0.03
    part = scene_model.compute_knots(Q, within=w)
    skipped = 0
    for k, q in enumerate(Q):
        ref = scene_model.compute(kin.state(q), within=w)
        near = ref.distance < w
        np.testing.assert_array_equal(part.near[k], near)
        np.testing.assert_allclose(part.distance[k][near], ref.distance[near], rtol=0, atol=TOL)
        assert np.all(part.distance[k][~near] >= w)
        assert np.all(part.distance[k] <= ref.distance + TOL)
        np.testing.assert_allclose(part.gradient[k], ref.gradient, rtol=0, atol=1e-8)
        assert np.all(np.isnan(part.normal[k][~near]))
        skipped += int(np.sum(part.distance[k] < ref.distance - 1e-6))
    assert skipped > 0  # the broad phase did skip pairs (their bound is below the distance)


@pytest.mark.parametrize("name", ["schunk_sdh", "panda", "panda_allegro"])
def test_broad_phase_bounds_every_distance_from_below(name: str) -> None:
    robot = load_robot(name)
    model = ProximityModel(robot, _scene(), self_pairs=robot.self_pairs)
    rng = np.random.default_rng(14)
    Q = np.array([robot.random_q(rng) for _ in range(10)])
    plan = model._build_plan()
    lower = plan.bounds(plan.body_points(plan.kinematics.placements(Q))[:, :, 2])
    exact = model.compute_knots(Q, gradients=False).distance
    assert np.all(lower <= exact + 1e-12)


@pytest.mark.parametrize("seed", [15, 16])
def test_compute_knots_gradients_match_central_differences(robot: Robot,
                                                           scene_model: ProximityModel,
                                                           seed: int) -> None:
    rng = np.random.default_rng(seed)
    Q = np.array([_near_scene_q(robot, rng) for _ in range(3)])
    prox = scene_model.compute_knots(Q)
    h = 1e-6
    G = np.zeros_like(prox.gradient)
    rate = np.zeros(prox.distance.shape)
    for i in range(robot.nv):
        e = np.zeros(robot.nv)
        e[i] = h
        plus = scene_model.compute_knots([pin.integrate(robot.model, q, e) for q in Q],
                                         gradients=False)
        minus = scene_model.compute_knots([pin.integrate(robot.model, q, -e) for q in Q],
                                          gradients=False)
        G[..., i] = (plus.distance - minus.distance) / (2 * h)
        for a, b in ((plus.point_robot, minus.point_robot), (plus.point_other,
                                                             minus.point_other)):
            rate = np.maximum(rate, np.linalg.norm(a - b, axis=-1) / (2 * h))
    stable = rate < 20.0  # a witness that jumps has switched feature: d(q) is not smooth there
    assert stable.mean() > 0.95
    err = np.abs(G - prox.gradient).max(axis=-1)
    # The batched pairs are exact to rounding; coal's GJK (cylinder, box-box, mesh) converges
    # to 1e-9 relative, which central differences with h = 1e-6 see as ~1e-5 noise.
    batched_pairs = scene_model._plan.pair_kind != 3
    tol = np.where(batched_pairs, 1e-7, 1e-4)[None, :]
    bad = [(k, prox.names[p], float(err[k, p])) for k, p in zip(*np.nonzero(stable & (err > tol)))]
    assert not bad
    assert (stable & batched_pairs[None]).sum() > 200  # the batched pairs were compared


def test_compute_knots_accepts_states_arrays_and_knot_batches(robot: Robot, kin: Kinematics,
                                                              scene_model: ProximityModel
                                                              ) -> None:
    rng = np.random.default_rng(17)
    Q = np.array([_near_scene_q(robot, rng) for _ in range(3)])

    class Knots:  # what taskspace's KnotStates offers: a q attribute (K, nv)
        q = Q

    a = scene_model.compute_knots(Q, within=0.05)
    b = scene_model.compute_knots([kin.state(q) for q in Q], within=0.05)
    c = scene_model.compute_knots(Knots(), within=0.05)
    for other in (b, c):
        np.testing.assert_array_equal(a.distance, other.distance)
        np.testing.assert_array_equal(a.gradient, other.gradient)
    assert scene_model.compute_knots(Q, gradients=False).gradient is None


def test_compute_knots_refuses_bad_input(robot: Robot, scene_model: ProximityModel) -> None:
    with pytest.raises(InputError, match="knots"):
        scene_model.compute_knots(np.zeros((3, robot.nq + 1)))
    with pytest.raises(InputError, match="knots"):
        scene_model.compute_knots(np.full((2, robot.nq), np.nan))
    with pytest.raises(InputError, match="knots"):
        scene_model.compute_knots(np.zeros((0, robot.nq)))
    with pytest.raises(InputError, match="within"):
        scene_model.compute_knots(np.zeros((1, robot.nq)), within=float("inf"))
    with pytest.raises(InputError, match="within"):
        scene_model.compute_knots(np.zeros((1, robot.nq)), within="3 cm")
