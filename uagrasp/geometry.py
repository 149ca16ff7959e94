"""Small geometric operations that more than one layer needs (gpisp and taskspace, which know
nothing of each other), each written once."""

from __future__ import annotations

import numpy as np

from uagrasp.types import FloatArray


def tangential(v: FloatArray, n: FloatArray, min_norm: float = 1e-12) -> FloatArray:
    """The paper's tangential projection (IV-B): v_t = v - ((n . v) / |n|^2) n, row-wise.

    "Maximise variance, keeping constant distance to the surface": with v = grad V and
    n = grad psi, v_t is orthogonal to n. No input checks (the planner's hot path); the
    checked public form is ``uagrasp.gpisp.tangential``.

    Args:
        v: (..., 3) vectors to project (e.g. variance gradients).
        n: (..., 3) the directions to remove (e.g. mean gradients; need not be unit).
        min_norm: where |n| <= min_norm there is no surface direction to keep: v is returned
            unchanged at those rows (far from all contacts grad psi -> 0).

    Returns:
        v_t, the shape of v.
    """
    nn = np.sum(n * n, axis=-1, keepdims=True)
    ok = nn > min_norm * min_norm
    coef = np.where(ok, np.sum(n * v, axis=-1, keepdims=True) / np.where(ok, nn, 1.0), 0.0)
    return v - coef * n


__all__ = ["tangential"]
