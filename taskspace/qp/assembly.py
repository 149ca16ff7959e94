"""The stacked QP's assembly: H's fixed pattern, the QP data, and ``assemble`` / ``redamp``.

See taskspace/qp/__init__.py for the QP; docs/taskspace.md for the stacked layout.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, replace

import numpy as np
import scipy.sparse as sp

from uagrasp.taskspace.problem import Evaluation, Kind, TrajectoryProblem
from uagrasp.types import FloatArray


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
                    diagonal = pos + eye
                    index[r0 + eye, c0 + eye] = diagonal
                    index[c0 + eye, r0 + eye] = diagonal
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
