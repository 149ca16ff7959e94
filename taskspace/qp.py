"""The stacked Gauss-Newton QP over the whole trajectory, and the solvers behind it.

Variables: the step dq of knots 1..T, stacked (n = T nv). The QP is

    minimise 1/2 dq^T H dq + g^T dq   subject to   lb <= dq <= ub  (joint limits),

with H = sum J^T J (block diagonal, one GEMM per term over all its knots) + the transition
metric (block tridiagonal) + lambda I (Levenberg-Marquardt damping). Its sparsity pattern is
the same block-tridiagonal pattern at every iteration; only the values change, so the solver is
set up once and warm-started.
"""

from __future__ import annotations

import functools
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.linalg
import scipy.sparse as sp

from uagrasp.taskspace.problem import Evaluation, TrajectoryProblem
from uagrasp.errors import InputError, SolverError
from uagrasp.types import FloatArray


@dataclass(frozen=True)
class QP:
    """One stacked QP in the solver's language: H (n, n) dense, g (n,), box lb <= x <= ub."""

    H: FloatArray
    g: FloatArray
    lb: FloatArray
    ub: FloatArray
    n_knots: int
    nv: int


def assemble(problem: TrajectoryProblem, ev: Evaluation, damping: float) -> QP:
    """Stack the Gauss-Newton QP at an evaluation (see module docstring)."""
    T, nv = problem.T, problem.robot.nv
    Hd = np.zeros((T, nv, nv))
    gd = np.zeros((T, nv))
    for term in problem.terms:
        r, J = ev.residuals[term.name], ev.jacobians[term.name]
        t = term.knots - 1
        # Distinct knots within a term, so plain fancy-index accumulation is exact.
        Hd[t] += np.einsum("kdi,kdj->kij", J, J)
        gd[t] += np.einsum("kdi,kd->ki", J, r)
    s2 = problem.c_w * problem.metric
    res = ev.transition * np.sqrt(problem.c_w * problem.metric)  # = s2 (q_t - q_{t-1})
    gd += res
    gd[:-1] -= res[1:]
    diag = np.full((T, nv), 2.0) * s2
    diag[-1] = s2
    diag += damping
    H = np.zeros((T, nv, T, nv))
    k = np.arange(T)
    H[k, :, k, :] = Hd
    ii = np.arange(nv)
    H[k[:, None], ii[None, :], k[:, None], ii[None, :]] += diag
    if T > 1:
        H[k[1:, None], ii[None, :], k[:-1, None], ii[None, :]] = -s2
        H[k[:-1, None], ii[None, :], k[1:, None], ii[None, :]] = -s2
    X = ev.trajectory[1:]
    lb = (problem.robot.lower - X).ravel()
    ub = (problem.robot.upper - X).ravel()
    # Knots exactly at a limit would give lb > 0 by roundoff; the step must stay feasible.
    lb = np.minimum(lb, 0.0)
    ub = np.maximum(ub, 0.0)
    return QP(H.reshape(T * nv, T * nv), gd.ravel(), lb, ub, T, nv)


def dense_reference(problem: TrajectoryProblem, ev: Evaluation, damping: float) -> tuple[FloatArray, FloatArray]:
    """H and g from one big stacked Jacobian (naive dense build; for tests on small T)."""
    T, nv = problem.T, problem.robot.nv
    rows, rhs = [], []
    for term in problem.terms:
        r, J = ev.residuals[term.name], ev.jacobians[term.name]
        for k, t in enumerate(term.knots):
            block = np.zeros((J.shape[1], T * nv))
            block[:, (t - 1) * nv:t * nv] = J[k]
            rows.append(block)
            rhs.append(r[k])
    S = np.sqrt(problem.c_w * problem.metric)
    for t in range(1, T + 1):
        block = np.zeros((nv, T * nv))
        block[:, (t - 1) * nv:t * nv] = np.diag(S)
        if t > 1:
            block[:, (t - 2) * nv:(t - 1) * nv] = -np.diag(S)
        rows.append(block)
        rhs.append(ev.transition[t - 1])
    A = np.vstack(rows)
    b = np.concatenate(rhs)
    return A.T @ A + damping * np.eye(T * nv), A.T @ b


@functools.lru_cache(maxsize=8)
def _pattern(n_knots: int, nv: int) -> tuple[FloatArray, FloatArray, FloatArray]:
    """The fixed CSC pattern of H: full nv x nv diagonal blocks and diagonal off-diagonal
    blocks (the transition metric is diagonal). Returns (flat indices into the C-ordered dense
    H, row indices, column pointers), columns in order and rows sorted within each column."""
    n = n_knots * nv
    block = np.arange(n) // nv
    offset = np.arange(n) % nv
    mask = (block[:, None] == block[None, :]) | (
        (np.abs(block[:, None] - block[None, :]) == 1) & (offset[:, None] == offset[None, :]))
    cols, rows = np.nonzero(mask.T)  # column-major: for each column, its rows ascending
    indptr = np.concatenate([[0], np.cumsum(mask.sum(axis=0))])
    return rows * n + cols, rows, indptr


def sparse_hessian(qp: QP) -> sp.csc_matrix:
    """H as CSC with the same pattern at every iteration, explicit zeros included.

    ProxSuite's sparse ``update`` silently keeps the previous H when the pattern of the new
    one differs, and ``csc_matrix(dense)`` drops entries that happen to be exactly zero (a
    hinge row that is inactive at this iteration), so the pattern must not depend on values.
    """
    flat, rows, indptr = _pattern(qp.n_knots, qp.nv)
    n = qp.H.shape[0]
    if n != qp.n_knots * qp.nv:
        raise InputError(f"QP: H is {qp.H.shape}, expected n_knots * nv = {qp.n_knots * qp.nv}")
    data = np.ascontiguousarray(qp.H).ravel()[flat]
    if np.count_nonzero(data) != np.count_nonzero(qp.H):
        raise InputError("QP: H has entries outside the block-tridiagonal pattern of assemble()")
    return sp.csc_matrix((data, rows, indptr), shape=(n, n))


def banded_solve(qp: QP) -> FloatArray | None:
    """The unconstrained minimiser by a banded Cholesky of H (bandwidth 2 nv - 1).

    If it satisfies the box it is the QP's solution (the QP is convex), and no iterative solve
    is needed. Returns None if H is not positive definite.
    """
    n, u = qp.H.shape[0], 2 * qp.nv - 1
    u = min(u, n - 1)
    ab = np.zeros((u + 1, n))
    for k in range(u + 1):
        ab[u - k, k:] = np.diagonal(qp.H, k)
    try:
        return scipy.linalg.solveh_banded(ab, -qp.g, check_finite=False)
    except np.linalg.LinAlgError:
        return None


@dataclass(frozen=True)
class QPSolution:
    x: FloatArray
    status: str
    iterations: int
    seconds: float


class QPSolver:
    """Solves the stacked QP with a fixed pattern; one instance per trajectory problem size.

    Args:
        backend: "proxsuite-sparse" (ProxSuite's sparse solver on the fixed block-tridiagonal
            pattern; the default: 1.25 vs 4.3 ms per QP at T = 20 and 3.5 vs 26.5 ms at T = 50
            against the dense one in benchmarks/bench_planner.py, and bit-identical from one
            process to the next, which the dense solver is not), "proxsuite" (ProxSuite dense
            with box constraints), or any qpsolvers solver name ("piqp", "osqp", "clarabel",
            "proxqp", ...).
        eps_abs: absolute tolerance handed to the solver.
        max_iter: iteration bound of the QP solver (ProxSuite does not detect infeasibility on
            its own; our box always contains dq = 0, so it is never infeasible).
        unconstrained_first: try the banded Cholesky minimiser first and return it when it is
            inside the box (exact, and ~50x cheaper than an iterative solve).
    """

    def __init__(self, backend: str = "proxsuite-sparse", eps_abs: float = 1e-7, max_iter: int = 2000,
                 unconstrained_first: bool = True):
        self.backend = backend
        self.eps_abs = float(eps_abs)
        self.max_iter = int(max_iter)
        self.unconstrained_first = unconstrained_first
        self._qp: Any = None
        self._n = -1
        if backend not in ("proxsuite", "proxsuite-sparse"):
            import qpsolvers

            if backend not in qpsolvers.available_solvers:
                raise InputError(f"QP backend {backend!r} is not installed; available: "
                                 f"proxsuite, proxsuite-sparse, {sorted(qpsolvers.available_solvers)}")

    def solve(self, qp: QP) -> QPSolution:
        t0 = time.perf_counter()
        if self.unconstrained_first:
            x = banded_solve(qp)
            if x is not None and np.all(x >= qp.lb - 1e-12) and np.all(x <= qp.ub + 1e-12):
                return QPSolution(x, "unconstrained", 0, time.perf_counter() - t0)
        if self.backend == "proxsuite":
            x, status, it = self._proxsuite_dense(qp)
        elif self.backend == "proxsuite-sparse":
            x, status, it = self._proxsuite_sparse(qp)
        else:
            x, status, it = self._qpsolvers(qp)
        if x is None or not np.all(np.isfinite(x)):
            raise SolverError(f"QP backend {self.backend!r} failed: {status}", status=status,
                              details={"n": qp.H.shape[0]})
        # Tolerance-level violations of the box are clipped (the step must keep q in limits).
        return QPSolution(np.clip(x, qp.lb, qp.ub), status, it, time.perf_counter() - t0)

    def _proxsuite_dense(self, qp: QP) -> tuple[FloatArray | None, str, int]:
        import proxsuite

        n = qp.H.shape[0]
        if self._qp is None or self._n != n:
            self._qp = proxsuite.proxqp.dense.QP(n, 0, 0, box_constraints=True)
            self._set(self._qp)
            self._qp.init(H=qp.H, g=qp.g, l_box=qp.lb, u_box=qp.ub)
            self._n = n
        else:
            self._qp.settings.initial_guess = proxsuite.proxqp.InitialGuess.WARM_START_WITH_PREVIOUS_RESULT
            self._qp.update(H=qp.H, g=qp.g, l_box=qp.lb, u_box=qp.ub, update_preconditioner=True)
        self._qp.solve()
        return self._prox_result(self._qp)

    def _proxsuite_sparse(self, qp: QP) -> tuple[FloatArray | None, str, int]:
        import proxsuite

        n = qp.H.shape[0]
        H = sparse_hessian(qp)
        C = sp.identity(n, format="csc")
        if self._qp is None or self._n != n:
            self._qp = proxsuite.proxqp.sparse.QP(n, 0, n)
            self._set(self._qp)
            self._qp.init(H=H, g=qp.g, C=C, l=qp.lb, u=qp.ub)
            self._n = n
        else:
            self._qp.settings.initial_guess = proxsuite.proxqp.InitialGuess.WARM_START_WITH_PREVIOUS_RESULT
            self._qp.update(H=H, g=qp.g, l=qp.lb, u=qp.ub)
        self._qp.solve()
        return self._prox_result(self._qp)

    def _set(self, solver: Any) -> None:
        solver.settings.eps_abs = self.eps_abs
        solver.settings.eps_rel = 0.0
        solver.settings.max_iter = self.max_iter
        solver.settings.verbose = False

    @staticmethod
    def _prox_result(solver: Any) -> tuple[FloatArray | None, str, int]:
        import proxsuite

        status = solver.results.info.status
        ok = status in (proxsuite.proxqp.QPSolverOutput.PROXQP_SOLVED,
                        proxsuite.proxqp.QPSolverOutput.PROXQP_SOLVED_CLOSEST_PRIMAL_FEASIBLE)
        name = str(status).split(".")[-1]
        return (np.array(solver.results.x) if ok else None), name, int(solver.results.info.iter)

    def _qpsolvers(self, qp: QP) -> tuple[FloatArray | None, str, int]:
        import qpsolvers

        P = sparse_hessian(qp)  # sorted, duplicate-free indices (PIQP silently fails otherwise)
        problem = qpsolvers.Problem(P, qp.g, lb=qp.lb, ub=qp.ub)
        kwargs: dict[str, Any] = {}
        if self.backend == "osqp":
            import osqp

            # OSQP 1.x renamed "polish" (the old name still works but warns).
            polish = "polish" if int(osqp.__version__.split(".")[0]) < 1 else "polishing"
            kwargs = {"eps_abs": self.eps_abs, "eps_rel": 0.0, "max_iter": self.max_iter * 10,
                      polish: True}
        elif self.backend == "piqp":
            # Same tolerance as the other backends (PIQP's defaults are 1e-8 abs / 1e-9 rel).
            kwargs = {"eps_abs": self.eps_abs, "eps_rel": 0.0, "max_iter": self.max_iter}
        sol = qpsolvers.solve_problem(problem, solver=self.backend, **kwargs)
        extras = getattr(sol, "extras", None) or {}
        info = extras.get("info")
        status = str(getattr(info, "status", extras.get("status", ""))).split(".")[-1]
        iterations = int(getattr(info, "iter", 0) or 0)
        if not sol.found:
            return None, f"not found ({status})" if status else "not found", iterations
        return np.asarray(sol.x), status or "solved", iterations
