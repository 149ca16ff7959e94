"""Squared-exponential kernel blocks for a GP observed through values and gradients.

k(a, b) = sp^2 exp(-|a - b|^2 / (2 l^2)), sp = signal std, l = length scale (metres).
Each observed point s carries four scalar observations, interleaved [f, df/dx, df/dy, df/dz], so a
set of N points has 4N observations and new points append at the end. With r = a - b and
k = k(a, b) (see docs/gpisp.md for the derivation):

- cov(f(a), f(b))           = k
- cov(f(a), d_j f(b))       = k r_j / l^2
- cov(d_i f(a), f(b))       = -k r_i / l^2
- cov(d_i f(a), d_j f(b))   = k (delta_ij / l^2 - r_i r_j / l^4)

All coordinates are in one frame (world, metres); callers may shift both sides by the same
origin (the kernel is stationary), which the model does to keep the GEMM expansions accurate.
Every function here is pure and vectorised; none forms an (M, 4N, 3) derivative tensor.
"""

from __future__ import annotations

import numpy as np

from uagrasp.types import FloatArray

N_OBS_PER_POINT = 4
"""Scalar observations per contact: the value and the three gradient components."""


def sq_exp(x: FloatArray, xs: FloatArray, length_scale: float, signal_std: float) -> FloatArray:
    """Kernel matrix E[m, s] = k(x_m, xs_s), shape (M, N), via one GEMM for the cross terms.

    |x - xs|^2 = |x|^2 + |xs|^2 - 2 x.xs loses ~1e-16 (|x|^2 + |xs|^2) absolutely, which is
    negligible against l^2 when the inputs are centred near the data (the model does that).
    """
    inv2l2 = 0.5 / (length_scale * length_scale)
    arg = x @ xs.T
    arg *= 2.0 * inv2l2
    arg -= (inv2l2 * np.einsum("ij,ij->i", x, x))[:, None]
    # log(sp^2) folded into the per-column term: one fewer pass over the (M, N) matrix.
    arg -= (inv2l2 * np.einsum("ij,ij->i", xs, xs) - 2.0 * np.log(signal_std))[None, :]
    # Round-off can push the argument above log(sp^2) at coincident points; cap it there.
    np.minimum(arg, 2.0 * np.log(signal_std), out=arg)
    return np.exp(arg, out=arg)


def _diffs(a: FloatArray, b: FloatArray) -> list[FloatArray]:
    """r_j = a_j - b_j for j = x, y, z, each (A, B)."""
    return [a[:, j, None] - b[None, :, j] for j in range(3)]


def obs_cov(
    a: FloatArray, b: FloatArray, length_scale: float, signal_std: float,
    out: FloatArray | None = None, upper_only: bool = False,
) -> FloatArray:
    """Covariance between the observations at points a (A, 3) and those at b (B, 3).

    Returns (4A, 4B), rows and columns interleaved [f, dx, dy, dz] per point. When ``out``
    (4A, 4B) is given (any strides, e.g. a block of the model's buffer) it is filled and
    returned: no temporary of the full size. Computed in row blocks that stay in cache.
    With ``upper_only`` (a and b the same points) only the blocks on and above the diagonal
    block of each row block are filled (the rest of ``out`` is left as it was): half the work
    when only one triangle of a symmetric matrix is read.
    """
    A, B = a.shape[0], b.shape[0]
    if out is None:
        out = np.empty((4 * A, 4 * B))
    if out.shape != (4 * A, 4 * B):
        raise ValueError(f"obs_cov: out has shape {out.shape}, expected {(4 * A, 4 * B)}")
    out4 = out.reshape(A, 4, B, 4)  # a view for any block of a larger array
    if not np.shares_memory(out4, out):  # pragma: no cover - reshape had to copy
        out[...] = obs_cov(a, b, length_scale, signal_std)
        return out
    l2 = length_scale * length_scale
    log_sp2 = 2.0 * np.log(signal_std)
    for sl in row_blocks(A, B, 1 << 13):
        c0 = sl.start if upper_only else 0
        o = out4[sl, :, c0:]
        r = _diffs(a[sl], b[c0:])
        e = r[0] * r[0]  # exact differences: no cancellation
        e += r[1] * r[1]
        e += r[2] * r[2]
        e *= -0.5 / l2
        e += log_sp2
        np.exp(e, out=e)
        o[:, 0, :, 0] = e
        er = e * (1.0 / l2)
        er_r = [er * r[j] for j in range(3)]
        for j in range(3):
            o[:, 0, :, 1 + j] = er_r[j]
            np.negative(er_r[j], out=o[:, 1 + j, :, 0])
        for i in range(3):
            for j in range(i, 3):
                blk = er_r[i] * r[j]
                blk *= -1.0 / l2
                if i == j:
                    blk += er
                o[:, 1 + i, :, 1 + j] = blk
                if i != j:
                    o[:, 1 + j, :, 1 + i] = blk
    return out


def row_blocks(M: int, N: int, elems: int = 1 << 15) -> list[slice]:
    """Row slices of an (M, N) elementwise computation sized to stay in L2 cache.

    The (M, N) passes below are memory-bound at M = 1000, N = 200 (1.6 MB per array); blocks
    of ~32k elements (256 KB) run several times faster and cost only a few us of overhead.
    """
    b = max(16, elems // max(N, 1))
    return [slice(i, min(i + b, M)) for i in range(0, M, b)]


def _fill_block(x: FloatArray, xs: FloatArray, l2: float, log_sp2: float,
                e: FloatArray, r: list[FloatArray]) -> None:
    """e = k(x, xs) and r_j = x_j - xs_j for one row block, in preallocated arrays."""
    for j in range(3):
        np.subtract(x[:, j, None], xs[None, :, j], out=r[j])
    np.multiply(r[0], r[0], out=e)
    e += r[1] * r[1]
    e += r[2] * r[2]
    e *= -0.5 / l2
    e += log_sp2
    np.exp(e, out=e)


def cross_cov(
    x: FloatArray, xs: FloatArray, length_scale: float, signal_std: float,
) -> tuple[FloatArray, FloatArray]:
    """k*: covariances of f(x_m) with the 4N observations at xs, interleaved.

    Returns (K, E): K (M, 4N) C-ordered, and E (M, N) the plain kernel values (reused for the
    mean and its gradient). Distances come from exact differences (no cancellation).
    """
    M, N = x.shape[0], xs.shape[0]
    l2 = length_scale * length_scale
    log_sp2 = 2.0 * np.log(signal_std)
    K = np.empty((M, 4 * N))
    K3 = K.reshape(M, N, 4)
    E = np.empty((M, N))
    blocks = row_blocks(M, N)
    rows = blocks[0].stop - blocks[0].start if blocks else 0
    r = [np.empty((rows, N)) for _ in range(3)]
    tmp = np.empty((rows, N))
    for sl in blocks:
        b = sl.stop - sl.start
        rb = [rj[:b] for rj in r]
        eb = E[sl]
        _fill_block(x[sl], xs, l2, log_sp2, eb, rb)
        K3[sl, :, 0] = eb
        er = np.multiply(eb, 1.0 / l2, out=tmp[:b])
        for j in range(3):
            np.multiply(er, rb[j], out=K3[sl, :, 1 + j])
    return K, E


def contract_dk(
    x: FloatArray, xs: FloatArray, E: FloatArray, w: FloatArray, length_scale: float
) -> FloatArray:
    """(dk*(x_m)/dx)^T w_m for every query point m, shape (M, 3).

    With per-point weights w_m = (w_f, w_g) over the N observed points (w given as (M, 4N),
    interleaved like k*) and r = x_m - xs_s:
    sum_s E_ms / l^2 [w_g,s - r (w_f,s + w_g,s . r / l^2)]. E (M, N) is k(x, xs) from
    :func:`cross_cov`. Only cache-sized (rows, N) temporaries are formed.
    """
    M, N = E.shape
    l2 = length_scale * length_scale
    w3 = w.reshape(M, N, 4)
    g = np.empty((M, 3))
    blocks = row_blocks(M, N)
    rows = blocks[0].stop - blocks[0].start if blocks else 0
    r = [np.empty((rows, N)) for _ in range(3)]
    t = np.empty((rows, N))
    u = np.empty((rows, N))
    for sl in blocks:
        b = sl.stop - sl.start
        rb = [rj[:b] for rj in r]
        tb, ub = t[:b], u[:b]
        for j in range(3):
            np.subtract(x[sl, j, None], xs[None, :, j], out=rb[j])
        eb = E[sl]
        wb = w3[sl]
        np.multiply(wb[:, :, 1], rb[0], out=tb)
        for j in (1, 2):
            np.multiply(wb[:, :, 1 + j], rb[j], out=ub)
            tb += ub
        tb *= 1.0 / l2
        tb += wb[:, :, 0]
        tb *= eb
        for j in range(3):
            g[sl, j] = np.einsum("ms,ms->m", eb, wb[:, :, 1 + j]) - np.einsum("ms,ms->m", tb, rb[j])
    g *= 1.0 / l2
    return g


def mean_gradient_coefficients(xs: FloatArray, alpha: FloatArray, length_scale: float) -> FloatArray:
    """Per-point coefficients C (N, 16) so that psi and grad psi need one (M, N) @ (N, 16) GEMM.

    With alpha = (a_f, a_g) per point and r = x - xs, psi - mu0 = sum_s E_s u_s(x) with
    u_s(x) = a_f,s + a_g,s . (x - xs_s) / l^2 = b_s + a_g,s . x / l^2, b_s = a_f,s - a_g,s . xs_s / l^2,
    and grad psi = sum_s E_s / l^2 [a_g,s - (x - xs_s) u_s(x)]. Expanding the products in x gives
    the columns [b, a_g (3), xs * b (3), xs_i a_g,j (9)]. xs must be centred (see sq_exp).
    """
    N = xs.shape[0]
    a = alpha.reshape(N, 4)
    af, ag = a[:, 0], a[:, 1:]
    inv_l2 = 1.0 / (length_scale * length_scale)
    b = af - inv_l2 * np.einsum("sj,sj->s", ag, xs)
    C = np.empty((N, 16))
    C[:, 0] = b
    C[:, 1:4] = ag
    C[:, 4:7] = xs * b[:, None]
    C[:, 7:16] = (xs[:, :, None] * ag[:, None, :]).reshape(N, 9)  # [i, j] = xs_i ag_j
    return C


def mean_gradient_from(
    x: FloatArray, e: FloatArray, C: FloatArray, length_scale: float
) -> tuple[FloatArray, FloatArray]:
    """psi - mu0 (M,) and grad psi (M, 3) from E (M, N) and the coefficients of
    :func:`mean_gradient_coefficients`; x (M, 3) centred like xs."""
    inv_l2 = 1.0 / (length_scale * length_scale)
    P = e @ C  # (M, 16)
    dpsi = P[:, 0] + inv_l2 * np.einsum("mj,mj->m", x, P[:, 1:4])
    S = P[:, 4:7] + inv_l2 * np.einsum("mij,mj->mi", P[:, 7:16].reshape(-1, 3, 3), x)
    grad = P[:, 1:4] - x * dpsi[:, None] + S
    grad *= inv_l2
    return dpsi, grad
