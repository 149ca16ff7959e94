"""Force closure and the Ferrari-Canny epsilon (robot/quality.py) on configurations with known
answers, and against an independent computation of the hull's nearest facet (linear programs,
no Qhull)."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from scipy.optimize import linprog
from scipy.spatial.transform import Rotation

from uagrasp.errors import InputError
from uagrasp.robot import Box, Sphere, World, WorldObject, pose
from uagrasp.robot.quality import (
    DEFAULT_EDGES,
    DEFAULT_MU,
    contact_wrenches,
    contacts_quality,
    grasp_quality,
    object_quality,
    object_radius,
)

R = 0.05  # sphere radius, m
TETRAHEDRON = np.array([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]]) / math.sqrt(3)
EQUATOR = np.array([[math.cos(a), math.sin(a), 0.0] for a in 2 * np.pi * np.arange(3) / 3])


def on_sphere(directions: np.ndarray, center=(0.0, 0.0, 0.0)) -> tuple[np.ndarray, np.ndarray]:
    """Contact points on a sphere of radius R about ``center`` and their outward normals."""
    n = np.asarray(directions, dtype=float)
    n = n / np.linalg.norm(n, axis=1, keepdims=True)
    return np.asarray(center) + R * n, n


def _ray_exit(W: np.ndarray, u: np.ndarray) -> tuple[float, np.ndarray]:
    """How far the ray t u (u a unit 6-vector) runs inside conv(W), by a linear program
    (max t: W^T lam = t u, sum lam = 1, lam >= 0), and the unit normal of the facet it leaves
    through (from the LP's duals: the supporting hyperplane y . w <= h)."""
    k = len(W)
    A = np.vstack([np.c_[W.T, -u], np.r_[np.ones(k), 0.0]])
    res = linprog(np.r_[np.zeros(k), -1.0], A_eq=A, b_eq=np.r_[np.zeros(6), 1.0],
                  bounds=[(0, None)] * k + [(None, None)], method="highs")
    assert res.status == 0
    y = res.eqlin.marginals[:6]  # up to sign and scale
    return -float(res.fun), y / np.linalg.norm(y) * np.sign(y @ u)


def lp_nearest_facet(W: np.ndarray, rng: np.random.Generator, starts: int = 30) -> float:
    """The least distance from the origin to a supporting facet of conv(W) found without Qhull.

    From a random direction u, the facet the ray leaves through has a distance h = max_i a . w_i
    (a its unit normal) that bounds epsilon from above; walking u <- a never increases h (the
    next exit lies at r(a) <= h, on a facet nearer along a). The least h over the walks is
    epsilon when a walk reaches the nearest facet, and never below it."""
    best = np.inf
    for _ in range(starts):
        u = rng.normal(size=6)
        u /= np.linalg.norm(u)
        for _ in range(25):
            _, a = _ray_exit(W, u)
            best = min(best, float(np.max(W @ a)))
            if np.allclose(a, u, atol=1e-9):
                break
            u = a
    return best


def test_two_antipodal_point_contacts_are_not_force_closure() -> None:
    """Nothing resists a torque about the line through two point contacts: rank 5."""
    p, n = on_sphere(np.array([[0, 0, 1.0], [0, 0, -1.0]]))
    q = grasp_quality(p, n, np.zeros(3), R, mu=0.8)
    assert not q.force_closure and q.epsilon == 0.0 and q.rank == 5
    assert q.wrenches.shape == (2 * DEFAULT_EDGES, 6)


@pytest.mark.parametrize("directions", [TETRAHEDRON, EQUATOR], ids=["four", "three"])
def test_well_spread_contacts_on_a_sphere_are_force_closure(directions: np.ndarray) -> None:
    p, n = on_sphere(directions)
    q = grasp_quality(p, n, np.zeros(3), R, mu=0.5)
    assert q.force_closure and q.epsilon > 0.01 and q.rank == 6


def test_epsilon_grows_with_mu_and_vanishes_without_friction() -> None:
    p, n = on_sphere(TETRAHEDRON)
    eps = [grasp_quality(p, n, np.zeros(3), R, mu=mu).epsilon for mu in (0.2, 0.4, 0.6, 0.8)]
    assert all(b > a for a, b in itertools.pairwise(eps)), eps
    # frictionless forces through the centre give no torque at all
    q0 = grasp_quality(p, n, np.zeros(3), R, mu=0.0)
    assert not q0.force_closure and q0.epsilon == 0.0 and q0.wrenches.shape == (4, 6)


def test_contacts_all_on_one_face_are_not_force_closure() -> None:
    box = WorldObject("object", Box((0.1, 0.1, 0.1)), np.eye(4))
    pts = np.array([[x, y, 0.05] for x in (-0.04, 0.04) for y in (-0.04, 0.04)])
    q = object_quality(box, pts, box.normals(pts), mu=1.0)
    assert not q.force_closure and q.epsilon == 0.0  # nothing pulls the box up


@pytest.mark.parametrize("k", [0, 1])
def test_too_few_wrenches_are_not_force_closure(k: int) -> None:
    p, n = on_sphere(np.array([[1.0, 0, 0]]))
    q = grasp_quality(p[:k], n[:k], np.zeros(3), R, mu=0.0)
    assert not q.force_closure and q.epsilon == 0.0


def test_a_planar_wrench_set_gives_no_exception() -> None:
    """Contacts on the equator with frictionless normals: forces in one plane, no torque."""
    dirs = np.array([[math.cos(a), math.sin(a), 0.0] for a in np.linspace(0, 2 * np.pi, 9)[:-1]])
    p, n = on_sphere(dirs)
    q = grasp_quality(p, n, np.zeros(3), R, mu=0.0)
    assert not q.force_closure and q.epsilon == 0.0 and q.rank == 2


def test_epsilon_is_invariant_to_a_rigid_motion() -> None:
    rng = np.random.default_rng(4)
    p, n = on_sphere(TETRAHEDRON + 0.2 * rng.normal(size=(4, 3)))
    c = np.array([0.004, -0.003, 0.002])  # a centre off the sphere's
    base = grasp_quality(p, n, c, R, mu=0.5)
    assert base.force_closure
    for seed in range(3):
        rot = Rotation.random(random_state=seed).as_matrix()
        t = np.random.default_rng(seed).normal(size=3)
        moved = grasp_quality(p @ rot.T + t, n @ rot.T, rot @ c + t, R, mu=0.5)
        assert moved.force_closure
        assert moved.epsilon == pytest.approx(base.epsilon, rel=1e-9, abs=1e-12)


def test_torque_scale_matters_only_for_torques() -> None:
    p, n = on_sphere(TETRAHEDRON)
    W1 = contact_wrenches(p, n, np.zeros(3), R)
    W2 = contact_wrenches(p, n, np.zeros(3), 2 * R)
    assert np.allclose(W1[:, :3], W2[:, :3]) and np.allclose(W1[:, 3:], 2 * W2[:, 3:])
    # each edge: unit normal component, tangential part mu (the L1 grasp's primitives)
    inward = np.repeat(-n, DEFAULT_EDGES, axis=0)
    assert np.allclose(np.sum(W1[:, :3] * inward, axis=1), 1.0)
    tangential = W1[:, :3] - inward
    assert np.allclose(np.linalg.norm(tangential, axis=1), DEFAULT_MU)


@pytest.mark.parametrize("case", ["tetrahedron", "cube faces", "random"])
def test_epsilon_equals_an_independent_lp_computation(case: str) -> None:
    """The ray along the reported weakest direction leaves the hull exactly at epsilon (so a
    facet lies there), and no facet found by the LP walks lies nearer; for the symmetric sets
    the walks reach the nearest facet itself."""
    rng = np.random.default_rng(11)
    if case == "cube faces":  # six contacts at the face centres of a cube
        dirs = np.vstack([np.eye(3), -np.eye(3)])
        p, n = dirs * R, dirs
    elif case == "random":
        p, n = on_sphere(rng.normal(size=(5, 3)))
    else:
        p, n = on_sphere(TETRAHEDRON)
    q = grasp_quality(p, n, np.zeros(3), R, mu=0.5)
    assert q.force_closure and q.weakest is not None
    exit_at, facet = _ray_exit(q.wrenches, q.weakest)
    assert exit_at == pytest.approx(q.epsilon, rel=1e-7)
    assert np.allclose(facet, q.weakest, atol=1e-6)
    walked = lp_nearest_facet(q.wrenches, rng)
    assert walked >= q.epsilon * (1 - 1e-7)
    assert walked == pytest.approx(q.epsilon, rel=1e-6 if case != "random" else 0.02)


def test_the_symmetric_six_contact_value_by_hand() -> None:
    """Six contacts at the face centres of a cube of half side 1 (the torque scale 1), mu = 1,
    4 cone edges: on these normals (no tangent toward the others' centroid, none away from the
    centre) the edges lie along the cube's axes, so each of the 24 wrenches has force
    n_k + s e_j (j != k, s = +-1) and torque p_k x s e_j = a unit axis vector +-e_l: the six
    torques +-e_x, +-e_y, +-e_z, each four times. Along a pure torque direction (0, t), |t| = 1,
    the hull reaches max_l |t_l|, least at the cube's diagonals: 1 / sqrt(3). So epsilon
    <= 1 / sqrt(3); the hull says it is exactly that (the forces make no direction weaker),
    and the LP walks find no nearer facet."""
    dirs = np.vstack([np.eye(3), -np.eye(3)])
    q = grasp_quality(dirs, dirs, np.zeros(3), 1.0, mu=1.0, edges=4)
    torques = q.wrenches[:, 3:]
    assert np.allclose(np.sort(np.abs(torques), axis=1), [0.0, 0.0, 1.0])
    assert q.force_closure and q.epsilon == pytest.approx(1.0 / math.sqrt(3.0), rel=1e-12)
    assert np.allclose(np.abs(q.weakest), [0, 0, 0, *([1.0 / math.sqrt(3.0)] * 3)], atol=1e-9)
    assert lp_nearest_facet(q.wrenches, np.random.default_rng(0)) == pytest.approx(
        q.epsilon, rel=1e-6)


def test_quality_of_close_contacts_on_the_true_object() -> None:
    """Through World.close's contacts: a sphere pinched by the SDH's three fingers."""
    from uagrasp.robots import load_robot

    robot = load_robot("schunk_sdh")
    import pinocchio as pin

    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, robot.home)
    center = data.oMf[robot.frame_id(robot.hand.palm_center)].translation
    ball = WorldObject("object", Sphere(0.02), pose(center))
    motion = World(robot, ball, table=None).close(robot.home)
    assert motion.finger_stops == ("object",) * 3
    q = contacts_quality(ball, motion.contacts)
    assert q.force_closure and q.epsilon > 0
    assert object_radius(ball) == pytest.approx(0.02, rel=1e-3)


@pytest.mark.parametrize("kwargs, name", [
    ({"points": np.full((3, 3), np.nan)}, "points"),
    ({"normals": np.zeros((2, 3))}, "normals"),
    ({"normals": np.zeros((3, 3))}, "normals"),
    ({"mu": -0.1}, "mu"), ({"mu": math.inf}, "mu"),
    ({"torque_scale": 0.0}, "torque_scale"), ({"edges": 2}, "edges"),
    ({"edges": 4.5}, "edges"), ({"center": [0.0, 0.0]}, "center")])
def test_bad_input_is_refused_naming_it(kwargs: dict, name: str) -> None:
    p, n = on_sphere(EQUATOR)
    args = {"points": p, "normals": n, "center": np.zeros(3), "torque_scale": R, **kwargs}
    with pytest.raises(InputError, match=name):
        grasp_quality(**args)
