"""The test oracle of the stacked QP: H, g and the constraint rows from one big dense stacked
Jacobian, built row by row with Python loops (slow, obviously right; for small T)."""

from __future__ import annotations

import numpy as np

from uagrasp.taskspace.problem import Evaluation, Kind, TrajectoryProblem


def _row_blocks(problem: TrajectoryProblem, term, J: np.ndarray, k: int) -> np.ndarray:
    """The dense rows (d, T m) of one knot k of a term: its window's Jacobian blocks placed
    at their knots (the fixed start, knot 0, has no columns)."""
    T, free = problem.T, problem.free
    m = free.size
    Jk = J[k][:, None, :] if J.ndim == 3 else J[k]  # (d, o + 1, nv)
    out = np.zeros((Jk.shape[0], T * m))
    t = int(term.knots[k])
    for a in range(term.order + 1):
        knot = max(t - term.order + a, 0)
        if knot >= 1:
            out[:, (knot - 1) * m:knot * m] += Jk[:, a, free]
    return out


def dense_reference(problem: TrajectoryProblem, ev: Evaluation, damping: float
                    ) -> tuple[np.ndarray, np.ndarray]:
    """H and g of the cost terms and the transition metric, plus damping."""
    T, free = problem.T, problem.free
    m = free.size
    rows, rhs = [], []
    for term in problem.terms:
        if term.kind is not Kind.COST:
            continue
        r, J = ev.residuals[term.name], ev.jacobians[term.name]
        for k in range(len(term.knots)):
            rows.append(_row_blocks(problem, term, J, k))
            rhs.append(r[k])
    S = np.sqrt(problem.c_w * problem.metric)[free]
    for t in range(1, T + 1):
        block = np.zeros((m, T * m))
        block[:, (t - 1) * m:t * m] = np.diag(S)
        if t > 1:
            block[:, (t - 2) * m:(t - 1) * m] = -np.diag(S)
        rows.append(block)
        rhs.append(ev.transition[t - 1, free])
    A = np.vstack(rows)
    b = np.concatenate(rhs)
    return A.T @ A + damping * np.eye(T * m), A.T @ b


def dense_constraints(problem: TrajectoryProblem, ev: Evaluation, kind: Kind
                      ) -> tuple[np.ndarray, np.ndarray]:
    """All rows (zero ones included) J dq (= or <=) -g of the terms of ``kind``."""
    rows, rhs = [], []
    for term in problem.terms:
        if term.kind is not kind:
            continue
        g, J = ev.constraints[term.name]
        for k in range(len(term.knots)):
            rows.append(_row_blocks(problem, term, J, k))
            rhs.append(-g[k])
    if not rows:
        return np.zeros((0, problem.T * problem.free.size)), np.zeros(0)
    return np.vstack(rows), np.concatenate(rhs)
