"""Gauss-Newton (Levenberg-Marquardt damped) SQP over all knots, one stacked QP per step."""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from enum import Enum

import numpy as np

from uagrasp.checks import as_finite_array
from uagrasp.errors import InputError, SolverError
from uagrasp.taskspace.problem import Evaluation, TrajectoryProblem
from uagrasp.taskspace.qp import (
    QP,
    QPSolver,
    assemble,
    least_norm_correction,
    linear_violation,
    redamp,
    relax,
)
from uagrasp.types import FloatArray, IntArray

FEASIBILITY_TOL = 1e-6
"""Total violation (units of the constraint rows) up to which a plan meets its constraints."""


class PlanStatus(str, Enum):
    """How a plan ended. A str, so ``status == "converged"`` reads as before."""

    CONVERGED = "converged"
    MAX_ITERATIONS = "max_iterations"
    STALLED = "stalled"  # no descent of the merit even with the largest damping

    def __str__(self) -> str:
        return self.value


@dataclass(frozen=True)
class IterationLog:
    """One Gauss-Newton iteration: merit (= cost + penalty x violation; the cost alone for an
    unconstrained problem) before and after, step (the largest |dq|, rad), ``damping`` (lambda,
    or the trust radius in radians for a constrained problem), QP status and times (seconds)."""

    iteration: int
    cost: float
    trial_cost: float
    cost_terms: dict[str, float]
    step: float
    damping: float
    accepted: bool
    qp_status: str
    qp_iterations: int
    qp_time: float
    eval_time: float
    violation: float = 0.0
    penalty: float = 0.0


@dataclass(frozen=True)
class PlanResult:
    """A planned trajectory and how it was found.

    Attributes:
        trajectory: (T + 1, nv), knot 0 = start, radians.
        cost: final total cost; cost_terms: per term (and "transition").
        residuals: per term, the final residuals r (K, d) at the term's knots.
        term_knots: per term, its knots.
        status: a PlanStatus (converged, max_iterations, or stalled: damping exhausted).
        iterations: the per-iteration log.
        seconds: wall time of the whole plan.
        violation: the constraints' total violation at the result (0 when all hold; units of
            the constraint rows, e.g. metres of penetration of a clearance).
        violations: per constraint term.
    """

    trajectory: FloatArray
    cost: float
    cost_terms: dict[str, float]
    residuals: dict[str, FloatArray]
    term_knots: dict[str, IntArray]
    status: PlanStatus
    iterations: list[IterationLog] = field(default_factory=list)
    seconds: float = 0.0
    violation: float = 0.0
    violations: dict[str, float] = field(default_factory=dict)

    @property
    def converged(self) -> bool:
        """The solver's own test passed (a plan that stopped at max_iterations or stalled did
        not converge, however good it looks)."""
        return self.status is PlanStatus.CONVERGED

    @property
    def constrained(self) -> bool:
        """The problem had constraint rows (terms of kind "eq" or "ineq")."""
        return bool(self.violations)

    @property
    def meets_constraints(self) -> bool | None:
        """Every constraint row holds to FEASIBILITY_TOL (of its own units) in total; None for
        a problem without constraint rows, of which nothing can be said (its clearances are
        penalties: whether the plan is safe is a continuous check's question,
        ``experiments.planner.Planner.check``)."""
        if not self.constrained:
            return None
        return self.violation <= FEASIBILITY_TOL

    @property
    def n_iterations(self) -> int:
        return len(self.iterations)


@dataclass(frozen=True)
class GaussNewton:
    """Levenberg-Marquardt damped Gauss-Newton SQP on a TrajectoryProblem.

    Each iteration linearises every TV at every knot (belief read in one batch), stacks one QP
    over the whole trajectory (the cost terms' Gauss-Newton model, the constraint terms as
    linearised rows, the joint limits as its box) and solves it. A step is accepted when it
    lowers the exact l1 merit

        M(Q) = C(Q) + mu (sum |h| + sum max(0, g)),

    which is the cost when the problem has no constraints; then damping shrinks, else it grows
    and the QP is solved again at the same linearisation. With constraints the step is bounded
    by an infinity-norm trust region (``trust_radius``, radians) instead, sized by the ratio
    of the actual to the predicted merit decrease, and the rows the current point violates
    are relaxed to the fraction of their correction that fits in 80 % of the region
    (``qp.relax``, Vardi's / Omojokun's relaxation), so the QP stays feasible. mu only grows, to
    ``penalty_factor`` times twice the QP's largest multiplier (the QP models C / 2): above the
    multipliers M is exact, its minimisers are the constrained problem's KKT points, and the
    constraints hold at convergence instead of being traded against the cost as a penalty's are.
    Where the linearised rows cannot all hold in the joint box, the QP is solved in its l1-elastic
    form (qp.ElasticQP) at price mu.

    Converged when an accepted step lowers the cost by less than ``rtol`` relative *and* less
    than ``atol`` absolute (cost units), or when the largest joint step is below ``step_tol``
    radians. The absolute part matters when a term has a target it cannot reach: its residual
    is then a near-constant part of the cost, a relative test against that inflated cost fires
    while the other terms are still far from converged (explore plans stopped after 3-20
    iterations against 15-30 for naive when V* was the unreachable prior variance), and a
    constant cannot lower the cost by atol. For costs below atol / rtol (10 by default, the
    naive grasp problem's scale) the test is the relative one alone. A constrained problem
    converges only when its violation is at most ``feasibility_tol`` as well.
    """

    #: Bound on the Gauss-Newton iterations of one solve (>= 1).
    max_iterations: int = 30
    #: Converged when an accepted step lowers the cost by less than this fraction of it (and
    #: by less than ``atol``).
    rtol: float = 1e-3
    #: Converged only when the accepted step's decrease is below this too (cost units), as
    #: well as below rtol relative.
    atol: float = 1e-2
    #: Converged (or, on a rejected step, stalled) when the largest joint step is below this
    #: (rad).
    step_tol: float = 1e-4
    #: The initial Levenberg-Marquardt damping lambda of unconstrained problems (added to the
    #: QP's Hessian diagonal, cost units per rad^2); divided by 3 after an accepted step,
    #: multiplied by 5 after a rejected one.
    damping: float = 1.0
    #: lambda's lower bound (cost units per rad^2); the fixed damping of constrained problems.
    damping_min: float = 1e-6
    #: lambda above this: the solve has stalled (cost units per rad^2).
    damping_max: float = 1e6
    #: The QP backend of unconstrained QPs (qp.QPSolver): "proxsuite-sparse" (deterministic),
    #: "proxsuite", or a qpsolvers name.
    backend: str = "proxsuite-sparse"
    #: The backend of QPs with constraint rows (None: ``backend``).
    constrained_backend: str | None = "piqp"
    #: The QP solver's absolute tolerance (cost-gradient units).
    eps_abs: float = 1e-7
    #: Try the banded Cholesky minimiser first and keep it when it satisfies the box and every
    #: row (exact and much cheaper than an iterative solve).
    unconstrained_first: bool = True
    #: The l1 merit's initial price mu of a unit of constraint violation (cost units per
    #: violation unit); it only grows.
    penalty: float = 1e2
    #: mu grows to this factor times twice the QP's largest multiplier (>= 1).
    penalty_factor: float = 1.5
    #: mu's upper bound (cost units per violation unit).
    penalty_max: float = 1e8
    #: A constrained problem converges only when its total violation is at most this (the
    #: rows' units: m for a clearance).
    feasibility_tol: float = 1e-6
    #: The initial trust-region radius of constrained problems: the infinity-norm bound of a
    #: step (rad).
    trust_radius: float = 0.3
    #: The trust region's upper bound (rad).
    trust_radius_max: float = 2.0

    def __post_init__(self) -> None:
        if self.max_iterations < 1:
            raise InputError("max_iterations must be >= 1")
        if not (np.isfinite(self.penalty) and 0 < self.penalty <= self.penalty_max
                and self.penalty_factor >= 1):
            raise InputError("penalty must be finite, 0 < penalty <= penalty_max, and "
                             "penalty_factor >= 1")

    def solve(self, problem: TrajectoryProblem, initial: FloatArray | None = None) -> PlanResult:
        """Plan from ``initial`` (T + 1, nv; default: every knot at the start)."""
        t_start = time.perf_counter()
        X = (problem.initial_trajectory() if initial is None else
             as_finite_array(initial, "initial trajectory", (None, problem.robot.nv)).copy())
        if X.shape != (problem.T + 1, problem.robot.nv):
            raise InputError("initial trajectory: expected shape "
                             f"{(problem.T + 1, problem.robot.nv)}, got {X.shape}")
        X[0] = problem.start
        X = np.clip(X, problem.robot.lower, problem.robot.upper)
        frozen = np.setdiff1d(np.arange(problem.robot.nv), problem.free)
        X[:, frozen] = problem.start[frozen]
        t0 = time.perf_counter()
        ev = problem.evaluate(X)
        eval_time = time.perf_counter() - t0
        _check_finite(problem, ev)
        run = _Run(self, problem, QPSolver(self.backend, eps_abs=self.eps_abs,
                                           unconstrained_first=self.unconstrained_first,
                                           constrained_backend=self.constrained_backend))
        status = PlanStatus.MAX_ITERATIONS
        # The best feasible point seen: an l1 merit accepts steps that trade a little violation
        # for cost, so a solve stopped by its iteration bound can end just outside a
        # constraint (one swept self row in 40 x 3 x 20 planned grasps played into a
        # self-contact). The best feasible iterate is returned instead of an infeasible end.
        best = ev if ev.violation <= self.feasibility_tol else None
        for it in range(self.max_iterations):
            ev, done = run.iterate(it, ev, eval_time)
            eval_time = 0.0
            if ev.violation <= self.feasibility_tol and (best is None or ev.cost < best.cost):
                best = ev
            if done is not None:
                status = done
                break
        if ev.violation > self.feasibility_tol and best is not None:
            ev = best
        return _result(problem, ev, status, run.logs, time.perf_counter() - t_start)


class _Run:
    """The state of one solve. Unconstrained problems: Levenberg-Marquardt damping lambda.
    Constrained problems: an infinity-norm trust region Delta (radians) on the step instead
    (damping cannot shorten a step that equality rows force, as a reach target far from the
    start does), the rows relaxed to what the region allows, and the merit's price mu."""

    def __init__(self, gn: GaussNewton, problem: TrajectoryProblem, qp_solver: QPSolver):
        self.gn, self.problem, self.qp_solver = gn, problem, qp_solver
        self.constrained = problem.constrained
        self.lam = gn.damping_min if self.constrained else gn.damping
        self.radius = gn.trust_radius
        self.mu = gn.penalty
        self.logs: list[IterationLog] = []
        self._last: tuple[Evaluation, QP, float] | None = None  # (ev, its QP, lambda)

    def _qp(self, ev: Evaluation) -> tuple[QP, QP]:
        """The QP to solve and the unrelaxed one (the same without constraints)."""
        if not self.constrained:
            # After a rejection only lambda has changed: the last QP, re-damped.
            last = self._last
            if last is not None and last[0] is ev:
                qp = redamp(last[1], self.lam - last[2])
            else:
                qp = _finite_qp(self.problem, ev, assemble(self.problem, ev, self.lam))
            self._last = (ev, qp, self.lam)
            return qp, qp
        qp = _finite_qp(self.problem, ev, assemble(self.problem, ev, self.lam))
        box = replace(qp, lb=np.maximum(qp.lb, -self.radius), ub=np.minimum(qp.ub, self.radius))
        return relax(box, 0.8 * self.radius), box

    def iterate(self, it: int, ev: Evaluation, eval_time: float
                ) -> tuple[Evaluation, PlanStatus | None]:
        """One step: solve the QP, evaluate the trial, accept or reject it (returns the
        current evaluation and a status when the solve ends)."""
        gn, problem, free = self.gn, self.problem, self.problem.free
        qp, plain = self._qp(ev)
        sol = self.qp_solver.solve(qp, self.mu, constrained=self.constrained)
        # Exactness of the l1 merit needs mu above the multipliers (x 2: the QP models C / 2).
        self.mu = min(max(self.mu, gn.penalty_factor * 2.0 * sol.multiplier), gn.penalty_max)
        merit = ev.cost + self.mu * ev.violation
        dq = sol.x.reshape(problem.T, free.size)
        X_new = ev.trajectory.copy()
        X_new[1:, free] = np.clip(X_new[1:, free] + dq, problem.robot.lower[free],
                                  problem.robot.upper[free])
        t0 = time.perf_counter()
        trial = problem.evaluate(X_new)
        t_eval = time.perf_counter() - t0
        step = float(np.max(np.abs(dq))) if dq.size else 0.0
        predicted = (_predicted_decrease(plain, sol.x, self.mu) if self.constrained
                     else merit - (trial.cost + self.mu * trial.violation))
        trial, accepted = self._judge(ev, trial, merit, predicted)
        trial_merit = trial.cost + self.mu * trial.violation
        self.logs.append(IterationLog(it, merit, trial_merit, dict(trial.cost_terms), step,
                                      self.radius if self.constrained else self.lam, accepted,
                                      sol.status, sol.iterations, sol.seconds, eval_time + t_eval,
                                      trial.violation, self.mu))
        if accepted:
            return trial, self._accepted(trial, merit, merit - trial_merit, predicted, step)
        return ev, self._rejected(ev, merit, predicted, step)

    def _judge(self, ev: Evaluation, trial: Evaluation, merit: float, predicted: float
               ) -> tuple[Evaluation, bool]:
        """Whether the trial lowers the merit (enough of the predicted decrease, with
        constraints); if not, and it violates more than the current point, the second-order
        correction of the trial."""
        decrease = merit - (trial.cost + self.mu * trial.violation)
        if decrease > 0 and decrease >= 1e-4 * predicted:
            return trial, True
        if self.constrained and trial.violation > ev.violation:
            # The Maratos effect: near the constraints a good step is rejected because the
            # rows curve away from their linearisation. A second-order correction (the
            # least-norm step back onto the rows at the trial point, Nocedal & Wright 18.3)
            # is tried before the region shrinks.
            corrected = self._correction(trial)
            if corrected is not None and (merit - (corrected.cost + self.mu * corrected.violation)
                                          > max(0.0, 1e-4 * predicted)):
                return corrected, True
        return trial, False

    def _small(self, decrease: float, merit: float) -> bool:
        return decrease < self.gn.rtol * merit and decrease < self.gn.atol

    def _accepted(self, trial: Evaluation, merit: float, decrease: float, predicted: float,
                  step: float) -> PlanStatus | None:
        gn = self.gn
        if self.constrained:
            self._resize(decrease / max(predicted, 1e-300), step)
        else:
            self.lam = max(self.lam / 3.0, gn.damping_min)
        if (self._small(decrease, merit) or step < gn.step_tol) \
                and trial.violation <= gn.feasibility_tol:
            return PlanStatus.CONVERGED
        return None

    def _rejected(self, ev: Evaluation, merit: float, predicted: float, step: float
                  ) -> PlanStatus | None:
        gn = self.gn
        if self.constrained:
            if self._small(max(predicted, 0.0), merit) and ev.violation <= gn.feasibility_tol:
                return PlanStatus.CONVERGED  # the model promises no further decrease
            self.radius = 0.25 * max(step, 1e-12)
            return PlanStatus.STALLED if self.radius < gn.step_tol * 1e-2 else None
        self.lam *= 5.0
        if self.lam > gn.damping_max or step < gn.step_tol:
            # No descent even with a tiny or heavily damped step: a stall, not a
            # convergence (the last accepted trajectory is returned).
            return PlanStatus.STALLED
        return None

    def _correction(self, trial: Evaluation) -> Evaluation | None:
        """The trial point moved by d = J^T (J J^T)^-1 v onto the equality rows and the
        violated inequality rows linearised at it (None if there are none)."""
        problem, free = self.problem, self.problem.free
        d = least_norm_correction(assemble(problem, trial, self.lam))
        if d is None:
            return None
        X = trial.trajectory.copy()
        X[1:, free] = np.clip(X[1:, free] + d.reshape(problem.T, free.size),
                              problem.robot.lower[free], problem.robot.upper[free])
        return problem.evaluate(X)

    def _resize(self, ratio: float, step: float) -> None:
        """Trust-region update from the ratio of the actual to the predicted merit decrease."""
        if ratio < 0.25:
            self.radius = max(0.25 * step, self.gn.step_tol)
        elif ratio > 0.75 and step >= 0.99 * self.radius:
            self.radius = min(2.0 * self.radius, self.gn.trust_radius_max)


def _predicted_decrease(qp: QP, x: FloatArray, mu: float) -> float:
    """The merit decrease the QP model predicts for the step x, in the merit's units:
    -2 (g^T x + x^T H x / 2) + mu (violation of the linearised rows at 0 - at x)."""
    model = float(qp.g @ x + 0.5 * x @ (qp.H @ x))
    return -2.0 * model + mu * (linear_violation(qp, np.zeros_like(x)) - linear_violation(qp, x))


def _finite_qp(problem: TrajectoryProblem, ev: Evaluation, qp: QP) -> QP:
    """The QP of an accepted evaluation, checked: a non-finite Jacobian entry reaches g, H or
    the rows (0 * NaN is NaN), so one sum per array of the assembled QP (g, H's values, the
    rows') stands for two per term; only a non-finite QP pays for ``_check_finite``'s search
    for the term."""
    parts = (qp.g, qp.values, qp.A.data, qp.C.data)
    if np.isfinite(sum(float(np.sum(a)) for a in parts)) \
            or all(bool(np.all(np.isfinite(a))) for a in parts):  # (or a sum that overflowed)
        return qp
    _check_finite(problem, ev)  # names the term and knots
    raise SolverError("the QP holds non-finite values", status="non-finite")


def _check_finite(problem: TrajectoryProblem, ev: Evaluation) -> None:
    """A NaN in a linearisation would reach the QP (where ProxSuite spins to max_iter):
    fail at once, naming the term and knots. A non-finite *trial* cost is just rejected."""
    for term in problem.terms:
        r, J = (ev.residuals[term.name], ev.jacobians[term.name]) if term.name in ev.residuals \
            else ev.constraints[term.name]
        # A sum is non-finite when any entry is (or on overflow, which the full test below
        # then clears): one reduction per array on the common path, instead of two isfinite
        # passes and their all() reductions.
        if np.isfinite(np.sum(r)) and np.isfinite(np.sum(J)):
            continue
        bad = ~(np.all(np.isfinite(r), axis=1)
                & np.all(np.isfinite(J), axis=tuple(range(1, J.ndim))))
        if bad.any():
            knots = term.knots[bad].tolist()
            raise SolverError(f"term {term.name!r}: non-finite residual or Jacobian "
                              f"at knots {knots}",
                              status="non-finite", details={"term": term.name, "knots": knots})


def _result(problem: TrajectoryProblem, ev: Evaluation, status: PlanStatus,
            logs: list[IterationLog], seconds: float) -> PlanResult:
    residuals = dict(ev.residuals)
    residuals.update({name: g for name, (g, _) in ev.constraints.items()})
    return PlanResult(ev.trajectory, ev.cost, dict(ev.cost_terms), residuals,
                      {t.name: t.knots for t in problem.terms}, status, logs, seconds,
                      ev.violation, dict(ev.violations))
