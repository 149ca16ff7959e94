"""Relaxation of the linearised rows: their violation, the least-norm correction, and
``relax`` (Vardi's / Omojokun's: ask only what the trust region allows)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from uagrasp.taskspace.qp.assembly import QP
from uagrasp.types import FloatArray


def linear_violation(qp: QP, x: FloatArray) -> float:
    """sum |A x - b| + sum max(0, C x - u): the linearised rows' violation at the step x."""
    out = 0.0
    if qp.A.shape[0]:
        out += float(np.sum(np.abs(qp.A @ x - qp.b)))
    if qp.C.shape[0]:
        out += float(np.sum(np.maximum(qp.C @ x - qp.u, 0.0)))
    return out


def least_norm_correction(qp: QP) -> FloatArray | None:
    """d = J^T (J J^T)^-1 v, the least-norm step that satisfies the equality rows and the
    violated inequality rows as equalities (J, v: those rows of A, C and b, u); None when
    there are none or J J^T is singular."""
    violated = qp.u < 0
    if qp.A.shape[0] == 0 and not violated.any():
        return None
    # Dense: a few dozen rows of a few hundred columns. scipy.sparse's row slicing, stacking
    # and products cost ~1 ms of bookkeeping here, the dense products a few microseconds.
    J = np.vstack([qp.A.toarray(), qp.C.toarray()[violated]])
    v = np.concatenate([qp.b, qp.u[violated]])
    G = J @ J.T
    G[np.diag_indices_from(G)] += 1e-12 * max(1.0, float(np.trace(G)))
    try:
        return J.T @ np.linalg.solve(G, v)
    except np.linalg.LinAlgError:
        return None


def relax(qp: QP, radius: float) -> QP:
    """The rows relaxed so that the correction of the current violation fits in ``radius``.

    The least-norm step that removes the violation of the equality rows and of the violated
    inequality rows (d = -J^T (J J^T)^-1 v) is computed; if its largest entry exceeds
    ``radius``, only the fraction theta = radius / |d|_inf of each violation is asked for:
    A dq = theta b, C dq <= u + (1 - theta) max(-u, 0). A QP in a trust region then stays
    feasible, where the full rows (a reach target 0.5 m away) would not be.
    """
    d = least_norm_correction(qp)
    if d is None:
        return qp
    norm = float(np.max(np.abs(d), initial=0.0))
    if norm <= radius:
        return qp
    theta = radius / norm
    return replace(qp, b=theta * qp.b, u=qp.u + (1.0 - theta) * np.maximum(-qp.u, 0.0))
