"""Points rigidly attached to task frames, and their Jacobians, vectorised over knots."""

from __future__ import annotations

import numpy as np

from uagrasp import kernels
from uagrasp.taskspace.tasks.base import KnotStates
from uagrasp.types import FloatArray


def frame_points(knots: KnotStates, frames: list[int], offsets: FloatArray
                 ) -> tuple[FloatArray, FloatArray]:
    """World points x = p_f + R_f o and their Jacobians for each (frame, offset) pair.

    Args:
        frames: frame row per point, (m,).
        offsets: offsets in the frame, (m, 3), metres.

    Returns:
        x (K, m, 3) and J_x (K, m, 3, nv), with J_x = J_lin - [R o]x J_ang.
    """
    if kernels.compiled():
        from uagrasp.robot import _jit  # numba's import, only when used

        K, m = len(knots), len(frames)
        x, Jx = np.empty((K, m, 3)), np.empty((K, m, 3, knots.nv))
        c = np.ascontiguousarray
        _jit.frame_points(c(knots.rotations), c(knots.positions), c(knots.jacobians),
                          np.asarray(frames, dtype=np.int64), c(offsets, dtype=float), x, Jx)
        return x, Jx
    R = knots.rotations[:, frames]  # (K, m, 3, 3)
    arm = np.einsum("kmij,mj->kmi", R, offsets)
    x = knots.positions[:, frames] + arm
    J = knots.jacobians[:, frames]  # (K, m, 6, nv)
    # J_ang x arm column by column, written out: np.cross moves axes and broadcasts, which
    # costs more than the products on these small arrays (the planner calls this per term).
    w, a = J[:, :, 3:, :], arm[..., None]
    Jx = J[:, :, :3, :].copy()
    Jx[:, :, 0] += w[:, :, 1] * a[:, :, 2] - w[:, :, 2] * a[:, :, 1]
    Jx[:, :, 1] += w[:, :, 2] * a[:, :, 0] - w[:, :, 0] * a[:, :, 2]
    Jx[:, :, 2] += w[:, :, 0] * a[:, :, 1] - w[:, :, 1] * a[:, :, 0]
    return x, Jx
