"""ProximityModel: signed distances, witness points, normals and dd/dq.

Gradients are checked against central differences of ``ProximityModel.distances`` for
robot-vs-table pairs and every self pair (finger-finger pairs go through the mimic knuckle).
Distances are checked against an analytic reference (capsule / box vs a half-space).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
import trimesh
from robot_helpers import body_transforms, flex_hand, reference_proximities

from uagrasp.robot import (
    Kinematics,
    MeshShape,
    ProximityModel,
    Robot,
    Sphere,
    WorldObject,
    default_table,
    pose,
)
from uagrasp.robots import load_robot

H = 1e-6
# A witness point moving faster than this (m per rad) between q - h and q + h has switched
# feature (a non-smooth point of d(q)); smooth pairs stay below ~3 m/rad on this robot.
STABLE_WITNESS_RATE = 20.0


def _hand_config(robot: Robot, rng: np.random.Generator) -> np.ndarray:
    """Random arm, knuckle near pi/2 and fingers flexed: finger-finger pairs come close."""
    return flex_hand(robot, robot.random_q(rng, margin=0.02), rng)


@pytest.fixture(scope="module")
def model(robot: Robot) -> ProximityModel:
    return ProximityModel(robot, [default_table()], self_pairs=robot.self_pairs)


@pytest.mark.parametrize("seed,kind", [(31, "random"), (32, "random"), (33, "random"),
                                       (34, "hand"), (35, "hand"), (36, "hand")])
def test_distance_gradients_match_central_differences(robot: Robot, kin: Kinematics,
                                                      model: ProximityModel, seed: int,
                                                      kind: str) -> None:
    rng = np.random.default_rng(seed)
    q = robot.random_q(rng, margin=0.02) if kind == "random" else _hand_config(robot, rng)
    prox = model.compute(kin.state(q))
    assert prox.gradient.shape == (model.size, robot.nv)
    n_table = sum(name.endswith("|table") for name in prox.names)
    assert n_table == sum(b.joint_id != 0 for b in robot.bodies)
    assert model.size == n_table + len(robot.self_pairs)

    G = np.zeros((model.size, robot.nv))
    witness_rate = np.zeros(model.size)
    for k in range(robot.nv):
        e = np.zeros(robot.nv)
        e[k] = H
        plus = model.witnesses(pin.integrate(robot.model, q, e))
        minus = model.witnesses(pin.integrate(robot.model, q, -e))
        G[:, k] = (plus.distance - minus.distance) / (2 * H)
        for a, b in ((plus.point_robot, minus.point_robot), (plus.point_other, minus.point_other)):
            witness_rate = np.maximum(witness_rate, np.linalg.norm(a - b, axis=1) / (2 * H))
    stable = witness_rate < STABLE_WITNESS_RATE
    assert stable.mean() >= 0.95, [n for n, s in zip(prox.names, stable) if not s]
    err = np.abs(G - prox.gradient).max(axis=1)
    bad = [(prox.names[i], float(err[i])) for i in np.flatnonzero(stable & (err > 1e-6))]
    assert not bad
    if kind == "hand":  # the mimic finger's self pairs were among those compared
        compared = {prox.names[i] for i in np.flatnonzero(stable)}
        assert "sdh_f1_distal_link_0|sdh_f2_distal_link_0" in compared
        assert "sdh_f2_distal_link_0|sdh_thumb_distal_link_0" in compared


@pytest.mark.parametrize("seed", [37, 38])
def test_witness_points_and_normals_are_consistent(robot: Robot, kin: Kinematics,
                                                   model: ProximityModel, seed: int) -> None:
    rng = np.random.default_rng(seed)
    for _ in range(3):
        q = _hand_config(robot, rng) if seed % 2 else robot.random_q(rng)
        prox = model.compute(kin.state(q))
        assert np.allclose(np.linalg.norm(prox.normal, axis=1), 1.0)
        # p_other = p_robot + d n, separated and penetrating alike.
        assert np.allclose(prox.point_other, prox.point_robot + prox.distance[:, None]
                           * prox.normal, atol=1e-9)
        # The same numbers from the cheap call (GJK converges to ~1e-10 m, not bit-exactly).
        assert np.allclose(model.distances(q), prox.distance, rtol=0, atol=1e-9)
        assert model.compute(kin.state(q), gradients=False).gradient is None


def test_distances_do_not_depend_on_the_previous_query(robot: Robot,
                                                        model: ProximityModel) -> None:
    """Same q, same numbers, whatever was asked before (GJK warm starts must not leak)."""
    rng = np.random.default_rng(39)
    qs = [robot.random_q(rng) for _ in range(8)]
    reference = [ProximityModel(robot, [default_table()], self_pairs=robot.self_pairs)
                 .distances(q) for q in qs]
    for _ in range(3):
        for i in rng.permutation(len(qs)):
            assert np.allclose(model.distances(qs[i]), reference[i], rtol=0, atol=1e-9)


def _lowest_point(robot: Robot, q: np.ndarray, k: int) -> tuple[float, np.ndarray]:
    """Lowest z of body k (analytic: capsule segment - radius, box corners) and its xy."""
    body = robot.bodies[k]
    T = body_transforms(robot, q)[k]
    if body.segment is not None:
        h = float(body.geometry.halfLength)
        pts = np.array([[0, 0, -h], [0, 0, h]]) @ T[:3, :3].T + T[:3, 3]
        return float(pts[:, 2].min() - body.radius), pts
    hs = np.asarray(body.geometry.halfSide)
    pts = np.array([hs * (2 * np.array(s) - 1) for s in np.ndindex(2, 2, 2)]) @ T[:3, :3].T \
        + T[:3, 3]
    return float(pts[:, 2].min()), pts


def test_table_distance_is_signed_height_above_the_top(robot: Robot) -> None:
    """Against a wide table, a body near its top is at (lowest z - top), also when it dips in."""
    rng = np.random.default_rng(40)
    moving = [k for k, b in enumerate(robot.bodies) if b.joint_id != 0]
    checked = penetrating = 0
    for _ in range(12):
        q = robot.random_q(rng)
        k = int(rng.choice(moving))
        z, _ = _lowest_point(robot, q, k)
        top = z + rng.uniform(-0.008, 0.02)  # the table top cuts or nearly touches body k
        table = default_table(top=top, center=(0.0, -0.3), size=(4.0, 4.0), thickness=0.4)
        prox = ProximityModel(robot, [table]).witnesses(q)
        for p, b in enumerate(prox.body):
            zb, pts = _lowest_point(robot, q, int(b))
            if not (top - 0.01 < zb < top + 0.2):  # shallow: the top face is the nearest feature
                continue
            assert np.all(np.abs(pts[:, :2] - [0.0, -0.3]) < 1.9)
            assert prox.distance[p] == pytest.approx(zb - top, abs=1e-7), prox.names[p]
            assert np.allclose(prox.normal[p], [0, 0, -1], atol=1e-6)  # body -> table: down
            checked += 1
            penetrating += zb < top
    assert checked >= 12 and penetrating >= 3


@pytest.mark.parametrize("seed", [41, 42])
def test_within_reads_only_the_near_pairs_and_matches_the_full_call(robot: Robot, kin: Kinematics,
                                                                     model: ProximityModel,
                                                                     seed: int) -> None:
    """compute(within=w): the pairs closer than w are exactly the full call's, the others have
    their distance but NaN witnesses and zero gradient rows (a hinge needs no more)."""
    q = _hand_config(robot, np.random.default_rng(seed))
    state = kin.state(q)
    full = model.compute(state)
    w = float(np.quantile(full.distance, 0.3))  # about a third of the pairs are near
    part = model.compute(state, within=w)
    near = full.distance < w
    assert 0 < near.sum() < model.size
    # (not bit-equal: coal's GJK warm-starts from the previous call)
    np.testing.assert_allclose(part.distance, full.distance, rtol=0, atol=1e-12)
    for name in ("point_robot", "point_other", "normal", "gradient"):
        np.testing.assert_allclose(getattr(part, name)[near], getattr(full, name)[near],
                                   rtol=0, atol=1e-7)  # GJK tolerance 1e-9, relative
    assert np.all(np.isnan(part.point_robot[~near])) and np.all(np.isnan(part.normal[~near]))
    assert np.all(part.gradient[~near] == 0.0)


# --- compute() against the per-pair reference, on every preset ----------------------------

def _scene(robot: Robot, kin: Kinematics) -> list[WorldObject]:
    """The table, a sphere and a closed mesh near the hand at home (the mesh's exact BVH pairs
    and its hull broad phase, both), in the robot's workspace."""
    hand = kin.state(robot.home).positions[kin.frame_names.index(robot.hand.wrist)]
    ball = MeshShape(trimesh.creation.icosphere(subdivisions=2, radius=0.05), "ball-mesh")
    return [default_table(), WorldObject("sphere", Sphere(0.04), pose(hand + [0.0, 0.0, 0.12])),
            WorldObject("mesh", ball, pose(hand + [0.0, 0.13, 0.0]))]


@pytest.mark.parametrize("name", ["schunk_sdh", "panda", "panda_allegro"])
def test_compute_equals_the_per_pair_reference(name: str) -> None:
    """compute() reads two witnesses per pair and forms dd/dq from one wrench product: it must
    equal the pair-by-pair reference (three reads, point Jacobians), self pairs, static
    objects and mesh broad phase alike, and with ``within``."""
    robot = load_robot(name)
    kin = Kinematics(robot)
    model = ProximityModel(robot, _scene(robot, kin), self_pairs=robot.self_pairs)
    rng = np.random.default_rng(43)
    penetrating = 0
    for k in range(6):
        q = robot.home if k == 0 else robot.random_q(rng, margin=0.02)
        state = kin.state(q)
        full, ref = model.compute(state), reference_proximities(model, state)
        for field in ("distance", "point_robot", "point_other", "normal", "gradient"):
            np.testing.assert_allclose(getattr(full, field), getattr(ref, field), rtol=0,
                                       atol=1e-12, err_msg=field)
        penetrating += int(np.sum(full.distance < 0))
        w = float(np.quantile(full.distance, 0.4))
        part = model.compute(state, within=w)
        near = full.distance < w
        np.testing.assert_array_equal(part.distance, full.distance)
        for field in ("point_robot", "point_other", "normal", "gradient"):
            np.testing.assert_allclose(getattr(part, field)[near], getattr(full, field)[near],
                                       rtol=0, atol=1e-12, err_msg=field)
        assert np.all(np.isnan(part.point_other[~near])) and np.all(part.gradient[~near] == 0)
        assert model.compute(state, gradients=False).gradient is None
    assert penetrating > 0  # random postures: some self pairs overlap


def _table_cases(robot: Robot, q: np.ndarray, k: int) -> dict[str, WorldObject]:
    """Tables placed against body k at q: under it, cutting into it by 5 mm, and with its edge
    under the body's middle (the nearest table point on the edge)."""
    T = body_transforms(robot, q)[k]
    body = robot.bodies[k]
    if hasattr(body.geometry, "points"):
        local = np.asarray(body.geometry.points())
    else:
        local = np.array([np.asarray(body.geometry.halfSide) * (2 * np.array(s) - 1)
                          for s in np.ndindex(2, 2, 2)])
    V = local @ T[:3, :3].T + T[:3, 3]
    low, mid = float(V[:, 2].min()), V.mean(axis=0)
    size = (0.8, 0.8)
    return {"under": default_table(top=low - 0.01, center=tuple(mid[:2]), size=size),
            "cutting": default_table(top=low + 0.005, center=tuple(mid[:2]), size=size),
            "edge": default_table(top=low - 0.004, center=(mid[0], mid[1] - 0.4), size=size)}


@pytest.mark.parametrize("seed", [44, 45])
def test_table_over_under_and_at_the_edge_of_a_link(seed: int) -> None:
    """A Panda link (a convex hull) above a table, cutting into it, and over its edge: compute()
    equals the reference, p_b = p_a + d n, and dd/dq matches central differences."""
    robot = load_robot("panda")
    kin = Kinematics(robot)
    rng = np.random.default_rng(seed)
    q = robot.random_q(rng, margin=0.05)
    hulls = [k for k, b in enumerate(robot.bodies) if b.joint_id > 2
             and hasattr(b.geometry, "points")]
    k = int(rng.choice(hulls))
    for case, table in _table_cases(robot, q, k).items():
        model = ProximityModel(robot, [table], bodies=[k])
        state = kin.state(q)
        prox, ref = model.compute(state), reference_proximities(model, state)
        np.testing.assert_allclose(prox.distance, ref.distance, rtol=0, atol=1e-12)
        np.testing.assert_allclose(prox.gradient, ref.gradient, rtol=0, atol=1e-12)
        np.testing.assert_allclose(prox.point_other, prox.point_robot
                                   + prox.distance[:, None] * prox.normal, rtol=0, atol=1e-12)
        assert (prox.distance[0] < 0) == (case == "cutting"), (case, prox.distance)
        G = np.zeros(robot.nv)
        for j in range(robot.nv):
            e = np.zeros(robot.nv)
            e[j] = H
            G[j] = (model.distances(pin.integrate(robot.model, q, e))[0]
                    - model.distances(pin.integrate(robot.model, q, -e))[0]) / (2 * H)
        np.testing.assert_allclose(prox.gradient[0], G, rtol=0, atol=1e-6, err_msg=case)
