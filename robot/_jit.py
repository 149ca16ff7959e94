"""Compiled (numba) twins of the batched proximity path: ``ProximityModel.compute_knots``.

The numpy reference is robot/batched.py (capsule-capsule, capsule-box, their witnesses and
normals), robot/knot_plan.py (the bounding-volume broad phase) and ``ProximityModel._gradients``
(dd/dq = n^T (J_pb - J_pa) from the WORLD twist columns). Every formula below is that code's,
row by row and in the same order of cases, so that both paths agree to rounding (the tests
check 1e-10 relative); what changes is that one call covers every (knot, pair) row instead of
~100 numpy calls over arrays of a few hundred rows.

Conventions as in robot/batched.py: a is the capsule (or the robot body), b the other member,
n is the unit normal from a to b and p_b = p_a + d n, world frame, metres.
"""

from __future__ import annotations

import math

import numpy as np

from uagrasp.kernels import jit, register_warm_up

_PARALLEL = 1e-12  # robot/batched.py's
_AXIS = 1e-9  # robot/batched.py's

# Pair kinds (robot/knot_plan.py): 0 capsules, 1 capsule-box, 2 box-capsule, 3 coal, 4 convex
# (robot/_gjk.py).


@jit
def _clip01(x):
    return min(max(x, 0.0), 1.0)


@jit
def _cross(u0, u1, u2, v0, v1, v2):
    return u1 * v2 - u2 * v1, u2 * v0 - u0 * v2, u0 * v1 - u1 * v0


@jit
def _segment_parameters(p1, d1, p2, d2):
    """batched.segment_closest_parameters for one pair of segments (3-vectors)."""
    r0, r1, r2 = p1[0] - p2[0], p1[1] - p2[1], p1[2] - p2[2]
    a = d1[0] * d1[0] + d1[1] * d1[1] + d1[2] * d1[2]
    e = d2[0] * d2[0] + d2[1] * d2[1] + d2[2] * d2[2]
    b = d1[0] * d2[0] + d1[1] * d2[1] + d1[2] * d2[2]
    c = d1[0] * r0 + d1[1] * r1 + d1[2] * r2
    f = d2[0] * r0 + d2[1] * r1 + d2[2] * r2
    denom = a * e - b * b
    s = _clip01((b * f - c * e) / denom) if denom > _PARALLEL * a * e else 0.0
    t = _clip01((b * s + f) / e) if e > 0.0 else 0.0
    s = _clip01((b * t - c) / a) if a > 0.0 else 0.0
    return s, t


@jit
def _perpendicular(u, v, out):
    """batched._perpendicular: a unit vector perpendicular to u and v, into out."""
    w0, w1, w2 = _cross(u[0], u[1], u[2], v[0], v[1], v[2])
    nw = math.sqrt(w0 * w0 + w1 * w1 + w2 * w2)
    if nw > 0.0:
        out[0], out[1], out[2] = w0 / nw, w1 / nw, w2 / nw
        return
    base = u if math.sqrt(u[0] * u[0] + u[1] * u[1] + u[2] * u[2]) > 0.0 else v
    k = 0
    for i in range(1, 3):
        if abs(base[i]) < abs(base[k]):
            k = i
    e = np.zeros(3)
    e[k] = 1.0
    a0, a1, a2 = _cross(base[0], base[1], base[2], e[0], e[1], e[2])
    na = math.sqrt(a0 * a0 + a1 * a1 + a2 * a2)
    if na > 0.0:
        out[0], out[1], out[2] = a0 / na, a1 / na, a2 / na
    else:
        out[0], out[1], out[2] = 0.0, 0.0, 1.0


@jit
def _capsules(a0, a1, ra, b0, b1, rb, pa, pb, n, scratch):
    """batched.capsule_capsule for one pair: witnesses and normal into pa, pb, n; returns d.
    scratch: (2, 3) work space (the axes, for the rare perpendicular normal)."""
    da, db = scratch[0], scratch[1]
    for i in range(3):
        da[i] = a1[i] - a0[i]
        db[i] = b1[i] - b0[i]
    s, t = _segment_parameters(a0, da, b0, db)
    c0, c1, c2 = a0[0] + s * da[0], a0[1] + s * da[1], a0[2] + s * da[2]
    e0, e1, e2 = b0[0] + t * db[0], b0[1] + t * db[1], b0[2] + t * db[2]
    x0, x1, x2 = e0 - c0, e1 - c1, e2 - c2
    dist = math.sqrt(x0 * x0 + x1 * x1 + x2 * x2)
    if dist <= 0.0:
        _perpendicular(da, db, n)
    else:
        n[0], n[1], n[2] = x0 / dist, x1 / dist, x2 / dist
    pa[0], pa[1], pa[2] = c0 + ra * n[0], c1 + ra * n[1], c2 + ra * n[2]
    pb[0], pb[1], pb[2] = e0 - rb * n[0], e1 - rb * n[1], e2 - rb * n[2]
    return dist - ra - rb


@jit
def _box_parameter(x0, D, h):
    """batched._segment_box_parameter for one segment: (t, meets)."""
    lo = np.empty(3)
    hi = np.empty(3)
    brk = np.empty(8)
    brk[0], brk[1] = 0.0, 1.0
    for i in range(3):
        if D[i] != 0.0:
            ta = (-h[i] - x0[i]) / D[i]
            tb = (h[i] - x0[i]) / D[i]
            lo[i], hi[i] = min(ta, tb), max(ta, tb)
            brk[2 + i] = min(max(lo[i], 0.0), 1.0)
            brk[5 + i] = min(max(hi[i], 0.0), 1.0)
        else:
            still = np.inf if abs(x0[i]) <= h[i] else -np.inf
            lo[i], hi[i] = -still, still
            brk[2 + i] = 0.0
            brk[5 + i] = 0.0
    meets = max(max(lo[0], lo[1], lo[2]), 0.0) <= min(min(hi[0], hi[1], hi[2]), 1.0)
    for i in range(1, 8):  # insertion sort (numba's sort compiles in ~0.7 s)
        v = brk[i]
        j = i - 1
        while j >= 0 and brk[j] > v:
            brk[j + 1] = brk[j]
            j -= 1
        brk[j + 1] = v
    G = np.empty(8)
    for k in range(8):
        g = 0.0
        for i in range(3):
            x = x0[i] + brk[k] * D[i]
            g += (x - min(max(x, -h[i]), h[i])) * D[i]
        G[k] = g
    if not G[7] >= 0.0:  # g < 0 up to the end: the end is closest
        return 1.0, meets
    j = 0
    while not G[j] >= 0.0:  # the first breakpoint where f stops decreasing
        j += 1
    if j == 0:  # g(0) >= 0: the start is closest
        return 0.0, meets
    t0, t1, g0, g1 = brk[j - 1], brk[j], G[j - 1], G[j]
    dg = g1 - g0
    t = t0 - g0 * ((t1 - t0) / dg if dg != 0.0 else 0.0)
    return min(max(t, t0), t1), meets


@jit
def _box_penetration(x0, D, h, n, xs):
    """batched._segment_box_penetration for one segment meeting the box: the depth; the
    normal (box frame) into n and the deepest point into xs."""
    x1 = np.empty(3)
    for i in range(3):
        x1[i] = x0[i] + D[i]
    normD = math.sqrt(D[0] * D[0] + D[1] * D[1] + D[2] * D[2])
    U = np.zeros((6, 3))
    ok = np.ones(6, dtype=np.bool_)
    for i in range(3):
        U[i, i] = 1.0
        e = np.zeros(3)
        e[i] = 1.0
        w0, w1, w2 = _cross(e[0], e[1], e[2], D[0], D[1], D[2])
        nw = math.sqrt(w0 * w0 + w1 * w1 + w2 * w2)
        ok[3 + i] = nw > _AXIS * normD
        if ok[3 + i] and nw > 0.0:
            U[3 + i, 0], U[3 + i, 1], U[3 + i, 2] = w0 / nw, w1 / nw, w2 / nw
    best, k = np.inf, 0
    over = np.empty(12)
    for a in range(6):
        p0 = U[a, 0] * x0[0] + U[a, 1] * x0[1] + U[a, 2] * x0[2]
        p1 = U[a, 0] * x1[0] + U[a, 1] * x1[1] + U[a, 2] * x1[2]
        rho = abs(U[a, 0]) * h[0] + abs(U[a, 1]) * h[1] + abs(U[a, 2]) * h[2]
        over[a] = max(p0, p1) + rho if ok[a] else np.inf
        over[6 + a] = rho - min(p0, p1) if ok[a] else np.inf
    for m in range(12):  # the first minimum, as numpy's argmin
        if over[m] < best or m == 0:
            best, k = over[m], m
    axis = k % 6
    sign = 1.0 if k < 6 else -1.0
    for i in range(3):
        n[i] = U[axis, i] * sign
    along = n[0] * D[0] + n[1] * D[1] + n[2] * D[2]
    tol = _AXIS * normD
    t = 1.0 if along > tol else 0.0
    if abs(along) <= tol:
        if axis < 3:  # parallel to the face: the middle of the part over the face
            lo, hi = 0.0, 1.0
            for j in range(3):
                if axis != j and abs(D[j]) > 0.0:
                    ta, tb = (-h[j] - x0[j]) / D[j], (h[j] - x0[j]) / D[j]
                    lo, hi = max(lo, min(ta, tb)), min(hi, max(ta, tb))
            t = _clip01(0.5 * (lo + hi))
        else:  # the box's deepest feature along -n is an edge along e_(axis - 3)
            ea = axis - 3
            corner = np.empty(3)
            for i in range(3):
                corner[i] = -(1.0 if n[i] >= 0.0 else -1.0) * h[i]
            corner[ea] = -h[ea]
            direction = np.zeros(3)
            direction[ea] = 2.0 * h[ea]
            t, _ = _segment_parameters(x0, D, corner, direction)
    for i in range(3):
        xs[i] = x0[i] + t * D[i]
    return best


@jit
def _capsule_box(a0, a1, ra, Tb, h, pa, pb, n):
    """batched.capsule_box for one pair (Tb: the box's world pose, 4 x 4): witnesses and
    normal (world) into pa, pb, n; returns d."""
    x0 = np.empty(3)
    D = np.empty(3)
    for j in range(3):
        u = 0.0
        w = 0.0
        for i in range(3):
            u += (a0[i] - Tb[i, 3]) * Tb[i, j]
            w += (a1[i] - Tb[i, 3]) * Tb[i, j]
        x0[j] = u
        D[j] = w - u
    t, meets = _box_parameter(x0, D, h)
    xs = np.empty(3)
    nl = np.empty(3)
    dist = 0.0
    for i in range(3):
        xs[i] = x0[i] + t * D[i]
        nl[i] = min(max(xs[i], -h[i]), h[i]) - xs[i]
        dist += nl[i] * nl[i]
    dist = math.sqrt(dist)
    for i in range(3):
        nl[i] = nl[i] / dist
    d = dist - ra
    if meets:
        depth = _box_penetration(x0, D, h, nl, xs)
        d = -(depth + ra)
    la = np.empty(3)
    lb = np.empty(3)
    for i in range(3):
        la[i] = xs[i] + ra * nl[i]
        lb[i] = la[i] + d * nl[i]
    for i in range(3):
        pa[i] = Tb[i, 0] * la[0] + Tb[i, 1] * la[1] + Tb[i, 2] * la[2] + Tb[i, 3]
        pb[i] = Tb[i, 0] * lb[0] + Tb[i, 1] * lb[1] + Tb[i, 2] * lb[2] + Tb[i, 3]
        n[i] = Tb[i, 0] * nl[0] + Tb[i, 1] * nl[1] + Tb[i, 2] * nl[2]
    return d


@jit
def knot_rows(T, joint, local, bound, pairs, pair_kind, radius, half, member_ends, box_T,
              member_joint, obb_R, obb_c, obb_h, within, d, pa, pb, n):
    """The broad phase and the batched pairs of every knot (``compute_knots``' numpy steps
    ``bounds``, ``_batched_pairs`` and the witness selection, in one pass).

    T (K, njoints, 4, 4) joint placements; per body b (B of them): joint[b], local[b] (4, 3)
    homogeneous local points [end 0, end 1, bounding-sphere centre] as columns, bound[b] its
    bounding-sphere radius; per member m (bodies, then objects): radius, half extents,
    member_ends (objects' world ends), box_T (box pose in its joint frame, or the world),
    member_joint (0 for objects); per object its OBB (obb_R, obb_c, obb_h). within: metres
    (inf: every pair exact). Writes d (K, P): the bound, or the exact distance of a batched
    pair (kinds 0-2) whose bound is below within; pa, pb, n (K, P, 3) of the exact pairs
    nearer than within (left as they are elsewhere). Coal pairs (kind 3) get their bound.
    """
    K = T.shape[0]
    B = joint.shape[0]
    P = pairs.shape[0]
    world = np.empty((B, 3, 3))  # [body, point, xyz]
    ea0 = np.empty(3)
    ea1 = np.empty(3)
    eb0 = np.empty(3)
    eb1 = np.empty(3)
    Tb = np.empty((4, 4))
    wa = np.empty(3)
    wb = np.empty(3)
    wn = np.empty(3)
    scratch = np.empty((2, 3))
    for k in range(K):
        for b in range(B):
            Tj = T[k, joint[b]]
            for c in range(3):
                for i in range(3):
                    world[b, c, i] = (Tj[i, 0] * local[b, 0, c] + Tj[i, 1] * local[b, 1, c]
                                      + Tj[i, 2] * local[b, 2, c] + Tj[i, 3] * local[b, 3, c])
        for p in range(P):
            a, m = pairs[p, 0], pairs[p, 1]
            lower = _lower_bound(world, a, m, bound, obb_R, obb_c, obb_h)
            d[k, p] = lower
            kind = pair_kind[p]
            if kind >= 3 or not lower < within:
                continue
            if kind == 0:
                _ends(world, member_ends, a, B, ea0, ea1)
                _ends(world, member_ends, m, B, eb0, eb1)
                dist = _capsules(ea0, ea1, radius[a], eb0, eb1, radius[m], wa, wb, wn,
                                 scratch)
            else:
                cap, solid = (a, m) if kind == 1 else (m, a)
                _ends(world, member_ends, cap, B, ea0, ea1)
                Tj = T[k, member_joint[solid]]
                for i in range(4):
                    for j in range(4):
                        Tb[i, j] = (Tj[i, 0] * box_T[solid, 0, j] + Tj[i, 1] * box_T[solid, 1, j]
                                    + Tj[i, 2] * box_T[solid, 2, j]
                                    + Tj[i, 3] * box_T[solid, 3, j])
                dist = _capsule_box(ea0, ea1, radius[cap], Tb, half[solid], wa, wb, wn)
                if kind == 2:  # seen from the capsule b: witnesses exchanged, n reversed
                    for i in range(3):
                        wa[i], wb[i], wn[i] = wb[i], wa[i], -wn[i]
            d[k, p] = dist
            if dist < within:
                for i in range(3):
                    pa[k, p, i], pb[k, p, i], n[k, p, i] = wa[i], wb[i], wn[i]


@jit
def _lower_bound(world, a, m, bound, obb_R, obb_c, obb_h):
    """knot_plan.bounds for one pair: two bounding spheres (m a body), or body a's bounding
    sphere and object m's OBB (signed: a centre inside the box is max(gap) deep)."""
    B = world.shape[0]
    if m < B:
        s = 0.0
        for i in range(3):
            x = world[a, 2, i] - world[m, 2, i]
            s += x * x
        return math.sqrt(s) - (bound[a] + bound[m])
    o = m - B
    s = 0.0
    top = -np.inf
    for j in range(3):
        x = 0.0
        for i in range(3):
            x += (world[a, 2, i] - obb_c[o, i]) * obb_R[o, i, j]
        gap = abs(x) - obb_h[o, j]
        top = max(top, gap)
        ex = max(gap, 0.0)
        s += ex * ex
    return math.sqrt(s) + min(top, 0.0) - bound[a]


@jit
def _ends(world, member_ends, m, B, e0, e1):
    if m < B:
        for i in range(3):
            e0[i], e1[i] = world[m, 0, i], world[m, 1, i]
    else:
        for i in range(3):
            e0[i], e1[i] = member_ends[m, 0, i], member_ends[m, 1, i]


@jit
def gradient_rows(twists, near, body, other_body, body_columns, pa, pb, n, grad):
    """dd/dq = n^T J_pb - n^T J_pa into grad (K, P, nv) for the ``near`` (K, P) pairs
    (``ProximityModel._gradients``): n^T J_p = [n; p x n]^T col for every WORLD twist column
    col of the body's chain (twists (K, 6, nvExtended + 1), body_columns (bodies, nv))."""
    K, P = near.shape
    nv = grad.shape[2]
    for k in range(K):
        for p in range(P):
            if not near[k, p]:
                continue
            a = body[p]
            n0, n1, n2 = -n[k, p, 0], -n[k, p, 1], -n[k, p, 2]
            m0, m1, m2 = _cross(pa[k, p, 0], pa[k, p, 1], pa[k, p, 2], n0, n1, n2)
            for v in range(nv):
                c = body_columns[a, v]
                grad[k, p, v] = (n0 * twists[k, 0, c] + n1 * twists[k, 1, c]
                                 + n2 * twists[k, 2, c] + m0 * twists[k, 3, c]
                                 + m1 * twists[k, 4, c] + m2 * twists[k, 5, c])
            b = other_body[p]
            if b >= 0:
                n0, n1, n2 = n[k, p, 0], n[k, p, 1], n[k, p, 2]
                m0, m1, m2 = _cross(pb[k, p, 0], pb[k, p, 1], pb[k, p, 2], n0, n1, n2)
                for v in range(nv):
                    c = body_columns[b, v]
                    grad[k, p, v] += (n0 * twists[k, 0, c] + n1 * twists[k, 1, c]
                                      + n2 * twists[k, 2, c] + m0 * twists[k, 3, c]
                                      + m1 * twists[k, 4, c] + m2 * twists[k, 5, c])


@jit
def pair_rows(kind, a0, a1, ra, b0, b1, rb, box, half):
    """The exact kernels on N independent rows (the tests' entry, not warmed up: robot/batched.py's
    capsule_capsule (kind 0) or capsule_box (kind 1) on the same arguments, box (N, 4, 4) the
    box poses). Returns (d (N,), pa, pb, n (N, 3))."""
    N = a0.shape[0]
    d = np.empty(N)
    pa = np.empty((N, 3))
    pb = np.empty((N, 3))
    n = np.empty((N, 3))
    scratch = np.empty((2, 3))
    for r in range(N):
        if kind == 0:
            d[r] = _capsules(a0[r], a1[r], ra[r], b0[r], b1[r], rb[r], pa[r], pb[r], n[r],
                             scratch)
        else:
            d[r] = _capsule_box(a0[r], a1[r], ra[r], box[r], half[r], pa[r], pb[r], n[r])
    return d, pa, pb, n


@jit
def knot_kinematics(Q, dof, scale, offset, basis, parent, revolute, scaled_axis, ext,
                    frame_joint, frame_placement, frame_columns, T, H, cols, J):
    """``Kinematics.batch`` (robot/batched.py's BatchedKinematics.placements and .twists, the
    frames' poses and LOCAL_WORLD_ALIGNED Jacobians) for K configurations Q (K, nq).

    Per joint j >= 1 (parents before children): the coordinate dof[j], its mimic scale and
    offset, basis[j] (4, 16) with T_parent_j = [1, sin, 1 - cos, theta] @ basis[j], whether
    it is revolute, its scaled axis and its column ext[j] of the twists. Per task frame: its
    joint, placement (4, 4) and chain columns (nv,). Writes T (K, njoints, 4, 4), the frames'
    poses H (K, F, 4, 4), the WORLD twists cols (K, 6, nvExtended + 1; zero-filled by the
    caller) and J (K, F, 6, nv)."""
    K = Q.shape[0]
    nj = parent.shape[0]
    F = frame_joint.shape[0]
    nv = frame_columns.shape[1]
    rel = np.empty(16)
    for k in range(K):
        for i in range(4):
            for j in range(4):
                T[k, 0, i, j] = 1.0 if i == j else 0.0
        for j in range(1, nj):
            th = Q[k, dof[j]] * scale[j] + offset[j]
            c1, c2, c3 = math.sin(th), 1.0 - math.cos(th), th
            for e in range(16):
                rel[e] = basis[j, 0, e] + c1 * basis[j, 1, e] + c2 * basis[j, 2, e] \
                    + c3 * basis[j, 3, e]
            P = T[k, parent[j]]
            for a in range(4):
                for b in range(4):
                    T[k, j, a, b] = (P[a, 0] * rel[b] + P[a, 1] * rel[4 + b]
                                     + P[a, 2] * rel[8 + b] + P[a, 3] * rel[12 + b])
            R = T[k, j]
            w0 = R[0, 0] * scaled_axis[j, 0] + R[0, 1] * scaled_axis[j, 1] \
                + R[0, 2] * scaled_axis[j, 2]
            w1 = R[1, 0] * scaled_axis[j, 0] + R[1, 1] * scaled_axis[j, 1] \
                + R[1, 2] * scaled_axis[j, 2]
            w2 = R[2, 0] * scaled_axis[j, 0] + R[2, 1] * scaled_axis[j, 1] \
                + R[2, 2] * scaled_axis[j, 2]
            c = ext[j]
            if revolute[j]:
                v0, v1, v2 = _cross(R[0, 3], R[1, 3], R[2, 3], w0, w1, w2)
                cols[k, 0, c], cols[k, 1, c], cols[k, 2, c] = v0, v1, v2
                cols[k, 3, c], cols[k, 4, c], cols[k, 5, c] = w0, w1, w2
            else:
                cols[k, 0, c], cols[k, 1, c], cols[k, 2, c] = w0, w1, w2
                cols[k, 3, c], cols[k, 4, c], cols[k, 5, c] = 0.0, 0.0, 0.0
        for f in range(F):
            Tj = T[k, frame_joint[f]]
            M = frame_placement[f]
            for a in range(4):
                for b in range(4):
                    H[k, f, a, b] = (Tj[a, 0] * M[0, b] + Tj[a, 1] * M[1, b]
                                     + Tj[a, 2] * M[2, b] + Tj[a, 3] * M[3, b])
            p0, p1, p2 = H[k, f, 0, 3], H[k, f, 1, 3], H[k, f, 2, 3]
            for v in range(nv):
                c = frame_columns[f, v]
                a0, a1, a2 = cols[k, 3, c], cols[k, 4, c], cols[k, 5, c]
                x0, x1, x2 = _cross(a0, a1, a2, p0, p1, p2)
                J[k, f, 0, v] = cols[k, 0, c] + x0
                J[k, f, 1, v] = cols[k, 1, c] + x1
                J[k, f, 2, v] = cols[k, 2, c] + x2
                J[k, f, 3, v], J[k, f, 4, v], J[k, f, 5, v] = a0, a1, a2


@jit
def frame_points(rotations, positions, jacobians, frames, offsets, x, Jx):
    """taskspace.tasks.points.frame_points: x = p_f + R_f o (K, m, 3) and J_x = J_lin +
    J_ang x (R_f o) (K, m, 3, nv) for the points (frames[i], offsets[i]), from the knots'
    frame rotations (K, F, 3, 3), positions (K, F, 3) and Jacobians (K, F, 6, nv)."""
    K, m = x.shape[0], frames.shape[0]
    nv = Jx.shape[3]
    for k in range(K):
        for i in range(m):
            f = frames[i]
            R = rotations[k, f]
            a0 = R[0, 0] * offsets[i, 0] + R[0, 1] * offsets[i, 1] + R[0, 2] * offsets[i, 2]
            a1 = R[1, 0] * offsets[i, 0] + R[1, 1] * offsets[i, 1] + R[1, 2] * offsets[i, 2]
            a2 = R[2, 0] * offsets[i, 0] + R[2, 1] * offsets[i, 1] + R[2, 2] * offsets[i, 2]
            x[k, i, 0] = positions[k, f, 0] + a0
            x[k, i, 1] = positions[k, f, 1] + a1
            x[k, i, 2] = positions[k, f, 2] + a2
            J = jacobians[k, f]
            for v in range(nv):
                w0, w1, w2 = J[3, v], J[4, v], J[5, v]
                Jx[k, i, 0, v] = J[0, v] + (w1 * a2 - w2 * a1)
                Jx[k, i, 1, v] = J[1, v] + (w2 * a0 - w0 * a2)
                Jx[k, i, 2, v] = J[2, v] + (w0 * a1 - w1 * a0)


@register_warm_up
def _warm_up() -> None:
    """One capsule-capsule, capsule-box and box-capsule pair at one knot, and their rows."""
    T = np.tile(np.eye(4), (1, 2, 1, 1))
    T[0, 1, 2, 3] = 0.5
    local = np.ones((2, 4, 3))
    local[:, :3] = 0.0
    local[:, 2, 1] = 0.1
    pairs = np.array([[0, 1], [0, 2], [1, 0]], dtype=np.int64)
    kinds = np.array([0, 1, 2], dtype=np.int64)
    box_T = np.tile(np.eye(4), (3, 1, 1))
    d = np.empty((1, 3))
    pa, pb, n = np.full((3, 1, 3, 3), np.nan)
    i64 = np.int64
    knot_rows(T, np.array([0, 1], dtype=i64), local, np.full(3, 0.2), pairs, kinds,
              np.full(3, 0.05), np.full((3, 3), 0.1), np.zeros((3, 2, 3)), box_T,
              np.array([0, 1, 0], dtype=i64),
              np.tile(np.eye(3), (1, 1, 1)), np.zeros((1, 3)), np.full((1, 3), 0.1), np.inf,
              d, pa, pb, n)
    gradient_rows(np.zeros((1, 6, 3)), np.ones((1, 3), dtype=np.bool_), pairs[:, 0].copy(),
                  np.array([1, -1, 0], dtype=np.int64), np.zeros((3, 2), dtype=np.int64), pa, pb, n,
                  np.zeros((1, 3, 2)))
    frame_points(np.zeros((1, 1, 3, 3)), np.zeros((1, 1, 3)), np.zeros((1, 1, 6, 2)),
                 np.zeros(1, dtype=i64), np.zeros((1, 3)), np.empty((1, 1, 3)),
                 np.empty((1, 1, 3, 2)))
    basis = np.zeros((2, 4, 16))
    basis[:, 0] = np.eye(4).ravel()
    knot_kinematics(np.zeros((1, 1)), np.zeros(2, dtype=i64), np.ones(2), np.zeros(2), basis,
                    np.zeros(2, dtype=i64), np.ones(2, dtype=np.bool_), np.ones((2, 3)),
                    np.zeros(2, dtype=i64), np.ones(1, dtype=i64), np.eye(4)[None],
                    np.zeros((1, 1), dtype=i64), np.empty((1, 2, 4, 4)), np.empty((1, 1, 4, 4)),
                    np.zeros((1, 6, 2)), np.empty((1, 1, 6, 1)))


__all__ = ["frame_points", "gradient_rows", "knot_kinematics", "knot_rows", "pair_rows"]
