"""Gauss-Newton (Levenberg-Marquardt damped) over all knots, one stacked QP per step."""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from uagrasp.taskspace.problem import Evaluation, TrajectoryProblem
from uagrasp.taskspace.qp import QPSolver, assemble
from uagrasp.checks import as_finite_array
from uagrasp.errors import InputError, SolverError
from uagrasp.types import FloatArray


@dataclass(frozen=True)
class IterationLog:
    """One Gauss-Newton iteration: cost before/after, step, QP status and times (seconds)."""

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


@dataclass(frozen=True)
class PlanResult:
    """A planned trajectory and how it was found.

    Attributes:
        trajectory: (T + 1, nv), knot 0 = start, radians.
        cost: final total cost; cost_terms: per term (and "transition").
        residuals: per term, the final residuals r (K, d) at the term's knots.
        term_knots: per term, its knots.
        status: "converged", "max_iterations" or "stalled" (damping exhausted).
        iterations: the per-iteration log.
        seconds: wall time of the whole plan.
    """

    trajectory: FloatArray
    cost: float
    cost_terms: dict[str, float]
    residuals: dict[str, FloatArray]
    term_knots: dict[str, FloatArray]
    status: str
    iterations: list[IterationLog] = field(default_factory=list)
    seconds: float = 0.0

    @property
    def n_iterations(self) -> int:
        return len(self.iterations)


@dataclass(frozen=True)
class GaussNewton:
    """Levenberg-Marquardt damped Gauss-Newton on a TrajectoryProblem.

    Each iteration linearises every TV at every knot (belief read in one batch), stacks one QP
    over the whole trajectory and solves it. A step is accepted when it lowers the true cost;
    then damping shrinks, else it grows and the QP is solved again at the same linearisation.

    Converged when an accepted step lowers the cost by less than ``rtol`` relative *and* less
    than ``atol`` absolute (cost units), or when the largest joint step is below ``step_tol``
    radians. The absolute part matters when a term has a target it cannot reach: its residual
    is then a near-constant part of the cost, a relative test against that inflated cost fires
    while the other terms are still far from converged (explore plans stopped after 3-20
    iterations against 15-30 for naive when V* was the unreachable prior variance), and a
    constant cannot lower the cost by atol. For costs below atol / rtol (10 by default, the
    naive grasp problem's scale) the test is the relative one alone.
    """

    max_iterations: int = 30
    rtol: float = 1e-3
    atol: float = 1e-2
    step_tol: float = 1e-4
    damping: float = 1.0
    damping_min: float = 1e-6
    damping_max: float = 1e6
    backend: str = "proxsuite-sparse"
    eps_abs: float = 1e-7
    unconstrained_first: bool = True

    def __post_init__(self) -> None:
        if self.max_iterations < 1:
            raise InputError("max_iterations must be >= 1")

    def solve(self, problem: TrajectoryProblem, initial: FloatArray | None = None) -> PlanResult:
        """Plan from ``initial`` (T + 1, nv; default: every knot at the start)."""
        t_start = time.perf_counter()
        X = (problem.initial_trajectory() if initial is None else
             as_finite_array(initial, "initial trajectory", (None, problem.robot.nv)).copy())
        if X.shape != (problem.T + 1, problem.robot.nv):
            raise InputError(f"initial trajectory: expected shape {(problem.T + 1, problem.robot.nv)}, "
                             f"got {X.shape}")
        X[0] = problem.start
        X = np.clip(X, problem.robot.lower, problem.robot.upper)
        qp_solver = QPSolver(self.backend, eps_abs=self.eps_abs,
                             unconstrained_first=self.unconstrained_first)
        t0 = time.perf_counter()
        ev = problem.evaluate(X)
        eval_time = time.perf_counter() - t0
        _check_finite(problem, ev)
        lam = self.damping
        logs: list[IterationLog] = []
        status = "max_iterations"
        for it in range(self.max_iterations):
            qp = assemble(problem, ev, lam)
            sol = qp_solver.solve(qp)
            dq = sol.x.reshape(problem.T, problem.robot.nv)
            X_new = ev.trajectory.copy()
            X_new[1:] = np.clip(X_new[1:] + dq, problem.robot.lower, problem.robot.upper)
            t0 = time.perf_counter()
            trial = problem.evaluate(X_new)
            t_eval = time.perf_counter() - t0
            step = float(np.max(np.abs(dq))) if dq.size else 0.0
            accepted = trial.cost < ev.cost
            logs.append(IterationLog(it, ev.cost, trial.cost, dict(trial.cost_terms), step, lam,
                                     accepted, sol.status, sol.iterations, sol.seconds,
                                     eval_time + t_eval))
            eval_time = 0.0
            if accepted:
                decrease = ev.cost - trial.cost
                small = decrease < self.rtol * ev.cost and decrease < self.atol
                ev = trial
                _check_finite(problem, ev)
                lam = max(lam / 3.0, self.damping_min)
                if small or step < self.step_tol:
                    status = "converged"
                    break
            else:
                lam *= 5.0
                if lam > self.damping_max or step < self.step_tol:
                    # No descent even with a tiny or heavily damped step: a stall, not a
                    # convergence (the last accepted trajectory is returned).
                    status = "stalled"
                    break
        return _result(problem, ev, status, logs, time.perf_counter() - t_start)


def _check_finite(problem: TrajectoryProblem, ev: Evaluation) -> None:
    """A NaN in a linearisation would reach the QP (where ProxSuite spins to max_iter):
    fail at once, naming the term and knots. A non-finite *trial* cost is just rejected."""
    for term in problem.terms:
        r, J = ev.residuals[term.name], ev.jacobians[term.name]
        bad = ~(np.all(np.isfinite(r), axis=1) & np.all(np.isfinite(J), axis=(1, 2)))
        if bad.any():
            knots = term.knots[bad].tolist()
            raise SolverError(f"term {term.name!r}: non-finite residual or Jacobian at knots {knots}",
                              status="non-finite", details={"term": term.name, "knots": knots})


def _result(problem: TrajectoryProblem, ev: Evaluation, status: str, logs: list[IterationLog],
            seconds: float) -> PlanResult:
    return PlanResult(ev.trajectory, ev.cost, dict(ev.cost_terms), dict(ev.residuals),
                      {t.name: t.knots for t in problem.terms}, status, logs, seconds)
