"""A deliberately naive GP-with-derivatives reference for the gpisp tests.

Written from the kernel formulas with explicit loops over point pairs, a dense 4N x 4N Gram
matrix and numpy.linalg.solve: slow, but independent of gpisp.kernel and gpisp.model.
"""

from __future__ import annotations

import numpy as np


def k_blocks(a: np.ndarray, b: np.ndarray, l: float, sp: float) -> np.ndarray:
    """4 x 4 covariance block between [f, grad f] at a and [f, grad f] at b."""
    r = a - b
    k = sp * sp * np.exp(-(r @ r) / (2 * l * l))
    blk = np.empty((4, 4))
    blk[0, 0] = k
    blk[0, 1:] = k * r / l**2  # cov(f(a), d_j f(b)) = dk/db_j
    blk[1:, 0] = -k * r / l**2  # cov(d_i f(a), f(b)) = dk/da_i
    blk[1:, 1:] = k * (np.eye(3) / l**2 - np.outer(r, r) / l**4)
    return blk


def gram(points: np.ndarray, l: float, sp: float) -> np.ndarray:
    n = len(points)
    G = np.empty((4 * n, 4 * n))
    for s in range(n):
        for t in range(n):
            G[4 * s : 4 * s + 4, 4 * t : 4 * t + 4] = k_blocks(points[s], points[t], l, sp)
    return G


def kstar(x: np.ndarray, points: np.ndarray, l: float, sp: float) -> np.ndarray:
    """cov(f(x), observations), (4N,)."""
    return np.concatenate([k_blocks(x, p, l, sp)[0] for p in points])


def dkstar(x: np.ndarray, points: np.ndarray, l: float, sp: float) -> np.ndarray:
    """d k*(x) / dx, (4N, 3): rows of cov(d_i f(x), observations), transposed."""
    return np.concatenate([k_blocks(x, p, l, sp)[1:].T for p in points])


def posterior(x, points, normals, l, sp, mu0, vnoise, gnoise):
    """Mean, gradient, variance, variance gradient at points x (M, 3) by dense solves."""
    n = len(points)
    G = gram(points, l, sp) + np.diag(
        np.column_stack([np.broadcast_to(vnoise, n) ** 2]
                        + [np.broadcast_to(gnoise, n) ** 2] * 3).ravel()
    )
    y = np.column_stack([np.full(n, -mu0), normals]).ravel()  # y - prior mean
    alpha = np.linalg.solve(G, y)
    out = []
    for xm in x:
        k = kstar(xm, points, l, sp)
        dk = dkstar(xm, points, l, sp)
        w = np.linalg.solve(G, k)
        out.append((mu0 + k @ alpha, dk.T @ alpha, sp * sp - k @ w, -2.0 * dk.T @ w))
    mean, grad, var, vgrad = (np.array(v) for v in zip(*out))
    return mean, grad, var, vgrad
