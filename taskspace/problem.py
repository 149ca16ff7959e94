"""The trajectory problem: knots, which task variable acts at which knot, and the metric W.

Knot 0 is the fixed start q_1 (paper: the home position); knots 1..T are free. The cost is

    C(Q) = sum_cost_terms sum_{t in knots(term)} s_t rho |phi(q_t) - y*|^2
           + c_w sum_{t=1..T} (q_t - q_{t-1})^T W (q_t - q_{t-1}),

with a per-knot schedule s_t (e.g. grasp terms ramp up toward the last knot). W is a diagonal
metric (nv,): larger entries make a joint less agile (paper IV-D-2: "c_w W with c_w > 1 makes
the degrees of freedom less likely to move between time steps").

Terms may also be constraints (KOMO's eq / ineq, ``add(..., kind="eq" | "ineq")``): the rows
g(q_t) = 0 or g(q_t) <= 0 at their knots. A TV of order k (tasks/motion.py) reads the knots
t-k..t; before the start the robot rests at knot 0 (KOMO's prefix). Joints named in
``frozen`` stay at the start: they are not variables of the QP.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from uagrasp.checks import as_finite_array
from uagrasp.errors import InputError
from uagrasp.robot.kinematics import Kinematics
from uagrasp.robot.model import Robot, nearest_names
from uagrasp.taskspace.surface import SurfaceModel, read_surface
from uagrasp.taskspace.tasks.base import Kind, KnotStates, TaskVariable
from uagrasp.types import FloatArray, IntArray


@dataclass(frozen=True)
class Term:
    """A task variable acting at some knots (indices 1..T) with a precision scale per knot,
    as a cost or as a constraint (``kind``)."""

    tv: TaskVariable
    knots: IntArray
    scale: FloatArray
    kind: Kind = Kind.COST

    @property
    def name(self) -> str:
        return self.tv.name

    @property
    def order(self) -> int:
        return self.tv.order

    @functools.cached_property
    def root_weights(self) -> FloatArray:
        """sqrt(rho s_k) per knot (K,): the residual's row scale, computed once (the term and
        its TV are immutable)."""
        w = np.sqrt(self.tv.precision * self.scale)
        w.flags.writeable = False
        return w

    def window(self) -> IntArray:
        """Knot indices (K, order + 1) the TV reads at each of its knots; knots before the
        start are the start (index 0)."""
        o = self.order
        return np.maximum(self.knots[:, None] - o + np.arange(o + 1)[None, :], 0)


@dataclass(frozen=True)
class Evaluation:
    """All residuals and Jacobians at one trajectory.

    Attributes:
        trajectory: (T + 1, nv), knot 0 = start.
        residuals: per cost term, r (K, d); jacobians: per cost term, J (K, d, nv), or
            (K, d, order + 1, nv) for a TV over several knots.
        transition: the transition residual sqrt(c_w W) (q_t - q_{t-1}), (T, nv).
        cost_terms: per cost term sum of r^2, plus "transition".
        cost: total of cost_terms.
        constraints: per constraint term, g (K, d) and its Jacobian (as ``jacobians``).
        violations: per constraint term, sum |g| (eq) or sum max(0, g) (ineq), the units of g.
        violation: the sum of violations (0 when every constraint holds).
    """

    trajectory: FloatArray
    residuals: dict[str, FloatArray]
    jacobians: dict[str, FloatArray]
    transition: FloatArray
    cost_terms: dict[str, float]
    cost: float
    constraints: dict[str, tuple[FloatArray, FloatArray]] = field(default_factory=dict)
    violations: dict[str, float] = field(default_factory=dict)

    @property
    def violation(self) -> float:
        return float(sum(self.violations.values()))


class TrajectoryProblem:
    """T free knots from a fixed start, a set of named terms, and the transition metric.

    Args:
        robot: the robot (its limits bound the QP).
        start: the fixed first configuration (nv,).
        n_knots: T, the number of free knots after the start.
        metric: diagonal W (nv,), > 0; default ones.
        c_w: the scale of W, > 0.
        surface: the belief the object-centric TVs read (may be None if no TV reads it).
        frozen: names of joints that stay at ``start`` (e.g. a hand during an arm motion):
            they are left out of the QP, so no URDF has to be edited.
    """

    def __init__(self, robot: Robot, start: object, n_knots: int, metric: object | None = None,
                 c_w: float = 1.0, surface: SurfaceModel | None = None,
                 frozen: Sequence[str] = ()):
        if int(n_knots) != n_knots or n_knots < 1:
            raise InputError(f"n_knots must be a positive integer, got {n_knots!r}")
        self.robot = robot
        self.start = robot.check_q(start, "start configuration", tol=1e-6)
        self.T = int(n_knots)
        W = (np.ones(robot.nv) if metric is None
             else as_finite_array(metric, "metric W", (robot.nv,)))
        if np.any(W <= 0):
            raise InputError("metric W: every diagonal entry must be > 0")
        if not np.isfinite(c_w) or c_w <= 0:
            raise InputError(f"c_w must be finite and > 0, got {c_w!r}")
        self.metric = W
        self.c_w = float(c_w)
        self.surface = surface
        self.terms: list[Term] = []
        self.kinematics = Kinematics(robot)
        if isinstance(frozen, str):
            frozen = (frozen,)
        names = robot.dof_names
        bad = [j for j in frozen if j not in names]
        if bad:
            raise InputError(f"frozen: unknown joint(s) {bad}; nearest: "
                             f"{nearest_names(bad[0], names)}; joints: {names}")
        self.frozen = tuple(dict.fromkeys(frozen))
        self.free = np.array([k for k, j in enumerate(names) if j not in self.frozen], dtype=int)
        if self.free.size == 0:
            raise InputError("frozen: every joint is frozen; nothing is left to plan")

    def add(self, tv: TaskVariable, knots: Sequence[int] | slice | None = None,
            scale: Sequence[float] | FloatArray | None = None,
            kind: Kind | str = Kind.COST) -> TrajectoryProblem:
        """Add a task variable at ``knots`` (indices in 1..T; default all) with a precision
        scale per knot (default 1), as a cost (default), or as the constraint rows
        g = 0 (``kind="eq"``) or g <= 0 (``kind="ineq"``; g = ``tv.constraint``). Returns
        self, so calls chain."""
        if not isinstance(tv, TaskVariable):
            raise InputError(f"add(): expected a TaskVariable, got {type(tv).__name__}")
        kind = self._check_term(tv, kind)
        idx = self._knot_indices(tv.name, knots)
        s = np.ones(idx.size) if scale is None else np.asarray(scale, dtype=float).ravel()
        if s.shape != idx.shape or not np.all(np.isfinite(s)) or np.any(s < 0):
            raise InputError(f"term {tv.name!r}: scale must be finite, >= 0, one per knot")
        self._add_frames(tv)
        self.terms.append(Term(tv, idx, s, kind))
        return self

    def _check_term(self, tv: TaskVariable, kind: Kind | str) -> Kind:
        """The term's kind; InputError for a bad kind, a duplicate name, a target of the
        wrong size, or a belief TV without a belief (or over several knots)."""
        try:
            kind = Kind(kind)
        except ValueError:
            raise InputError(f"term {tv.name!r}: kind must be one of "
                             f"{[k.value for k in Kind]}, got {kind!r}") from None
        if tv.order > 0 and tv.reads_belief:
            raise InputError(f"term {tv.name!r}: a TV over several knots cannot read the belief")
        if any(t.name == tv.name for t in self.terms):
            raise InputError(f"a term named {tv.name!r} is already in the problem")
        dim = tv.dim(self.robot.nv)
        size = np.size(tv.target)
        if size not in (1, dim):
            raise InputError(f"term {tv.name!r}: target has {size} values, expected 1 or {dim}")
        if tv.reads_belief and self.surface is None:
            raise InputError(f"term {tv.name!r} reads the belief but the problem has no surface")
        return kind

    def _knot_indices(self, name: str, knots: Sequence[int] | slice | None) -> IntArray:
        """Distinct integer knot indices in 1..T (default all); InputError naming the term."""
        if knots is None:
            return np.arange(1, self.T + 1)
        if isinstance(knots, slice):
            idx = np.arange(self.T + 1)[knots]
        else:
            raw = np.asarray(knots).ravel()
            try:
                idx = raw.astype(int)
                integral = raw.size == 0 or bool(np.all(idx == raw))
            except (TypeError, ValueError):
                integral = False
            if not integral:  # e.g. 1.5 would otherwise be silently truncated to knot 1
                raise InputError(f"term {name!r}: knots must be integers, got {raw.tolist()}")
        if (idx.size == 0 or np.any(idx < 1) or np.any(idx > self.T)
                or len(set(idx.tolist())) != idx.size):
            raise InputError(f"term {name!r}: knots must be distinct indices in 1..{self.T} "
                             f"(knot 0 is the fixed start), got {np.asarray(idx).tolist()}")
        return idx

    def _add_frames(self, tv: TaskVariable) -> None:
        """Any frame of the model may be a task frame: a new one extends the kinematic state;
        an unknown one is an InputError naming the nearest frames."""
        unknown = [f for f in tv.frames if not self.robot.model.existFrame(f)]
        if unknown:
            known = sorted({f.name for f in self.robot.model.frames})
            raise InputError(f"term {tv.name!r}: unknown frame(s) {unknown}; nearest: "
                             f"{nearest_names(unknown[0], known)}; frames of the model: {known}")
        extra = [f for f in tv.frames if f not in self.kinematics.frame_names]
        if extra:
            self.kinematics = Kinematics(self.robot, (*self.kinematics.frame_names, *extra))

    @property
    def constrained(self) -> bool:
        """True when any term is a constraint."""
        return any(t.kind is not Kind.COST for t in self.terms)

    @property
    def max_order(self) -> int:
        """The largest order among the terms (the QP's block bandwidth, at least 1 for the
        transition metric)."""
        return max([1, *(t.order for t in self.terms)])

    def ramp(self, n_last: int, power: float = 2.0) -> tuple[list[int], FloatArray]:
        """Knots and scales of a ramp over the last ``n_last`` knots: ((i/n)^power), ending at 1."""
        n_last = int(min(max(n_last, 1), self.T))
        knots = list(range(self.T - n_last + 1, self.T + 1))
        scale = (np.arange(1, n_last + 1) / n_last) ** power
        return knots, scale

    def initial_trajectory(self) -> FloatArray:
        """Every knot at the start: (T + 1, nv)."""
        return np.tile(self.start, (self.T + 1, 1))

    def evaluate(self, trajectory: FloatArray) -> Evaluation:
        """Residuals, Jacobians and cost at a trajectory (T + 1, nv); belief read in one batch."""
        X = np.asarray(trajectory, dtype=float)
        if X.shape != (self.T + 1, self.robot.nv):
            raise InputError(f"trajectory: expected shape {(self.T + 1, self.robot.nv)}, "
                             f"got {X.shape}")
        if not np.all(np.isfinite(X)):
            raise InputError("trajectory: non-finite values (NaN or inf)")
        # Knot 0 (the start) is needed only by TVs over several knots.
        first = 0 if any(t.order > 0 for t in self.terms) else 1
        # All knots' frames from one batched forward kinematics (robot/batched.py), whose
        # joint placements the collision TVs reuse.
        states = KnotStates.from_batch(self.kinematics.batch(X[first:]))
        subs: list = []
        taken: dict[bytes, KnotStates] = {}  # terms share knot sets (the grasp knots, ...)

        def take(knots: IntArray) -> KnotStates:
            key = knots.tobytes()
            if key not in taken:
                taken[key] = states.take(knots)
            return taken[key]

        for term in self.terms:
            if term.order == 0:
                subs.append(take(term.knots - first))
            else:
                w = term.window()
                subs.append(tuple(take(w[:, j] - first) for j in range(term.order + 1)))
        requests = [term.tv.request(sub) if term.order == 0 else None
                    for term, sub in zip(self.terms, subs)]
        readings = (read_surface(self.surface, requests)
                    if self.surface is not None and any(r is not None for r in requests)
                    else [None] * len(requests))
        residuals, jacobians, cost_terms = {}, {}, {}
        constraints, violations = {}, {}
        for term, sub, reading in zip(self.terms, subs, readings):
            if term.kind is Kind.COST:
                if type(term.tv).residual is TaskVariable.residual:
                    r, J = term.tv.residual(sub, reading, term.scale,
                                            root_weights=term.root_weights)
                else:  # a TV of the user's with its own residual (and signature)
                    r, J = term.tv.residual(sub, reading, term.scale)
                residuals[term.name], jacobians[term.name] = r, J
                cost_terms[term.name] = float(np.vdot(r, r))
            else:
                g, J = term.tv.constraint(sub, reading)
                constraints[term.name] = (g, J)
                violations[term.name] = float(np.sum(np.abs(g)) if term.kind is Kind.EQ
                                              else np.sum(np.maximum(g, 0.0)))
        transition = np.sqrt(self.c_w * self.metric) * np.diff(X, axis=0)
        cost_terms["transition"] = float(np.sum(transition * transition))
        return Evaluation(X.copy(), residuals, jacobians, transition, cost_terms,
                          float(sum(cost_terms.values())), constraints, violations)

    def __repr__(self) -> str:
        terms = [(t.name, type(t.tv).__name__, t.kind.value, len(t.knots)) for t in self.terms]
        return (f"TrajectoryProblem(T={self.T}, c_w={self.c_w}, frozen={list(self.frozen)}, terms="
                f"{terms})")
