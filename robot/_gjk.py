"""Compiled distances of convex pairs (GJK): boxes, convex hulls, spheres and capsules.

``ProximityModel.compute_knots`` evaluates capsule-capsule and capsule-box pairs in closed form
(robot/_jit.py); every other pair of convex members (box-box, a convex hull against a box, a
sphere, a capsule or another hull: the Panda + Allegro's fingers and arm) used to go through
coal knot by knot, one Python call per (knot, pair). Here they are computed over all knots in
one call by the Gilbert-Johnson-Keerthi algorithm (Gilbert, Johnson and Keerthi 1988) on the
members' cores: a segment (capsule, sphere: its radius is added afterwards), a box, or the
vertices of a hull. For polytopes GJK ends at the exact closest simplex, so the distance is
that of coal to its GJK tolerance (the tests check 1e-9 m).

Pairs whose cores touch or overlap (penetration) are not computed here: they are flagged and
go through coal's EPA, as before. Where the closest points are not unique (two parallel faces),
GJK returns one valid pair of witnesses, as coal does, not necessarily coal's.

Conventions as in robot/_jit.py: a is the robot body, b the other member, n the unit normal
from a to b, p_b = p_a + d n, world frame, metres.
"""

from __future__ import annotations

import math

import numpy as np

from uagrasp.kernels import jit, register_warm_up

# Member cores (knot_plan's ``core``): a segment (capsule, sphere), a box, a hull's vertices.
SEGMENT, BOX, HULL = 0, 1, 2
_TOL = 1e-13  # relative gap |v|^2 - v.w <= tol |v|^2: the distance to ~1e-13 of itself
_TOUCH = 1e-24  # m^2: cores nearer than 1e-12 m count as touching (penetration: coal's EPA)
_ITERATIONS = 64
_FACES = np.array([[0, 1, 2, 3], [0, 2, 3, 1], [0, 3, 1, 2], [1, 3, 2, 0]], dtype=np.int64)


@jit
def _support(core, F, ends, half, verts, graph, lo, hi, start, d0, d1, d2, out):
    """The world point of a member's core farthest along (d0, d1, d2), into out; returns the
    hull vertex it is (``start`` for other cores).

    F (4, 4): the core's world pose (box, hull); ends (2, 3): a segment's world ends; half:
    a box's half extents; verts[lo:hi]: a hull's vertices in its own frame, graph their
    neighbours (vertex v's are graph[graph[v]:graph[v + 1]]): from ``start`` (the vertex of
    the last call) the search climbs to a neighbour farther along d until none is, which on a
    convex polytope is the farthest vertex (a few steps where a full scan reads them all).
    A hull without neighbours (its triangulation failed) is scanned."""
    if core == SEGMENT:
        s0 = ends[0, 0] * d0 + ends[0, 1] * d1 + ends[0, 2] * d2
        s1 = ends[1, 0] * d0 + ends[1, 1] * d1 + ends[1, 2] * d2
        e = 0 if s0 >= s1 else 1
        for i in range(3):
            out[i] = ends[e, i]
        return start
    # The direction in the core's frame.
    l0 = F[0, 0] * d0 + F[1, 0] * d1 + F[2, 0] * d2
    l1 = F[0, 1] * d0 + F[1, 1] * d1 + F[2, 1] * d2
    l2 = F[0, 2] * d0 + F[1, 2] * d1 + F[2, 2] * d2
    best = start
    if core == BOX:
        x0 = half[0] if l0 >= 0.0 else -half[0]
        x1 = half[1] if l1 >= 0.0 else -half[1]
        x2 = half[2] if l2 >= 0.0 else -half[2]
    else:
        top = verts[best, 0] * l0 + verts[best, 1] * l1 + verts[best, 2] * l2
        if graph[best] == graph[best + 1]:  # no neighbours: every vertex
            for v in range(lo, hi):
                sv = verts[v, 0] * l0 + verts[v, 1] * l1 + verts[v, 2] * l2
                if sv > top:
                    best, top = v, sv
        else:
            climbing = True
            while climbing:
                climbing = False
                for e in range(graph[best], graph[best + 1]):
                    v = graph[e]
                    sv = verts[v, 0] * l0 + verts[v, 1] * l1 + verts[v, 2] * l2
                    if sv > top:
                        best, top, climbing = v, sv, True
        x0, x1, x2 = verts[best, 0], verts[best, 1], verts[best, 2]
    for i in range(3):
        out[i] = F[i, 0] * x0 + F[i, 1] * x1 + F[i, 2] * x2 + F[i, 3]
    return best


@jit
def _segment(W, i, j, lam):
    """The point of the segment W_i W_j nearest the origin: lam_i, lam_j into lam; returns
    |v|^2."""
    e0, e1, e2 = W[j, 0] - W[i, 0], W[j, 1] - W[i, 1], W[j, 2] - W[i, 2]
    ee = e0 * e0 + e1 * e1 + e2 * e2
    t = -(W[i, 0] * e0 + W[i, 1] * e1 + W[i, 2] * e2) / ee if ee > 0.0 else 0.0
    t = min(max(t, 0.0), 1.0)
    v0, v1, v2 = W[i, 0] + t * e0, W[i, 1] + t * e1, W[i, 2] + t * e2
    lam[i], lam[j] = 1.0 - t, t
    return v0 * v0 + v1 * v1 + v2 * v2


@jit
def _triangle(W, a, b, c, lam):
    """The point of the triangle W_a W_b W_c nearest the origin, by its Voronoi regions
    (Ericson, Real-Time Collision Detection, 5.1.5): lam_a, lam_b, lam_c into lam; returns
    |v|^2. Written with one exit per region kind and no helper calls but _segment: numba's
    compile time grows with both."""
    ab0, ab1, ab2 = W[b, 0] - W[a, 0], W[b, 1] - W[a, 1], W[b, 2] - W[a, 2]
    ac0, ac1, ac2 = W[c, 0] - W[a, 0], W[c, 1] - W[a, 1], W[c, 2] - W[a, 2]
    d1 = -(W[a, 0] * ab0 + W[a, 1] * ab1 + W[a, 2] * ab2)
    d2 = -(W[a, 0] * ac0 + W[a, 1] * ac1 + W[a, 2] * ac2)
    d3 = -(W[b, 0] * ab0 + W[b, 1] * ab1 + W[b, 2] * ab2)
    d4 = -(W[b, 0] * ac0 + W[b, 1] * ac1 + W[b, 2] * ac2)
    d5 = -(W[c, 0] * ab0 + W[c, 1] * ab1 + W[c, 2] * ab2)
    d6 = -(W[c, 0] * ac0 + W[c, 1] * ac1 + W[c, 2] * ac2)
    va, vb, vc = d3 * d6 - d5 * d4, d5 * d2 - d1 * d6, d1 * d4 - d3 * d2
    lam[a] = lam[b] = lam[c] = 0.0
    # A vertex region (the nearest vertex), an edge region (the edge's nearest point), else
    # the face. Vertex regions first: their tests are exact where the edge tests divide.
    if d1 <= 0.0 and d2 <= 0.0:
        v = a
    elif d3 >= 0.0 and d4 <= d3:
        v = b
    elif d6 >= 0.0 and d5 <= d6:
        v = c
    else:
        v = -1
    if v >= 0:
        lam[v] = 1.0
        return W[v, 0] * W[v, 0] + W[v, 1] * W[v, 1] + W[v, 2] * W[v, 2]
    total = va + vb + vc
    if vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0:
        return _segment(W, a, b, lam)
    if vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0:
        return _segment(W, a, c, lam)
    if va <= 0.0 and d4 - d3 >= 0.0 and d5 - d6 >= 0.0:
        return _segment(W, b, c, lam)
    if not total > 0.0:  # a degenerate (collinear) triangle: the nearest of its edges
        ab = _segment(W, a, b, lam)
        t_ab = lam[b]
        ac = _segment(W, a, c, lam)
        t_ac = lam[c]
        bc = _segment(W, b, c, lam)
        t_bc = lam[c]
        lam[a] = lam[b] = lam[c] = 0.0
        if ab <= ac and ab <= bc:
            lam[a], lam[b] = 1.0 - t_ab, t_ab
            return ab
        if ac <= bc:
            lam[a], lam[c] = 1.0 - t_ac, t_ac
            return ac
        lam[b], lam[c] = 1.0 - t_bc, t_bc
        return bc
    v1, v2 = vb / total, vc / total
    x0 = W[a, 0] + v1 * ab0 + v2 * ac0
    x1 = W[a, 1] + v1 * ab1 + v2 * ac1
    x2 = W[a, 2] + v1 * ab2 + v2 * ac2
    lam[a], lam[b], lam[c] = 1.0 - v1 - v2, v1, v2
    return x0 * x0 + x1 * x1 + x2 * x2


@jit
def _closest(W, size, lam, face):
    """The point of the simplex W[:size] (size <= 4) nearest the origin: its barycentric
    coordinates into lam[:size] (0 for the points it does not need); returns |v|^2, or -1.0
    when the origin lies inside the tetrahedron. face (4,): scratch."""
    # Indices read from _FACES, not written as literals: numba would compile _segment and
    # _triangle once more for every literal argument.
    a, b, c = _FACES[0, 0], _FACES[0, 1], _FACES[0, 2]  # 0, 1, 2
    if size == 1:
        lam[a] = 1.0
        return W[a, 0] * W[a, 0] + W[a, 1] * W[a, 1] + W[a, 2] * W[a, 2]
    if size == 2:
        return _segment(W, a, b, lam)
    if size == 3:
        return _triangle(W, a, b, c, lam)
    # A tetrahedron: the nearest point of the faces that the origin lies beyond (a flat
    # tetrahedron's faces are all candidates); none: the origin is inside.
    best = np.inf
    for f in range(4):
        a, b, c, d = _FACES[f, 0], _FACES[f, 1], _FACES[f, 2], _FACES[f, 3]
        ab0, ab1, ab2 = W[b, 0] - W[a, 0], W[b, 1] - W[a, 1], W[b, 2] - W[a, 2]
        ac0, ac1, ac2 = W[c, 0] - W[a, 0], W[c, 1] - W[a, 1], W[c, 2] - W[a, 2]
        n0, n1, n2 = ab1 * ac2 - ab2 * ac1, ab2 * ac0 - ab0 * ac2, ab0 * ac1 - ab1 * ac0
        sp = -(W[a, 0] * n0 + W[a, 1] * n1 + W[a, 2] * n2)
        sd = W[d, 0] * n0 + W[d, 1] * n1 + W[d, 2] * n2 + sp
        scale = (n0 * n0 + n1 * n1 + n2 * n2) * (ab0 * ab0 + ab1 * ab1 + ab2 * ab2
                                                 + ac0 * ac0 + ac1 * ac1 + ac2 * ac2)
        if not (sp * sd < 0.0 or sd * sd <= 1e-24 * scale):
            continue
        vv = _triangle(W, a, b, c, face)
        if vv < best:
            best = vv
            lam[a], lam[b], lam[c], lam[d] = face[a], face[b], face[c], 0.0
    return best if best < np.inf else -1.0


@jit
def _gjk(core_a, Fa, ea, ha, core_b, Fb, eb, hb, verts, graph, la, ua, lb, ub, stop, wa, wb, W,
         A, Bp, work):
    """The distance of two cores and their closest points wa, wb (world): returns (distance,
    True), (-1.0, True) when they touch or overlap, or (a lower bound >= stop, False) as soon
    as a separating plane shows the cores at least ``stop`` apart (the caller needs no more).
    Scratch: W, A, Bp (4, 3) per simplex point w = b - a and its a and b; work (5, 4)."""
    sa, sb, lam, fresh, face = work[0, :3], work[1, :3], work[2], work[3], work[4]
    # First direction: between the cores' reference points (a box's or hull's origin, a
    # segment's first end).
    ca0, ca1, ca2 = (ea[0, 0], ea[0, 1], ea[0, 2]) if core_a == SEGMENT \
        else (Fa[0, 3], Fa[1, 3], Fa[2, 3])
    cb0, cb1, cb2 = (eb[0, 0], eb[0, 1], eb[0, 2]) if core_b == SEGMENT \
        else (Fb[0, 3], Fb[1, 3], Fb[2, 3])
    v0, v1, v2 = cb0 - ca0, cb1 - ca1, cb2 - ca2
    if v0 * v0 + v1 * v1 + v2 * v2 == 0.0:
        v0 = 1.0
    size = 0
    vv = np.inf
    ia, ib = la, lb  # the hulls' climbs start at their first vertex, for every pair afresh
    for _ in range(_ITERATIONS):
        # w = s_B(-v) - s_A(v): the point of B - A farthest along -v.
        ia = _support(core_a, Fa, ea, ha, verts, graph, la, ua, ia, v0, v1, v2, sa)
        ib = _support(core_b, Fb, eb, hb, verts, graph, lb, ub, ib, -v0, -v1, -v2, sb)
        w0, w1, w2 = sb[0] - sa[0], sb[1] - sa[1], sb[2] - sa[2]
        vw = v0 * w0 + v1 * w1 + v2 * w2
        if vw > 0.0 and vw * vw >= stop * stop * (v0 * v0 + v1 * v1 + v2 * v2):
            # Every point x of B - A has v.x >= v.w: the plane proves the distance >= stop.
            return vw / math.sqrt(v0 * v0 + v1 * v1 + v2 * v2), False
        if size > 0 and vv - vw <= _TOL * vv:
            break  # w adds nothing: v is the nearest point of B - A
        W[size, 0], W[size, 1], W[size, 2] = w0, w1, w2
        for i in range(3):
            A[size, i], Bp[size, i] = sa[i], sb[i]
        size += 1
        new_vv = _closest(W, size, fresh, face)
        if new_vv < 0.0 or new_vv <= _TOUCH:
            return -1.0, True
        if size > 1 and new_vv >= vv:
            size -= 1  # no progress (rounding): the last simplex is the answer
            break
        # Reduce the simplex to the points its nearest point needs, in place.
        new_size = 0
        for i in range(size):
            if fresh[i] > 0.0:
                lam[new_size] = fresh[i]
                for c in range(3):
                    W[new_size, c], A[new_size, c], Bp[new_size, c] = W[i, c], A[i, c], Bp[i, c]
                new_size += 1
        size, vv = new_size, new_vv
        v0 = v1 = v2 = 0.0
        for j in range(size):
            v0 += lam[j] * W[j, 0]
            v1 += lam[j] * W[j, 1]
            v2 += lam[j] * W[j, 2]
    for i in range(3):
        wa[i] = 0.0
        wb[i] = 0.0
        for j in range(size):
            wa[i] += lam[j] * A[j, i]
            wb[i] += lam[j] * Bp[j, i]
    return math.sqrt(vv), True


@jit
def _place(Tj, core, local, ends, F, e):
    """A member's core in the world at one knot: F = Tj local (box, hull), e = Tj ends
    (segment; an object's ends are already in the world, with Tj the identity)."""
    if core == SEGMENT:
        for c in range(2):
            for i in range(3):
                e[c, i] = (Tj[i, 0] * ends[c, 0] + Tj[i, 1] * ends[c, 1]
                           + Tj[i, 2] * ends[c, 2] + Tj[i, 3])
        return
    for i in range(4):
        for j in range(4):
            F[i, j] = (Tj[i, 0] * local[0, j] + Tj[i, 1] * local[1, j]
                       + Tj[i, 2] * local[2, j] + Tj[i, 3] * local[3, j])


@jit
def convex_rows(T, rows, pairs, core, joint, local, ends, radius, half, verts, vstart, graph,
                within, d, pa, pb, n, touch):
    """The convex pairs ``rows`` at every knot whose broad-phase bound in d (K, P) is below
    within (inf: all): their distances into d, witnesses and normals into pa, pb, n (K, P, 3)
    where nearer than within; touch (K, P) set where the cores touch or overlap (coal's EPA
    computes those). A pair that GJK shows to be at least within apart gets that tighter lower
    bound in d (as the broad phase's pairs do), not its exact distance.

    T (K, njoints, 4, 4): joint placements. Per member m (robot bodies, then objects): core[m]
    (SEGMENT, BOX, HULL), joint[m] (0 for objects), local[m] (4, 4) the box's or hull's pose in
    its joint frame (the world for objects), ends[m] (2, 3) a segment's ends (likewise),
    radius[m] (added to a segment core; 0 otherwise), half[m] a box's half extents, and a
    hull's vertices verts[vstart[m]:vstart[m + 1]] in its own frame, graph (``_support``)
    their neighbours."""
    K = T.shape[0]
    Fa = np.empty((4, 4))
    Fb = np.empty((4, 4))
    ea = np.empty((2, 3))
    eb = np.empty((2, 3))
    wa = np.empty(3)
    wb = np.empty(3)
    W = np.zeros((4, 3))
    A = np.zeros((4, 3))
    Bp = np.zeros((4, 3))
    work = np.zeros((5, 4))
    for k in range(K):
        for r in range(rows.shape[0]):
            p = rows[r]
            if not d[k, p] < within:
                continue
            a, b = pairs[p, 0], pairs[p, 1]
            _place(T[k, joint[a]], core[a], local[a], ends[a], Fa, ea)
            _place(T[k, joint[b]], core[b], local[b], ends[b], Fb, eb)
            rab = radius[a] + radius[b]
            dist, exact = _gjk(core[a], Fa, ea, half[a], core[b], Fb, eb, half[b], verts, graph,
                               vstart[a], vstart[a + 1], vstart[b], vstart[b + 1], within + rab,
                               wa, wb, W, A, Bp, work)
            if dist < 0.0:
                touch[k, p] = True
                continue
            gap = dist - rab
            d[k, p] = gap
            if exact and gap < within:
                for i in range(3):
                    u = (wb[i] - wa[i]) / dist
                    n[k, p, i] = u
                    pa[k, p, i] = wa[i] + radius[a] * u
                    pb[k, p, i] = wb[i] - radius[b] * u


def hull_graph(verts: np.ndarray, triangles: list[np.ndarray] | None = None) -> np.ndarray:
    """``_support``'s neighbour array for vertices (V, 3) of one or more hulls: graph[v] ..
    graph[v + 1] index graph's own tail, which lists v's neighbours (the edges of the hulls'
    triangles; ``triangles`` per hull (F, 3) in verts' numbering, default one hull of all
    verts by scipy's ConvexHull). A vertex without neighbours is scanned."""
    V = len(verts)
    if triangles is None:
        triangles = [_triangulate(verts)]
    nbrs: list[set[int]] = [set() for _ in range(V)]
    for tri in triangles:
        for a, b, c in np.asarray(tri, dtype=np.int64).reshape(-1, 3).tolist():
            nbrs[a].update((b, c))
            nbrs[b].update((a, c))
            nbrs[c].update((a, b))
    counts = np.array([len(x) for x in nbrs], dtype=np.int64)
    head = (V + 1) + np.concatenate([[0], np.cumsum(counts)])
    tail = [v for x in nbrs for v in sorted(x)]
    return np.concatenate([head, np.array(tail, dtype=np.int64)]).astype(np.int64)


def _triangulate(verts: np.ndarray) -> np.ndarray:
    """The hull's triangles (F, 3) by scipy's Qhull; none if the points are degenerate."""
    from scipy.spatial import ConvexHull, QhullError

    try:
        return np.asarray(ConvexHull(verts).simplices, dtype=np.int64)
    except (QhullError, ValueError):
        return np.zeros((0, 3), dtype=np.int64)


@register_warm_up
def _warm_up() -> None:
    """A box against a hull and a segment (a capsule) at one knot."""
    T = np.tile(np.eye(4), (1, 2, 1, 1))
    T[0, 1, 2, 3] = 0.5
    i64 = np.int64
    pairs = np.array([[0, 1], [0, 2]], dtype=i64)
    local = np.tile(np.eye(4), (3, 1, 1))
    verts = np.array([[0.0, 0.0, 0.0], [0.1, 0.0, 0.0], [0.0, 0.1, 0.0], [0.0, 0.0, 0.1]])
    d = np.zeros((1, 2))
    pa, pb, n = np.full((3, 1, 2, 3), np.nan)
    convex_rows(T, np.array([0, 1], dtype=i64), pairs, np.array([BOX, HULL, SEGMENT], dtype=i64),
                np.array([1, 0, 0], dtype=i64), local, np.zeros((3, 2, 3)), np.zeros(3),
                np.full((3, 3), 0.05), verts, np.array([0, 0, 4, 4], dtype=i64),
                hull_graph(verts), np.inf, d, pa, pb, n, np.zeros((1, 2), dtype=np.bool_))


__all__ = ["BOX", "HULL", "SEGMENT", "convex_rows", "hull_graph"]
