"""Compiled (numba) twin of the GPISP's mean reads: psi, grad psi and the analytic Hessian.

The numpy reference is gpisp/kernel.py (``mean_gradient_from`` and
``mean_gradient_hessian_from``), which expands the sums over the contacts into GEMMs with
polynomial coefficients. Here the kernel matrix E still comes from numpy (``sq_exp``: one GEMM
and a vectorised exp, which a scalar compiled loop does not beat), and each query point sums
over the contacts directly in one pass, which LLVM vectorises: no (M, N) temporaries beyond E
and no per-column GEMM calls.
"""

from __future__ import annotations

import numpy as np

from uagrasp.kernels import jit, register_warm_up


@jit(reassociate=True)
def mean_sums(x, xs, E, C, length_scale, hessian, mean, grad, hess):
    """psi - mu0 into mean (M,), grad psi into grad (M, 3) and, if ``hessian``, the Hessian
    into hess (M, 3, 3), at the M centred points x (M, 3), from the centred contacts xs (N, 3),
    the kernel matrix E (M, N) (kernel.sq_exp) and the coefficients C (N, 16) of
    kernel.mean_gradient_coefficients (b = C[:, 0], a_g = C[:, 1:4]):

        psi - mu0 = sum_s E u,  grad = sum_s E (a_g - r u) / l^2,
        Hess_ij = sum_s E / l^2 [r_i r_j u / l^2 - (a_g,i r_j + r_i a_g,j) / l^2 - delta_ij u],

    r = x - xs_s, u = b_s + a_g,s . x / l^2 (kernel.mean_gradient_hessian_from)."""
    M, N = E.shape
    inv_l2 = 1.0 / (length_scale * length_scale)
    for m in range(M):
        x0, x1, x2 = x[m, 0], x[m, 1], x[m, 2]
        psi = g0 = g1 = g2 = 0.0
        h00 = h01 = h02 = h11 = h12 = h22 = 0.0
        for s in range(N):
            r0, r1, r2 = x0 - xs[s, 0], x1 - xs[s, 1], x2 - xs[s, 2]
            e = E[m, s]
            a0, a1, a2 = C[s, 1], C[s, 2], C[s, 3]
            Eu = e * (C[s, 0] + inv_l2 * (a0 * x0 + a1 * x1 + a2 * x2))
            psi += Eu
            g0 += e * a0 - Eu * r0
            g1 += e * a1 - Eu * r1
            g2 += e * a2 - Eu * r2
            if hessian:
                w = Eu * inv_l2
                v = e * inv_l2
                h00 += w * r0 * r0 - 2.0 * v * a0 * r0 - Eu
                h11 += w * r1 * r1 - 2.0 * v * a1 * r1 - Eu
                h22 += w * r2 * r2 - 2.0 * v * a2 * r2 - Eu
                h01 += w * r0 * r1 - v * (a0 * r1 + r0 * a1)
                h02 += w * r0 * r2 - v * (a0 * r2 + r0 * a2)
                h12 += w * r1 * r2 - v * (a1 * r2 + r1 * a2)
        mean[m] = psi
        grad[m, 0], grad[m, 1], grad[m, 2] = g0 * inv_l2, g1 * inv_l2, g2 * inv_l2
        if hessian:
            hess[m, 0, 0], hess[m, 1, 1], hess[m, 2, 2] = h00 * inv_l2, h11 * inv_l2, h22 * inv_l2
            hess[m, 0, 1] = hess[m, 1, 0] = h01 * inv_l2
            hess[m, 0, 2] = hess[m, 2, 0] = h02 * inv_l2
            hess[m, 1, 2] = hess[m, 2, 1] = h12 * inv_l2


@jit(reassociate=True)
def posterior(x, xs, C, R, obs, length_scale, signal_std, mean, grad, var, vgrad):
    """The full posterior at a few centred points x (M, 3), as GPISP._query_chunk computes it:
    psi - mu0 into mean, grad psi into grad, V = sp^2 - |L^-1 k*|^2 into var and
    grad V = -2 (dk*/dx)^T G^-1 k* into vgrad.

    xs (N, 3) the centred contacts, C (N, 16) kernel.mean_gradient_coefficients, R (n, n) the
    lower-triangular L^-1 (n = 4N, in R's observation order), obs (N, 4) the index in that
    order of each contact's observations [f, df/dx, df/dy, df/dz]. k* per observation: E for
    f(xs) and E r_j / l^2 for d_j f(xs) (r = x - xs); (dk*/dx)^T w = sum_s E_s / l^2
    [w_g,s - r_s (w_f,s + w_g,s . r_s / l^2)] (docs/gpisp.md). The two triangular products
    run over all M points at once (the innermost loop over the points); for the planner's
    few points and contacts they cost less than the BLAS calls' set-up."""
    M, N = x.shape[0], xs.shape[0]
    n = 4 * N
    inv_l2 = 1.0 / (length_scale * length_scale)
    half = 0.5 * inv_l2
    sp2 = signal_std * signal_std
    K = np.empty((n, M))  # k*, then G^-1 k*
    Z = np.zeros((n, M))  # L^-1 k*
    E = np.empty((N, M))
    r = np.empty((N, M, 3))
    for m in range(M):
        psi = g0 = g1 = g2 = 0.0
        for s in range(N):
            for i in range(3):
                r[s, m, i] = x[m, i] - xs[s, i]
            e = sp2 * np.exp(-half * (r[s, m, 0] * r[s, m, 0] + r[s, m, 1] * r[s, m, 1]
                                      + r[s, m, 2] * r[s, m, 2]))
            E[s, m] = e
            K[obs[s, 0], m] = e
            for j in range(3):
                K[obs[s, 1 + j], m] = e * r[s, m, j] * inv_l2
            a0, a1, a2 = C[s, 1], C[s, 2], C[s, 3]
            Eu = e * (C[s, 0] + inv_l2 * (a0 * x[m, 0] + a1 * x[m, 1] + a2 * x[m, 2]))
            psi += Eu
            g0 += e * a0 - Eu * r[s, m, 0]
            g1 += e * a1 - Eu * r[s, m, 1]
            g2 += e * a2 - Eu * r[s, m, 2]
        mean[m] = psi
        grad[m, 0], grad[m, 1], grad[m, 2] = g0 * inv_l2, g1 * inv_l2, g2 * inv_l2
    for j in range(n):  # Z = R K
        for i in range(j, n):
            rij = R[i, j]
            for m in range(M):
                Z[i, m] += rij * K[j, m]
    for m in range(M):
        zz = 0.0
        for i in range(n):
            zz += Z[i, m] * Z[i, m]
        var[m] = sp2 - zz
    for j in range(n):  # K = R^T Z = G^-1 k*
        for m in range(M):
            K[j, m] = 0.0
        for i in range(j, n):
            rij = R[i, j]
            for m in range(M):
                K[j, m] += rij * Z[i, m]
    for m in range(M):
        v0 = v1 = v2 = 0.0
        for s in range(N):
            wf = K[obs[s, 0], m]
            w0, w1, w2 = K[obs[s, 1], m], K[obs[s, 2], m], K[obs[s, 3], m]
            r0, r1, r2 = r[s, m, 0], r[s, m, 1], r[s, m, 2]
            t = wf + inv_l2 * (w0 * r0 + w1 * r1 + w2 * r2)
            v0 += E[s, m] * (w0 - r0 * t)
            v1 += E[s, m] * (w1 - r1 * t)
            v2 += E[s, m] * (w2 - r2 * t)
        c = -2.0 * inv_l2
        vgrad[m, 0], vgrad[m, 1], vgrad[m, 2] = c * v0, c * v1, c * v2


@register_warm_up
def _warm_up() -> None:
    x = np.zeros((1, 3))
    for hessian in (False, True):
        mean_sums(x, x, np.ones((1, 1)), np.ones((1, 16)), 0.1, hessian, np.empty(1),
                  np.empty((1, 3)), np.empty((1, 3, 3)))
    R = np.asfortranarray(np.eye(8))[:4, :4]  # the model's view into its buffer
    posterior(x, x, np.ones((1, 16)), R, np.arange(4).reshape(1, 4), 0.1, 1.0, np.empty(1),
              np.empty((1, 3)), np.empty(1), np.empty((1, 3)))


__all__ = ["mean_sums", "posterior"]
