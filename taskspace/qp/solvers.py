"""The solvers behind the stacked QP: the banded Cholesky shortcuts and ``QPSolver``'s
backends (ProxSuite dense / sparse, PIQP, and any qpsolvers backend), with the elastic form."""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.linalg
import scipy.sparse as sp

from uagrasp.errors import InputError, SolverError
from uagrasp.taskspace.qp.assembly import QP, ElasticQP
from uagrasp.types import FloatArray

_INF = 1e20  # ProxSuite's "no bound" (an inf would reach its preconditioner)
_QPSOLVERS_ELASTIC = ("piqp", "clarabel", "osqp")  # backends that solve the elastic form themselves


_PBSV = scipy.linalg.get_lapack_funcs(("pbsv",), (np.zeros((3, 3)), np.zeros(3)))[0]


def _solve_band(ab: FloatArray, b: FloatArray, overwrite_ab: bool = False) -> FloatArray:
    """x = H^-1 b for H in upper band form ``ab`` (u + 1, n): LAPACK's banded Cholesky
    (dpbsv), as scipy.linalg.solveh_banded calls it, without that wrapper's checks and
    conversions (a third of a solve of the grasp QP, repeated in every round of the box's
    active set). LinAlgError if H is not positive definite."""
    if ab.shape[0] == 2:  # solveh_banded's tridiagonal branch (LDL^T): the same numbers
        return scipy.linalg.solveh_banded(ab, b, overwrite_ab=overwrite_ab, check_finite=False)
    _, x, info = _PBSV(ab, b, lower=0, overwrite_ab=overwrite_ab, overwrite_b=False)
    if info > 0:
        raise np.linalg.LinAlgError(f"{info}th leading minor not positive definite")
    if info < 0:
        raise ValueError(f"illegal value in argument {-info} of LAPACK's dpbsv")
    return x


def banded_solve(qp: QP) -> FloatArray | None:
    """The unconstrained minimiser by a banded Cholesky of H.

    If it satisfies the box and the constraint rows it is the QP's solution (the QP is
    convex), and no iterative solve is needed. Returns None if H is not positive definite.
    """
    try:
        return _solve_band(qp.pattern.banded(qp.values), -qp.g, overwrite_ab=True)
    except np.linalg.LinAlgError:
        return None


def box_banded_solve(qp: QP, max_rounds: int = 25, unconstrained: FloatArray | None = None
                     ) -> tuple[FloatArray, int] | None:
    """The minimiser of a QP with only its box (no rows) by a primal active set on the banded
    Cholesky: (x, rounds), or None (rows present, H not positive definite, or no convergence
    within ``max_rounds``: the caller then takes an iterative solver). ``unconstrained``: the
    unconstrained minimiser (``banded_solve``), when the caller has it.

    Each round fixes the coordinates that left the box at their bound and frees the fixed ones
    whose multiplier has the wrong sign (grad_i < 0 at a lower bound, > 0 at an upper one),
    then solves H_FF x_F = -g_F - H_FA x_A with the fixed rows and columns of the band replaced
    by the identity: the same banded Cholesky as ``banded_solve``, so a box that binds costs a
    few banded solves instead of an iterative QP. The result satisfies the KKT conditions to
    1e-9 relative (checked): it is the QP's unique solution, H being positive definite.
    """
    if qp.A.shape[0] or qp.C.shape[0]:
        return None
    pat = qp.pattern
    band = pat.banded(qp.values)
    u, n = pat.u, qp.n
    lb, ub, g = qp.lb, qp.ub, qp.g
    H = qp.H
    scale = max(1.0, float(np.abs(g).max(initial=0.0)))
    tol = 1e-9 * scale
    state = np.zeros(n, dtype=np.int8)  # 0 free, -1 at lb, +1 at ub
    shifts = np.arange(1, u + 1)  # the band offsets k of row j's entries H[j, j + k]
    try:
        x = _solve_band(band, -g) if unconstrained is None else unconstrained.copy()
        for rounds in range(1, max_rounds + 1):
            low, high = x < lb, x > ub
            grad = H @ x + g
            # Fixed coordinates whose multiplier says the bound holds them back wrongly.
            release = ((state == -1) & (grad < -tol)) | ((state == 1) & (grad > tol))
            if not (low.any() or high.any() or release.any()):
                return np.clip(x, lb, ub), rounds
            state[low], state[high] = -1, 1
            if not (low.any() or high.any()):
                state[release] = 0
            fixed = np.flatnonzero(state)
            xa = np.zeros(n)
            xa[fixed] = np.where(state[fixed] < 0, lb[fixed], ub[fixed])
            rhs = -g - H @ xa
            rhs[fixed] = xa[fixed]
            ab = band.copy()
            ab[:, fixed] = 0.0  # column j: H[i, j], i <= j
            cols = fixed[None, :] + shifts[:, None]  # row j: H[j, j + k] at ab[u - k, j + k]
            inside = cols < n
            ab[np.broadcast_to((u - shifts)[:, None], cols.shape)[inside], cols[inside]] = 0.0
            ab[u, fixed] = 1.0
            x = _solve_band(ab, rhs, overwrite_ab=True)
            x[fixed] = xa[fixed]
    except np.linalg.LinAlgError:
        return None
    return None


@dataclass(frozen=True)
class QPSolution:
    """x (n,); status; iterations; seconds; multiplier: the largest |dual| of the equality
    and inequality rows (not the box), in the QP's cost units per unit of g (0 if none);
    slack: the linearised violation the elastic QP leaves."""

    x: FloatArray
    status: str
    iterations: int
    seconds: float
    multiplier: float = 0.0
    slack: float = 0.0  # sum of the elastic slacks: the linearised violation left (0: none)


class QPSolver:
    """Solves the stacked QP; one instance per trajectory problem.

    Args:
        backend: "proxsuite-sparse" (ProxSuite's sparse solver on the fixed banded pattern
            plus the constraint rows; the default: 1.25 vs 4.3 ms per QP at T = 20 and 3.5 vs
            26.5 ms at T = 50 against the dense one in benchmarks/bench_planner.py, and
            bit-identical from one process to the next, which the dense solver is not),
            "proxsuite" (ProxSuite dense with box constraints), or any qpsolvers solver name
            ("piqp", "osqp", "clarabel", "proxqp", ...).
        eps_abs: absolute tolerance handed to the solver.
        max_iter: iteration bound of the QP solver.
        unconstrained_first: try the banded Cholesky minimiser first and return it when it is
            inside the box and satisfies every constraint row, with no equality rows (exact,
            and ~50x cheaper than an iterative solve).
        constrained_backend: the backend of QPs with constraint rows (None: ``backend``).
            Default "piqp": on the 46 QPs of a reach-with-clearance plan (T = 20, 140
            variables, 3 equality and 20-50 inequality rows) PIQP's interior point took a
            median 1.1 ms against ProxSuite sparse 10.4, dense 12.7, Clarabel 10.8 and OSQP
            37.9 (which failed 3 of 16); ProxSuite re-sets up its sparse solver whenever the
            active rows change, and converges slowly on the elastic form.
    """

    def __init__(self, backend: str = "proxsuite-sparse", eps_abs: float = 1e-7,
                 max_iter: int = 2000,
                 unconstrained_first: bool = True, constrained_backend: str | None = "piqp"):
        self.backend = backend
        self.constrained_backend = constrained_backend or backend
        self.eps_abs = float(eps_abs)
        self.max_iter = int(max_iter)
        self.unconstrained_first = unconstrained_first
        self._qp: Any = None
        self._key: Any = None
        for name in {backend, self.constrained_backend}:
            if name not in ("proxsuite", "proxsuite-sparse"):
                import qpsolvers

                if name not in qpsolvers.available_solvers:
                    raise InputError(f"QP backend {name!r} is not installed; available: "
                                     f"proxsuite, proxsuite-sparse, "
                                     f"{sorted(qpsolvers.available_solvers)}")

    def solve(self, qp: QP, penalty: float = 1e3, constrained: bool | None = None) -> QPSolution:
        """Solve ``qp``; if its constraint rows cannot all hold, its l1-elastic form
        (ElasticQP) with slack price ``penalty`` (the QP's cost units per unit of g).
        ``constrained`` (default: whether ``qp`` has rows) picks ``constrained_backend``: a
        constrained problem's QPs without active rows still have its trust region as box and
        no damping, on which ProxSuite took 50-140 ms where PIQP takes a few."""
        t0 = time.perf_counter()
        if self.unconstrained_first and qp.A.shape[0] == 0:
            x = banded_solve(qp)
            if x is not None and np.all(x >= qp.lb - 1e-12) and np.all(x <= qp.ub + 1e-12) \
                    and (qp.C.shape[0] == 0 or np.all(qp.C @ x <= qp.u + 1e-12)):
                return QPSolution(x, "unconstrained", 0, time.perf_counter() - t0)
            if x is not None and qp.C.shape[0] == 0 and isinstance(qp, QP):
                # Only the box binds: an active set on the same banded factorisation.
                boxed = box_banded_solve(qp, unconstrained=x)
                if boxed is not None:
                    return QPSolution(boxed[0], "box active set", boxed[1],
                                      time.perf_counter() - t0)
        rows = qp.constrained if constrained is None else constrained
        backend = self.constrained_backend if rows else self.backend
        x, status, it, mult = self._backend(qp, backend)
        if x is None and qp.constrained:
            # The linearised rows cannot all hold in the box (or the solver says so): the
            # elastic form is always feasible and minimises the merit's model instead. Its
            # slack columns make it LP-like, where ProxSuite's proximal method needs
            # thousands of iterations or fails (PROXQP_MAX_ITER_REACHED on KOMO's reach
            # problem) and the interior-point PIQP takes 5 ms: the elastic fallback is PIQP's.
            elastic = ElasticQP.of(qp, penalty)
            x, status, it, _ = self._backend(
                elastic, backend if backend in _QPSOLVERS_ELASTIC else "piqp")
            # The elastic rows' multipliers are the price itself wherever slack is left:
            # they say nothing about the price exactness needs (mu would chase itself).
            status, mult = f"elastic {status}", 0.0
        if x is None or not np.all(np.isfinite(x)):
            raise SolverError(f"QP backend {backend!r} failed: {status}", status=status,
                              details={"n": qp.n, "n_eq": qp.A.shape[0], "n_in": qp.C.shape[0]})
        n = qp.n
        slack = float(np.sum(np.maximum(x[n:], 0.0)))
        # Tolerance-level violations of the box are clipped (the step must keep q in limits).
        return QPSolution(np.clip(x[:n], qp.lb, qp.ub), status, it, time.perf_counter() - t0,
                          mult, slack)

    def _backend(self, qp: QP | ElasticQP, backend: str
                 ) -> tuple[FloatArray | None, str, int, float]:
        if backend == "proxsuite":
            return self._proxsuite_dense(qp)
        if backend == "proxsuite-sparse":
            return self._proxsuite_sparse(qp)
        if backend == "piqp":
            return self._piqp(qp)
        return self._qpsolvers(qp, backend)

    def _piqp(self, qp: QP | ElasticQP) -> tuple[FloatArray | None, str, int, float]:
        """PIQP's sparse interior point, called directly: the same setup as qpsolvers' PIQP
        wrapper (which adds ~0.3 ms of checks and conversions per QP, a third of a solve of
        the constrained plans' 140-variable QPs)."""
        import piqp

        n_eq, n_in = qp.A.shape[0], qp.C.shape[0]
        solver = piqp.SparseSolver()
        solver.settings.verbose = False
        # Same tolerance as the other backends (PIQP's defaults are 1e-8 abs / 1e-9 rel).
        solver.settings.eps_abs = self.eps_abs
        solver.settings.eps_rel = 0.0
        solver.settings.max_iter = self.max_iter
        solver.setup(qp.H, qp.g, qp.A, qp.b, qp.C, None, qp.u, qp.lb, qp.ub)
        status = solver.solve()
        result = solver.result
        name = str(status).split(".")[-1]
        iterations = int(result.info.iter)
        if status != piqp.PIQP_SOLVED:
            return None, f"not found ({name})", iterations, 0.0
        duals = [np.abs(np.asarray(result.y)) if n_eq else np.zeros(0),
                 np.abs(np.asarray(result.z_u)) if n_in else np.zeros(0)]
        mult = max((float(d.max()) for d in duals if d.size), default=0.0)
        return np.array(result.x), name, iterations, mult

    def _proxsuite_dense(self, qp: QP | ElasticQP) -> tuple[FloatArray | None, str, int, float]:
        import proxsuite

        n, n_eq, n_in = qp.g.size, qp.A.shape[0], qp.C.shape[0]
        H = qp.H.toarray()
        A = qp.A.toarray() if n_eq else None
        C = qp.C.toarray() if n_in else None
        args = dict(H=H, g=qp.g, A=A, b=qp.b if n_eq else None, C=C,
                    l=np.full(n_in, -_INF) if n_in else None, u=qp.u if n_in else None,
                    l_box=qp.lb, u_box=np.minimum(qp.ub, _INF))
        key = ("dense", n, n_eq, n_in)
        if self._qp is None or self._key != key:
            self._qp = proxsuite.proxqp.dense.QP(n, n_eq, n_in, box_constraints=True)
            self._set(self._qp, isinstance(qp, ElasticQP))
            self._qp.init(**args)
            self._key = key
        else:
            self._qp.settings.initial_guess = (
                proxsuite.proxqp.InitialGuess.WARM_START_WITH_PREVIOUS_RESULT)
            self._qp.update(**args, update_preconditioner=True)
        self._qp.solve()
        return self._prox_result(self._qp, n_in)

    def _proxsuite_sparse(self, qp: QP | ElasticQP, fresh: bool = False
                          ) -> tuple[FloatArray | None, str, int, float]:
        import proxsuite

        n, n_eq, n_in = qp.g.size, qp.A.shape[0], qp.C.shape[0]
        H = qp.H
        # The box as identity rows in front of the constraint rows (ProxSuite's sparse solver
        # has no separate box).
        C = sp.vstack([sp.identity(n, format="csc"), qp.C], format="csc") if n_in else \
            sp.identity(n, format="csc")
        C.sort_indices()
        l = np.concatenate([qp.lb, np.full(n_in, -_INF)])
        u = np.concatenate([np.minimum(qp.ub, _INF), qp.u])
        A = qp.A if n_eq else None
        b = qp.b if n_eq else None
        # Same pattern (H's is fixed; the rows' is compared exactly): update and warm start.
        key = ("sparse", n, n_eq, n_in, qp.A.indptr.tobytes(), qp.A.indices.tobytes(),
               qp.C.indptr.tobytes(), qp.C.indices.tobytes())
        warm = not (fresh or self._qp is None or self._key != key)
        if not warm:
            self._qp = proxsuite.proxqp.sparse.QP(n, n_eq, n + n_in)
            self._set(self._qp, isinstance(qp, ElasticQP))
            self._qp.init(H=H, g=qp.g, A=A, b=b, C=C, l=l, u=u)
            self._key = key
        else:
            self._qp.settings.initial_guess = (
                proxsuite.proxqp.InitialGuess.WARM_START_WITH_PREVIOUS_RESULT)
            self._qp.update(H=H, g=qp.g, A=A, b=b, C=C, l=l, u=u)
        self._qp.solve()
        result = self._prox_result(self._qp, n_in, skip=n)
        if result[0] is None and warm:
            # A warm start from a far previous solution can end in a false infeasibility
            # verdict: set the solver up afresh once before giving up.
            return self._proxsuite_sparse(qp, fresh=True)
        return result

    def _set(self, solver: Any, elastic: bool = False) -> None:
        # The elastic form's slack columns make it LP-like, on which ProxSuite's proximal
        # method converges slowly to 1e-7 (1,200 iterations on a grasp QP against 32 at 1e-6).
        solver.settings.eps_abs = max(self.eps_abs, 1e-6) if elastic else self.eps_abs
        solver.settings.eps_rel = 0.0
        solver.settings.max_iter = self.max_iter
        solver.settings.verbose = False
        # ProxSuite's infeasibility test misfires on these QPs (relaxed rows in a trust
        # region, and the elastic form, are feasible by construction): it is kept off.
        solver.settings.eps_primal_inf = 1e-14
        solver.settings.eps_dual_inf = 1e-14

    @staticmethod
    def _prox_result(solver: Any, n_in: int, skip: int = 0
                     ) -> tuple[FloatArray | None, str, int, float]:
        import proxsuite

        status = solver.results.info.status
        ok = status in (proxsuite.proxqp.QPSolverOutput.PROXQP_SOLVED,
                        proxsuite.proxqp.QPSolverOutput.PROXQP_SOLVED_CLOSEST_PRIMAL_FEASIBLE)
        name = str(status).split(".")[-1]
        duals = [np.abs(np.asarray(solver.results.y)),
                 np.abs(np.asarray(solver.results.z)[skip:skip + n_in])]
        mult = max((float(d.max()) for d in duals if d.size), default=0.0)
        return ((np.array(solver.results.x) if ok else None), name,
                int(solver.results.info.iter), mult)

    def _qpsolvers(self, qp: QP | ElasticQP, backend: str
                   ) -> tuple[FloatArray | None, str, int, float]:
        import qpsolvers

        n_eq, n_in = qp.A.shape[0], qp.C.shape[0]
        problem = qpsolvers.Problem(qp.H, qp.g, G=qp.C if n_in else None, h=qp.u if n_in else None,
                                    A=qp.A if n_eq else None, b=qp.b if n_eq else None,
                                    lb=qp.lb, ub=qp.ub)
        kwargs: dict[str, Any] = {}
        if backend == "osqp":
            import osqp

            # OSQP 1.x renamed "polish" (the old name still works but warns).
            polish = "polish" if int(osqp.__version__.split(".")[0]) < 1 else "polishing"
            kwargs = {"eps_abs": self.eps_abs, "eps_rel": 0.0, "max_iter": self.max_iter * 10,
                      polish: True}
        elif backend == "piqp":
            # Same tolerance as the other backends (PIQP's defaults are 1e-8 abs / 1e-9 rel).
            kwargs = {"eps_abs": self.eps_abs, "eps_rel": 0.0, "max_iter": self.max_iter}
        sol = qpsolvers.solve_problem(problem, solver=backend, **kwargs)
        extras = getattr(sol, "extras", None) or {}
        info = extras.get("info")
        status = str(getattr(info, "status", extras.get("status", ""))).split(".")[-1]
        iterations = int(getattr(info, "iter", 0) or 0)
        if not sol.found:
            return None, f"not found ({status})" if status else "not found", iterations, 0.0
        duals = [np.abs(np.asarray(v)) for v in (sol.y, sol.z) if v is not None]
        mult = max((float(d.max()) for d in duals if d.size), default=0.0)
        return np.asarray(sol.x), status or "solved", iterations, mult
