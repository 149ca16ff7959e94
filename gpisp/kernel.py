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

from uagrasp import kernels
from uagrasp.types import FloatArray, IntArray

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
    a_planar: bool = False, b_planar: bool = False,
) -> FloatArray:
    """Covariance between the observations at points a (A, 3) and those at b (B, 3).

    Returns (4A, 4B). By default rows and columns are interleaved [f, dx, dy, dz] per point
    (observation 4 p + c); with ``a_planar`` (rows) or ``b_planar`` (columns) that side is
    planar instead, [f of all points, dx of all, dy of all, dz of all] (observation c A + p):
    the model stores large batches of contacts that way so that queries work on contiguous
    planes (see GPISP._append_block). When ``out`` (4A, 4B) is given (any strides, e.g. a
    block of the model's buffer) it is filled and returned: no temporary of the full size.
    Computed in row blocks that stay in cache.
    With ``upper_only`` (a and b the same points, same layout) only what the upper triangle
    needs is filled (the rest of ``out`` is left as it was): interleaved, the blocks on and
    above the diagonal block of each row block (half the work); planar, the component blocks
    (c, d) with c <= d.
    """
    A, B = a.shape[0], b.shape[0]
    if out is None:
        out = np.empty((4 * A, 4 * B))
    if out.shape != (4 * A, 4 * B):
        raise ValueError(f"obs_cov: out has shape {out.shape}, expected {(4 * A, 4 * B)}")
    if upper_only and a_planar != b_planar:
        raise ValueError("obs_cov: upper_only needs the same layout on both sides")
    # A 4-D view indexed [point a, component c, point b, component d] for either layout.
    rows = out.reshape(4, A, 4 * B).transpose(1, 0, 2) if a_planar else out.reshape(A, 4, 4 * B)
    out4 = (rows.reshape(A, 4, 4, B).transpose(0, 1, 3, 2) if b_planar
            else rows.reshape(A, 4, B, 4))
    if not np.shares_memory(out4, out):  # pragma: no cover - reshape had to copy
        out[...] = obs_cov(a, b, length_scale, signal_std, a_planar=a_planar, b_planar=b_planar)
        return out
    planar_upper = upper_only and a_planar
    l2 = length_scale * length_scale
    log_sp2 = 2.0 * np.log(signal_std)
    for sl in row_blocks(A, B, 1 << 13):
        c0 = sl.start if upper_only and not a_planar else 0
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
            if not planar_upper:  # component block (1 + j, 0) lies below the diagonal
                np.negative(er_r[j], out=o[:, 1 + j, :, 0])
        for i in range(3):
            for j in range(i, 3):
                blk = er_r[i] * r[j]
                blk *= -1.0 / l2
                if i == j:
                    blk += er
                o[:, 1 + i, :, 1 + j] = blk
                if i != j and not planar_upper:
                    o[:, 1 + j, :, 1 + i] = blk
    return out


def row_blocks(M: int, N: int, elems: int = 1 << 15) -> list[slice]:
    """Row slices of an (M, N) elementwise computation sized to stay in L2 cache.

    The (M, N) passes below are memory-bound at M = 1000, N = 200 (1.6 MB per array); blocks
    of ~32k elements (256 KB) run several times faster and cost only a few us of overhead.
    """
    b = max(16, elems // max(N, 1))
    return [slice(i, min(i + b, M)) for i in range(0, M, b)]


def mean_gradient_coefficients(xs: FloatArray, alpha: FloatArray,
                               length_scale: float) -> FloatArray:
    """Per-point coefficients C (N, 16) so that psi and grad psi need one (M, N) @ (N, 16) GEMM.

    With alpha = (a_f, a_g) per point and r = x - xs, psi - mu0 = sum_s E_s u_s(x) with
    u_s(x) = a_f,s + a_g,s . (x - xs_s) / l^2 = b_s + a_g,s . x / l^2,
    b_s = a_f,s - a_g,s . xs_s / l^2, and grad psi = sum_s E_s / l^2 [a_g,s - (x - xs_s) u_s(x)].
    Expanding the products in x gives the columns [b, a_g (3), xs * b (3), xs_i a_g,j (9)].
    xs must be centred (see sq_exp).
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


def mean_grid(c: list[FloatArray], pc: FloatArray, coef: FloatArray, length_scale: float,
              signal_std: float) -> FloatArray:
    """psi - mu0 on the grid c[0] x c[1] x c[2] (centred node coordinates) from the centred
    contacts pc (N, 3) and :func:`mean_gradient_coefficients` ``coef``: GPISP.query_mean_grid.

    The kernel factorises over axes, so only (nx + ny + nz) N exponentials are needed and the
    rest is one GEMM per x-slab."""
    nx, ny, nz = (len(a) for a in c)
    N = pc.shape[0]
    out = np.zeros((nx, ny, nz))
    inv2l2 = 0.5 / (length_scale * length_scale)
    inv_l2 = 2.0 * inv2l2
    ex, ey, ez = (np.exp(-inv2l2 * (c[d][:, None] - pc[None, :, d]) ** 2) for d in range(3))
    ex *= signal_std * signal_std
    # psi - mu0 = sum_s E_s (b_s + a_g,s . x / l^2): coef's columns b, a_g (3).
    rhs = np.concatenate([ez * coef[:, 0], ez * coef[:, 1], ez * coef[:, 2],
                          ez * coef[:, 3]], axis=0)  # (4 nz, N)
    step = max(1, (1 << 22) // max(1, ny * N))  # bound the (slab, ny, N) product
    for i0 in range(0, nx, step):
        i1 = min(nx, i0 + step)
        P = ex[i0:i1, None, :] * ey[None, :, :]  # (slab, ny, N)
        Q = (P.reshape(-1, N) @ rhs.T).reshape(i1 - i0, ny, 4, nz)
        res = Q[:, :, 0, :]
        res += (inv_l2 * c[0][i0:i1])[:, None, None] * Q[:, :, 1, :]
        res += (inv_l2 * c[1])[None, :, None] * Q[:, :, 2, :]
        res += (inv_l2 * c[2])[None, None, :] * Q[:, :, 3, :]
        out[i0:i1] += res
    return out


def mean_reads(x: FloatArray, pc: FloatArray, coef: FloatArray, length_scale: float,
               signal_std: float, prior_mean: float, hessian: bool, chunks: list[slice]
               ) -> tuple[FloatArray, FloatArray, FloatArray | None]:
    """(psi (M,), grad psi (M, 3), Hessian (M, 3, 3) or None) at the centred points x (M, 3)
    from the centred contacts pc (N, 3) and their coefficients ``coef``
    (:func:`mean_gradient_coefficients`), over the row ``chunks``: the kernel matrix from
    :func:`sq_exp`, then the sums by the compiled kernel (gpisp/_jit.py) or the numpy GEMMs,
    as uagrasp.kernels selects (tested against each other)."""
    M, N = x.shape[0], pc.shape[0]
    mean = np.full(M, prior_mean)
    grad = np.zeros((M, 3))
    hess = np.zeros((M, 3, 3)) if hessian else None
    if N == 0 or M == 0:
        return mean, grad, hess
    fast = kernels.compiled()
    if fast:
        from uagrasp.gpisp import _jit  # numba's import, only when used

        x, pc = np.ascontiguousarray(x), np.ascontiguousarray(pc)
        dpsi = np.empty(M)
    Y = hessian_coefficients(pc) if hessian and not fast else None
    for sl in chunks:
        e = sq_exp(x[sl], pc, length_scale, signal_std)
        if fast:
            d = dpsi[sl]
            _jit.mean_sums(x[sl], pc, e, coef, length_scale, hessian, d, grad[sl],
                           np.empty((1, 3, 3)) if hess is None else hess[sl])
        elif hess is not None and Y is not None:
            d, grad[sl], hess[sl] = mean_gradient_hessian_from(x[sl], e, coef, Y, length_scale)
        else:
            d, grad[sl] = mean_gradient_from(x[sl], e, coef, length_scale)
        mean[sl] += d
    return mean, grad, hess


def small_posterior(x: FloatArray, pc: FloatArray, coef: FloatArray, R: FloatArray,
                    obs: IntArray, length_scale: float, signal_std: float, grad: FloatArray,
                    var: FloatArray, vgrad: FloatArray) -> FloatArray:
    """The compiled posterior (gpisp/_jit.py's ``posterior``) at a few centred points x
    (M, 3): grad psi, V (unclipped) and grad V into the outputs; returns psi - mu0 (M,). R
    (4N, 4N) is L^-1 in the model's observation order, obs (N, 4) that order per contact."""
    from uagrasp.gpisp import _jit  # numba's import, only when used

    dpsi = np.empty(x.shape[0])
    _jit.posterior(np.ascontiguousarray(x), np.ascontiguousarray(pc), coef, R, obs,
                   length_scale, signal_std, dpsi, grad, var, vgrad)
    return dpsi


def hessian_coefficients(xs: FloatArray) -> FloatArray:
    """Per-point columns Y (N, 13) = [1, xs (3), xs_i xs_j (9)] of
    :func:`mean_gradient_hessian_from` (xs centred like the query points)."""
    N = xs.shape[0]
    Y = np.empty((N, 13))
    Y[:, 0] = 1.0
    Y[:, 1:4] = xs
    Y[:, 4:] = (xs[:, :, None] * xs[:, None, :]).reshape(N, 9)
    return Y


def mean_gradient_hessian_from(
    x: FloatArray, e: FloatArray, C: FloatArray, Y: FloatArray, length_scale: float
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """psi - mu0 (M,), grad psi (M, 3) and the Hessian of psi (M, 3, 3), analytic.

    With r = x - xs_s, E_s the kernel and u_s = b_s + a_g,s . x / l^2 (as in
    :func:`mean_gradient_coefficients`; C holds b and a_g), psi - mu0 = sum_s E_s u_s,
    grad psi = sum_s E_s (a_g,s - r u_s) / l^2 and

        Hess_ij = sum_s E_s / l^2 [(r_i r_j u_s - a_g,i r_j - r_i a_g,j) / l^2 - delta_ij u_s].

    The sums over s expand in x into two GEMMs: W = E u against Y = [1, xs, xs_i xs_j]
    (:func:`hessian_coefficients`) and E against [a_g, xs_i a_g,j] (C's columns 1-3, 7-15).
    e (M, N) from :func:`sq_exp`; x (M, 3) centred like xs.
    """
    inv_l2 = 1.0 / (length_scale * length_scale)
    M = x.shape[0]
    W = x @ C[:, 1:4].T
    W *= inv_l2
    W += C[:, 0]
    W *= e
    P = W @ Y  # [S0, S1 (3), S2 (9)]
    A = e @ C[:, 1:4]  # sum E a_g
    B = (e @ C[:, 7:16]).reshape(M, 3, 3)  # [m, i, j] = sum E xs_i a_g,j
    S0, S1, S2 = P[:, 0], P[:, 1:4], P[:, 4:].reshape(M, 3, 3)
    grad = (A - x * S0[:, None] + S1) * inv_l2
    xx = x[:, :, None] * x[:, None, :]
    xs1 = x[:, :, None] * S1[:, None, :]
    # Each term symmetric by construction (a + a^T), so H is exactly symmetric.
    Wrr = xx * S0[:, None, None] - (xs1 + np.swapaxes(xs1, 1, 2)) + S2  # sum W r_i r_j
    Ear = A[:, :, None] * x[:, None, :] - np.swapaxes(B, 1, 2)  # sum E a_g,i r_j
    H = (Wrr - (Ear + np.swapaxes(Ear, 1, 2))) * inv_l2
    H[:, [0, 1, 2], [0, 1, 2]] -= S0[:, None]
    H *= inv_l2
    return S0, grad, H


CONTRACTION_COLUMNS = 10
"""Columns of :func:`contraction_coefficients`: 1, xs (3), xs_i xs_j for i <= j (6)."""
_PAIR = ((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2))
_PAIR_COL = np.array([[4, 7, 8], [7, 5, 9], [8, 9, 6]])  # column of xs_i xs_j in the above


def contraction_coefficients(xs: FloatArray) -> FloatArray:
    """Per-point coefficients Y (N, 10) = [1, xs, xs_i xs_j (i <= j)] for
    :func:`contract_dk_moments`.

    xs (N, 3) must be centred near the data like the query points (see sq_exp): the expansion
    below multiplies coordinates, so its round-off grows with |x|^2 / l^2.
    """
    N = xs.shape[0]
    Y = np.empty((N, CONTRACTION_COLUMNS))
    Y[:, 0] = 1.0
    Y[:, 1:4] = xs
    for k, (i, j) in enumerate(_PAIR):
        np.multiply(xs[:, i], xs[:, j], out=Y[:, 4 + k])
    return Y


def contraction_moments(P: FloatArray, Y: FloatArray, T0: FloatArray, Tg: FloatArray) -> None:
    """The moments of the weighted planes P (4, M, N) for :func:`contract_dk_from_moments`.

    Writes T0 (M, 4) = P_f @ Y[:, :4] and Tg (3, M, 10) with Tg[j] = P_gj @ Y (any strides).
    """
    _, M, N = P.shape
    np.matmul(P[0], Y[:, :4], out=T0)
    Tg[...] = (P[1:].reshape(3 * M, N) @ Y).reshape(3, M, CONTRACTION_COLUMNS)


def contract_dk_from_moments(
    x: FloatArray, T0: FloatArray, Tg: FloatArray, length_scale: float
) -> FloatArray:
    """(dk*/dx)^T w (M, 3) from the moments of :func:`contraction_moments`.

    With P[c, m, s] = E_ms w_{m,s,c} (c = f, dx, dy, dz) and r = x_m - xs_s, the sum
    l^2 g_i = sum_s P_gi - r_i (P_f + P_g . r / l^2) expands in x into the moments
    A_c = sum_s P_c, B_ci = sum_s P_c xs_i and H_i = sum_sj P_gj xs_j xs_i:
    l^2 g_i = A_i - x_i A_0 + B_0i - (x_i (x . A_g - tr B_g) - sum_j x_j B_ji + H_i) / l^2.
    x (M, 3) must be centred like xs: round-off grows like |x|^2 / l^2 times the terms.
    """
    inv_l2 = 1.0 / (length_scale * length_scale)
    Ag = Tg[:, :, 0].T  # (M, 3): A_j
    B = Tg[:, :, 1:4]  # (3, M, 3): [j, m, i] = B_ji
    trB = B[0, :, 0] + B[1, :, 1] + B[2, :, 2]
    H = Tg[0][:, _PAIR_COL[0]] + Tg[1][:, _PAIR_COL[1]] + Tg[2][:, _PAIR_COL[2]]
    H += x * (np.einsum("mj,mj->m", x, Ag) - trB)[:, None]
    H -= np.einsum("mj,jmi->mi", x, B)
    g = Ag - x * T0[:, :1]
    g += T0[:, 1:4]
    g -= inv_l2 * H
    g *= inv_l2
    return g


def contract_dk_moments(
    x: FloatArray, P: FloatArray, Y: FloatArray, length_scale: float
) -> FloatArray:
    """(dk*(x_m)/dx)^T w_m from the weighted planes P = E * w, by small GEMMs, shape (M, 3).

    P (4, M, N): P[c, m, s] = E_ms w_{m,s,c} (c = f, dx, dy, dz; points in the order of Y);
    Y (N, 10) from :func:`contraction_coefficients`; x (M, 3) centred like xs. Four
    (M, N) @ (N, <= 10) products replace the per-element arithmetic over (M, N, 3)
    (see :func:`contract_dk_from_moments` for the expansion).
    """
    M = P.shape[1]
    T0 = np.empty((M, 4))
    Tg = np.empty((3, M, CONTRACTION_COLUMNS))
    contraction_moments(P, Y, T0, Tg)
    return contract_dk_from_moments(x, T0, Tg, length_scale)


def fill_query_coefficients(S: FloatArray, pc: FloatArray, l: float, sp: float) -> None:
    """The query GEMM's coefficients of k contacts pc (k, 3) (centred) into S (5, k, 4), so
    that [x, 1, -|x|^2 / 2l^2] @ S gives, per observation, the log-kernel argument (value
    observations: x.xs / l^2 - |xs|^2 / 2l^2 - |x|^2 / 2l^2 + log sp^2) or (x_j - xs_j) / l^2
    (gradient observation j) (x, xs centred)."""
    inv_l2 = 1.0 / (l * l)
    S[...] = 0.0
    S[:3, :, 0] = pc.T * inv_l2
    S[3, :, 0] = -0.5 * inv_l2 * np.einsum("ij,ij->i", pc, pc) + 2.0 * np.log(sp)
    S[4, :, 0] = 1.0
    for j in range(3):
        S[j, :, 1 + j] = inv_l2
        S[3, :, 1 + j] = -inv_l2 * pc[:, j]
