"""GJK on convex cores (robot/_gjk.py) against references with known answers.

A segment core with a radius is a capsule: against a box, GJK must give robot/batched.py's
closed-form capsule-box distance and witnesses to rounding. Box-box and convex-hull pairs in
generic poses (unique witnesses) must give coal's distance and witnesses to coal's GJK
tolerance. Overlapping cores are flagged for coal's EPA; a pair that GJK's separating plane
shows to be beyond ``within`` reports a lower bound, never more than the distance.
"""

from __future__ import annotations

import coal
import numpy as np
import pinocchio as pin
import pytest

from uagrasp import kernels
from uagrasp.robot import batched

pytestmark = pytest.mark.skipif(not kernels.HAVE_NUMBA, reason="numba is not installed")

GJK_TOLERANCE = 1e-9  # coal's (robot/proximity.py)


def _rotation(rng: np.random.Generator) -> np.ndarray:
    q = rng.normal(size=4)
    return pin.Quaternion(*(q / np.linalg.norm(q))).toRotationMatrix()


def _rows(members: list[dict], pairs: list[tuple[int, int]], within: float = np.inf):
    """convex_rows at one knot (every member in the world: joint 0, T the identity)."""
    from uagrasp.robot import _gjk

    M = len(members)
    core = np.array([m["core"] for m in members], dtype=np.int64)
    local = np.array([m.get("pose", np.eye(4)) for m in members])
    ends = np.array([m.get("ends", np.zeros((2, 3))) for m in members])
    radius = np.array([m.get("radius", 0.0) for m in members])
    half = np.array([m.get("half", np.zeros(3)) for m in members])
    verts = [m.get("verts", np.zeros((0, 3))) for m in members]
    vstart = np.concatenate([[0], np.cumsum([len(v) for v in verts])]).astype(np.int64)
    # Each hull's triangles (the support's climb), in the concatenated numbering.
    triangles = [_gjk._triangulate(v) + vstart[i] for i, v in enumerate(verts) if len(v)]
    all_verts = np.concatenate(verts) if sum(map(len, verts)) else np.zeros((0, 3))
    P = len(pairs)
    d = np.full((1, P), -np.inf)  # every row's broad-phase bound below within
    pa, pb, n = np.full((3, 1, P, 3), np.nan)
    touch = np.zeros((1, P), dtype=bool)
    _gjk.convex_rows(np.eye(4)[None, None], np.arange(P, dtype=np.int64),
                     np.array(pairs, dtype=np.int64), core, np.zeros(M, dtype=np.int64),
                     local, ends, radius, half, all_verts, vstart,
                     _gjk.hull_graph(all_verts, triangles), within, d, pa, pb, n, touch)
    return d[0], pa[0], pb[0], n[0], touch[0]


def _box(rng: np.random.Generator, spread: float = 0.3) -> dict:
    pose = np.eye(4)
    pose[:3, :3], pose[:3, 3] = _rotation(rng), rng.uniform(-spread, spread, 3)
    return {"core": 1, "pose": pose, "half": rng.uniform(0.02, 0.1, 3)}


def test_a_segment_core_with_a_radius_is_the_closed_form_capsule_box() -> None:
    rng = np.random.default_rng(1)
    members, pairs, caps = [], [], []
    for i in range(200):
        box = _box(rng, 0.2)
        a0 = rng.uniform(-0.3, 0.3, 3)
        cap = {"core": 0, "ends": np.array([a0, a0 + rng.uniform(-0.2, 0.2, 3)]),
               "radius": rng.uniform(0.0, 0.03)}
        members += [cap, box]
        pairs.append((2 * i, 2 * i + 1))
        caps.append((cap, box))
    d, pa, pb, n, touch = _rows(members, pairs)
    a0 = np.array([c["ends"][0] for c, _ in caps])
    a1 = np.array([c["ends"][1] for c, _ in caps])
    ref = batched.capsule_box(a0, a1, np.array([c["radius"] for c, _ in caps]),
                              np.array([b["pose"][:3, :3] for _, b in caps]),
                              np.array([b["pose"][:3, 3] for _, b in caps]),
                              np.array([b["half"] for _, b in caps]))
    ok = ~touch
    assert ok.sum() > 100 and touch.sum() > 0  # both kinds of rows occur
    np.testing.assert_allclose(d[ok], ref.distance[ok], rtol=0, atol=1e-12)
    np.testing.assert_allclose(pa[ok], ref.point_a[ok], rtol=0, atol=1e-9)
    np.testing.assert_allclose(pb[ok], ref.point_b[ok], rtol=0, atol=1e-9)
    np.testing.assert_allclose(n[ok], ref.normal[ok], rtol=0, atol=1e-9)
    # Touching cores are left to coal, whatever their radii: the closed form says so too.
    assert np.all(ref.distance[touch] <= np.array([c["radius"] for c, _ in caps])[touch] + 1e-12)


def _coal_pair(ga, Ma, gb, Mb) -> tuple[float, np.ndarray, np.ndarray]:
    result = coal.DistanceResult()
    request = coal.DistanceRequest()
    # ProximityModel's tolerances, both: coal's solver keeps state between calls, and a call
    # with another EPA tolerance moved a later capsule-box witness (tests/robot/test_batched.py)
    # by 1e-9 m.
    request.gjk_tolerance = request.epa_tolerance = 1e-9
    coal.distance(ga, coal.Transform3s(Ma[:3, :3], Ma[:3, 3]), gb,
                  coal.Transform3s(Mb[:3, :3], Mb[:3, 3]), request, result)
    return result.min_distance, np.array(result.getNearestPoint1()), \
        np.array(result.getNearestPoint2())


def _hull(rng: np.random.Generator, spread: float = 0.3) -> tuple[dict, object]:
    pts = rng.normal(size=(40, 3)) * rng.uniform(0.02, 0.08, 3)
    pose = np.eye(4)
    pose[:3, :3], pose[:3, 3] = _rotation(rng), rng.uniform(-spread, spread, 3)
    vec = coal.StdVec_Vec3s()
    vec.extend(np.asarray(p, dtype=float) for p in pts)
    hull = coal.Convex.convexHull(vec, False, "")
    verts = np.asarray(hull.points(), dtype=float)
    return {"core": 2, "pose": pose, "verts": verts}, hull


@pytest.mark.parametrize("kind", ["box-box", "hull-box", "hull-hull", "hull-sphere"])
def test_convex_pairs_equal_coal_in_generic_poses(kind: str) -> None:
    rng = np.random.default_rng({"box-box": 2, "hull-box": 3, "hull-hull": 4,
                                 "hull-sphere": 5}[kind])
    members, pairs, shapes = [], [], []
    for i in range(150):
        out = []
        for part in kind.split("-"):
            if part == "box":
                m = _box(rng)
                out.append((m, coal.Box(*(2 * m["half"])), m["pose"]))
            elif part == "hull":
                m, g = _hull(rng)
                out.append((m, g, m["pose"]))
            else:
                c, r = rng.uniform(-0.3, 0.3, 3), rng.uniform(0.005, 0.04)
                m = {"core": 0, "ends": np.array([c, c]), "radius": r}
                pose = np.eye(4)
                pose[:3, 3] = c
                out.append((m, coal.Sphere(r), pose))
        members += [out[0][0], out[1][0]]
        pairs.append((2 * i, 2 * i + 1))
        shapes.append(((out[0][1], out[0][2]), (out[1][1], out[1][2])))
    d, pa, pb, n, touch = _rows(members, pairs)
    separated = 0
    for i, ((ga, Ma), (gb, Mb)) in enumerate(shapes):
        dist, p1, p2 = _coal_pair(ga, Ma, gb, Mb)
        if touch[i]:
            assert dist < 1e-9  # flagged rows overlap (coal's EPA takes them)
            continue
        separated += 1
        assert d[i] == pytest.approx(dist, abs=GJK_TOLERANCE)
        np.testing.assert_allclose(pa[i], p1, rtol=0, atol=1e-6)
        np.testing.assert_allclose(pb[i], p2, rtol=0, atol=1e-6)
        np.testing.assert_allclose(pb[i], pa[i] + d[i] * n[i], rtol=0, atol=1e-12)
    assert separated > 50 and touch.sum() > 0


def test_beyond_within_a_pair_reports_a_lower_bound() -> None:
    rng = np.random.default_rng(6)
    members, pairs = [], []
    for i in range(200):
        members += [_box(rng, 0.3), _box(rng, 0.3)]
        pairs.append((2 * i, 2 * i + 1))
    exact = _rows(members, pairs)
    within = 0.1
    bound = _rows(members, pairs, within)
    ok = ~exact[4]
    near = exact[0] < within
    assert near[ok].sum() > 10 and (~near[ok]).sum() > 10
    # Near pairs: exact, with witnesses; far ones: within <= bound <= distance, no witnesses.
    np.testing.assert_allclose(bound[0][ok & near], exact[0][ok & near], rtol=0, atol=1e-12)
    far = ok & ~near
    assert np.all(bound[0][far] >= within) and np.all(bound[0][far] <= exact[0][far] + 1e-12)
    assert np.all(np.isnan(bound[1][far]))
