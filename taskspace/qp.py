"""The stacked QP over the whole trajectory, assembled sparse, and the solvers behind it.

Variables: the step dq of the free coordinates (``TrajectoryProblem.free``, m of nv) at knots
1..T, stacked knot-major (n = T m). The QP is

    minimise 1/2 dq^T H dq + g^T dq
    subject to   A dq = b          (equality terms, linearised: h + J dq = 0),
                 C dq <= u         (inequality terms, linearised: g + J dq <= 0),
                 lb <= dq <= ub    (joint limits),

with H = sum J^T J over the cost terms + the transition metric + lambda I (Levenberg-Marquardt
damping). H is block banded: knot t couples to knots t +- 1 through the transition metric
(diagonal blocks) and to t +- k through TVs of order k (full blocks). Its CSC pattern is fixed
per problem (``HessianPattern``); only the values change, so the sparse solver is set up once
and updated. Constraint rows change with the active set (a collision row exists only while
its pair is within the TV's activation distance); the solver is set up again when they do.
"""

from __future__ import annotations

import functools
import time
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import scipy.linalg
import scipy.sparse as sp

from uagrasp.errors import InputError, SolverError
from uagrasp.taskspace.problem import Evaluation, Kind, TrajectoryProblem
from uagrasp.types import FloatArray

_INF = 1e20  # ProxSuite's "no bound" (an inf would reach its preconditioner)
_QPSOLVERS_ELASTIC = ("piqp", "clarabel", "osqp")  # backends that solve the elastic form themselves


class HessianPattern:
    """The fixed sparsity of H for T knots of m free coordinates and block bandwidth ``band``.

    Diagonal blocks are full (m, m). Off-diagonal blocks at distance k = 1..band are full when
    ``full_off`` (a cost TV over several knots couples all coordinates of two knots), else only
    their diagonals are stored (the transition metric alone). The values are kept as one flat
    vector of the upper blocks (``size`` entries); ``csc_index`` maps the CSC data of the whole
    symmetric H onto it, ``band_index`` the upper band form of scipy's solveh_banded.
    """

    def __init__(self, n_knots: int, m: int, band: int, full_off: bool):
        self.T, self.m, self.band, self.full_off = n_knots, m, band, full_off
        n = n_knots * m
        index = np.full((n, n), -1, dtype=np.int64)
        self.offsets: dict[int, int] = {}  # block distance k -> start of its values
        pos = 0
        eye = np.arange(m)
        for k in range(0, min(band, n_knots - 1) + 1):
            self.offsets[k] = pos
            for t in range(n_knots - k):
                r0, c0 = t * m, (t + k) * m
                if k == 0 or full_off:
                    vals = pos + np.arange(m * m).reshape(m, m)
                    index[r0:r0 + m, c0:c0 + m] = vals
                    if k:
                        index[c0:c0 + m, r0:r0 + m] = vals.T
                    pos += m * m
                else:
                    vals = pos + eye
                    index[r0 + eye, c0 + eye] = vals
                    index[c0 + eye, r0 + eye] = vals
                    pos += m
        self.size = pos
        cols, rows = np.nonzero(index.T >= 0)  # column-major: rows ascending in each column
        self.rows = rows
        self.indptr = np.concatenate([[0], np.cumsum(np.count_nonzero(index >= 0, axis=0))])
        self.csc_index = index[rows, cols]
        self.diagonal_index = index[np.arange(n), np.arange(n)]
        self.n = n
        # upper band: ab[u + i - j, j] = H[i, j] for i <= j
        self.u = min((band + 1) * m - 1, n - 1) if full_off else min(band * m, n - 1)
        i, j = np.nonzero((index >= 0) & (np.arange(n)[:, None] <= np.arange(n)[None, :]))
        self.band_pos = (self.u + i - j) * n + j
        self.band_index = index[i, j]

    def csc(self, values: FloatArray) -> sp.csc_matrix:
        """H as CSC (explicit zeros kept: the pattern must not depend on values, since
        ProxSuite's sparse ``update`` silently keeps the old H when the pattern differs)."""
        return sp.csc_matrix((values[self.csc_index], self.rows, self.indptr),
                             shape=(self.n, self.n))

    def banded(self, values: FloatArray) -> FloatArray:
        ab = np.zeros((self.u + 1) * self.n)
        ab[self.band_pos] = values[self.band_index]
        return ab.reshape(self.u + 1, self.n)


@functools.lru_cache(maxsize=16)
def hessian_pattern(n_knots: int, m: int, band: int, full_off: bool) -> HessianPattern:
    return HessianPattern(n_knots, m, band, full_off)


@dataclass(frozen=True)
class QPRows:
    """What every QP form has besides H: g (n,); the box lb <= x <= ub (n,); the equality
    rows A x = b, A (n_eq, n) CSC; the inequality rows C x <= u, C (n_in, n) CSC."""

    g: FloatArray
    lb: FloatArray
    ub: FloatArray
    A: sp.csc_matrix
    b: FloatArray
    C: sp.csc_matrix
    u: FloatArray

    @property
    def constrained(self) -> bool:
        return self.A.shape[0] + self.C.shape[0] > 0


@dataclass(frozen=True)
class QP(QPRows):
    """One stacked QP (see the module docstring), x = dq.

    Attributes:
        values: the upper blocks of H in ``pattern``'s layout; ``H`` is its CSC matrix (n, n).
        n_knots, nv: T and the number m of free coordinates per knot.
        pattern: the fixed pattern of H.
    """

    values: FloatArray
    n_knots: int
    nv: int
    pattern: HessianPattern

    @functools.cached_property
    def H(self) -> sp.csc_matrix:
        """H as CSC (n, n), built once per QP (the solve, the step's predicted decrease and
        the box active set all read it). Read-only: a changed QP is a new one (replace)."""
        return self.pattern.csc(self.values)

    @property
    def n(self) -> int:
        return self.n_knots * self.nv


@dataclass(frozen=True)
class ElasticQP(QPRows):
    """The l1-elastic form of a constrained QP (Fletcher's Sl1QP), always feasible:

        minimise 1/2 dq^T H dq + g^T dq + mu sum(s)
        subject to  A dq - s+ + s- = b,  C dq - s_in <= u,  lb <= dq <= ub,  s >= 0,

    over x = (dq, s+, s-, s_in). Its optimum minimises the QP model of the merit function
    C / 2 + mu * violation, so it has a solution even where the linearised constraints
    cannot all hold within the joint box (far from a reach target, at a penetration).
    ``n``: the step's part of x.
    """

    H: sp.csc_matrix
    n: int

    @classmethod
    def of(cls, qp: QP, mu: float) -> ElasticQP:
        n, r_eq, r_in = qp.n, qp.A.shape[0], qp.C.shape[0]
        ns = 2 * r_eq + r_in
        H = sp.block_diag((qp.H, sp.csc_matrix((ns, ns))), format="csc")
        g = np.concatenate([qp.g, np.full(ns, mu)])
        lb = np.concatenate([qp.lb, np.zeros(ns)])
        ub = np.concatenate([qp.ub, np.full(ns, np.inf)])
        eye_eq = sp.identity(r_eq, format="csc")
        A = sp.hstack([qp.A, -eye_eq, eye_eq, sp.csc_matrix((r_eq, r_in))], format="csc")
        C = sp.hstack([qp.C, sp.csc_matrix((r_in, 2 * r_eq)), -sp.identity(r_in, format="csc")],
                      format="csc")
        A.sort_indices()
        C.sort_indices()
        return cls(g=g, lb=lb, ub=ub, A=A, b=qp.b, C=C, u=qp.u, H=H, n=n)


def _blocks(J: FloatArray, order: int) -> FloatArray:
    """J as (K, d, order + 1, m): one block per knot of the window."""
    return J[:, :, None, :] if order == 0 and J.ndim == 3 else J


def assemble(problem: TrajectoryProblem, ev: Evaluation, damping: float) -> QP:
    """Stack the Gauss-Newton QP at an evaluation (see module docstring)."""
    T, free = problem.T, problem.free
    m = free.size
    # Constraint terms do not enter H: its bandwidth is set by the cost terms' orders.
    cost_orders = [t.order for t in problem.terms if t.kind is Kind.COST]
    band = max([1, *cost_orders])
    full_off = any(o > 0 for o in cost_orders)
    pat = hessian_pattern(T, m, band, full_off)
    D = np.zeros((T, m, m))  # diagonal blocks
    O = {k: np.zeros((T - k, m, m)) for k in range(1, min(band, T - 1) + 1)}  # upper blocks
    gd = np.zeros((T, m))
    every = m == problem.robot.nv  # no frozen joint: no column selection (a copy) needed
    _add_single_knot_terms(problem, ev, every, D, gd)
    for term in problem.terms:
        if term.kind is not Kind.COST or term.order == 0:
            continue
        r = ev.residuals[term.name]
        J = _blocks(ev.jacobians[term.name], term.order)
        if not every:
            J = J[..., free]
        win = term.window() - 1  # 0-based free knot per window slot; -1 = the fixed start
        for a in range(term.order + 1):
            ka = win[:, a]
            ok = ka >= 0
            Ja, ra = (J[:, :, a], r) if ok.all() else (J[ok, :, a], r[ok])
            # A term's knots are distinct, so each window slot's free knots are too: plain
            # fancy-index accumulation is exact (and far cheaper than np.add.at). matmul, not
            # einsum: numpy's einsum loops over (K, d, m, m) itself, matmul calls BLAS kernels
            # (10x on the self-collision term's 89 rows).
            gd[ka[ok]] += np.matmul(ra[:, None, :], Ja)[:, 0]
            for c in range(a, term.order + 1):
                kc = win[:, c]
                both = ok & (kc >= 0)
                if not both.any():
                    continue
                Jc = J[:, :, c] if both.all() else J[both, :, c]
                Jb = Ja if both.sum() == len(Ja) else J[both, :, a]  # both == ok: reuse
                blk = np.matmul(np.swapaxes(Jb, 1, 2), Jc)
                # Window slots can coincide at the start's prefix (knots clamped to 0 are
                # dropped) but never for free knots: kc - ka = c - a.
                if c == a:
                    D[ka[both]] += blk
                else:
                    O[c - a][ka[both]] += blk
    s2 = (problem.c_w * problem.metric)[free]
    res = ev.transition[:, free] * np.sqrt(s2)  # = s2 (q_t - q_{t-1})
    gd += res
    gd[:-1] -= res[1:]
    diag = np.full((T, m), 2.0) * s2
    diag[-1] = s2
    ii = np.arange(m)
    D[:, ii, ii] += diag + damping
    values = np.empty(pat.size)
    values[pat.offsets[0]:pat.offsets[0] + T * m * m] = D.ravel()
    for k, Ok in O.items():
        if full_off:
            Ok[:, ii, ii] -= s2 if k == 1 else 0.0
            values[pat.offsets[k]:pat.offsets[k] + Ok.size] = Ok.ravel()
        else:
            off = np.zeros((T - k, m)) - (s2 if k == 1 else 0.0)
            values[pat.offsets[k]:pat.offsets[k] + off.size] = off.ravel()
    X = ev.trajectory[1:, free]
    lb = (problem.robot.lower[free] - X).ravel()
    ub = (problem.robot.upper[free] - X).ravel()
    # Knots exactly at a limit would give lb > 0 by roundoff; the step must stay feasible.
    lb = np.minimum(lb, 0.0)
    ub = np.maximum(ub, 0.0)
    A, b = _constraint_rows(problem, ev, Kind.EQ)
    C, u = _constraint_rows(problem, ev, Kind.INEQ)
    return QP(g=gd.ravel(), lb=lb, ub=ub, A=A, b=b, C=C, u=u, values=values, n_knots=T, nv=m,
              pattern=pat)


def redamp(qp: QP, damping_change: float) -> QP:
    """The QP with lambda changed by ``damping_change`` on the diagonal of H: what
    ``assemble`` gives at the same evaluation with the new damping (a rejected step is solved
    again at the same linearisation; only lambda differs)."""
    values = qp.values.copy()
    values[qp.pattern.diagonal_index] += damping_change
    return replace(qp, values=values)


def _add_single_knot_terms(problem: TrajectoryProblem, ev: Evaluation, every: bool,
                           D: FloatArray, gd: FloatArray) -> None:
    """Add J^T J to the diagonal blocks D (T, m, m) and J^T r to gd (T, m) for every cost term
    of order 0, in place.

    The terms' rows are laid side by side in one (T, R, m) stack, zero at the knots where a
    term does not act, so that one batched product serves them all: per term, the products'
    numpy call overhead was most of an assembly (12 terms, 0.14 ms each, against 0.4 ms for
    the stacked product).
    """
    terms = [t for t in problem.terms if t.kind is Kind.COST and t.order == 0]
    if not terms:
        return
    dims = [ev.residuals[t.name].shape[1] for t in terms]
    T, m = gd.shape
    J_all = np.zeros((T, sum(dims), m))
    r_all = np.zeros((T, sum(dims), 1))
    row = 0
    for term, d in zip(terms, dims):
        k = term.knots - 1  # distinct free knots (1..T): plain assignment is exact
        J = ev.jacobians[term.name]
        J_all[k, row:row + d] = J if every else J[..., problem.free]
        r_all[k, row:row + d, 0] = ev.residuals[term.name]
        row += d
    # Hinged rows (collision pairs beyond their margin) are zero at every knot: dropped.
    live = J_all.any(axis=(0, 2))
    if not live.all():
        J_all, r_all = J_all[:, live], r_all[:, live]
    JT = np.swapaxes(J_all, 1, 2)
    D += np.matmul(JT, J_all)
    gd += np.matmul(JT, r_all)[..., 0]


def _constraint_rows(problem: TrajectoryProblem, ev: Evaluation, kind: Kind
                     ) -> tuple[sp.csc_matrix, FloatArray]:
    """The linearised rows J dq (= or <=) -g of every term of ``kind``, CSC (rows, n).

    Rows whose Jacobian is zero are left out: an inactive collision row (its pair beyond the
    activation distance) constrains nothing, and a violated row with no gradient cannot be
    helped by any step (it stays in the violation the merit function counts).
    """
    free, m, n = problem.free, problem.free.size, problem.T * problem.free.size
    rows, cols, vals, rhs = [], [], [], []
    count = 0
    for term in problem.terms:
        if term.kind is not kind:
            continue
        g, J = ev.constraints[term.name]
        J = _blocks(J, term.order)[..., free]  # (K, d, o + 1, m)
        win = term.window() - 1
        keep = np.any(J != 0, axis=(2, 3))  # (K, d)
        k_idx, d_idx = np.nonzero(keep)
        if k_idx.size == 0:
            continue
        R = k_idx.size
        blocks = J[k_idx, d_idx]  # (R, o + 1, m)
        knots = win[k_idx]  # (R, o + 1)
        ok = np.broadcast_to((knots >= 0)[:, :, None], blocks.shape)
        r_id = np.broadcast_to((count + np.arange(R))[:, None, None], blocks.shape)
        c_id = knots[:, :, None] * m + np.arange(m)[None, None, :]
        rows.append(r_id[ok])
        cols.append(c_id[ok])
        vals.append(blocks[ok])
        rhs.append(-g[k_idx, d_idx])
        count += R
    if not count:
        return _no_rows(n), np.zeros(0)
    # CSC directly (entries sorted by column, then row): a row's columns are distinct (a
    # window's knots are), so there are no duplicates to sum; 45 against 110 us through COO.
    r, c = np.concatenate(rows), np.concatenate(cols)
    order = np.lexsort((r, c))
    indptr = np.zeros(n + 1, dtype=np.int32)
    np.cumsum(np.bincount(c, minlength=n), out=indptr[1:])
    M = sp.csc_matrix((np.concatenate(vals)[order], r[order].astype(np.int32), indptr),
                      shape=(count, n))
    return M, np.concatenate(rhs)


@functools.lru_cache(maxsize=16)
def _no_rows(n: int) -> sp.csc_matrix:
    """An empty (0, n) CSC matrix, built once per n (scipy's constructor costs ~0.1 ms; the
    unconstrained grasp problem needs two per iteration). Shared: callers never write to it."""
    return sp.csc_matrix((0, n))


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


def banded_solve(qp: QP) -> FloatArray | None:
    """The unconstrained minimiser by a banded Cholesky of H.

    If it satisfies the box and the constraint rows it is the QP's solution (the QP is
    convex), and no iterative solve is needed. Returns None if H is not positive definite.
    """
    try:
        return scipy.linalg.solveh_banded(qp.pattern.banded(qp.values), -qp.g, check_finite=False)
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
    try:
        x = (scipy.linalg.solveh_banded(band, -g, check_finite=False) if unconstrained is None
             else unconstrained.copy())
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
            for k in range(1, u + 1):  # row j: H[j, j + k] at ab[u - k, j + k]
                cols = fixed + k
                cols = cols[cols < n]
                ab[u - k, cols] = 0.0
            ab[u, fixed] = 1.0
            x = scipy.linalg.solveh_banded(ab, rhs, check_finite=False)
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
