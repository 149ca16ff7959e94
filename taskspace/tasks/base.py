"""Task variables: the base class and the knot batch every task variable reads.

A task variable (TV, paper IV-D-2) has an update rule phi(q) in R^d, a target y* and a
precision rho. Its residual is r = sqrt(rho) (phi(q) - y*) and J = dr/dq (d x nv). TVs are
immutable: the same instance is evaluated at every knot; re-target with dataclasses.replace.
Every method is vectorised over the K knots it acts on.
"""

from __future__ import annotations

import functools
from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass
from enum import Enum
from typing import ClassVar

import numpy as np

from uagrasp.errors import InputError
from uagrasp.robot.kinematics import KinematicState, KnotBatch
from uagrasp.robot.model import Robot
from uagrasp.taskspace.surface import SurfaceReading, SurfaceRequest
from uagrasp.types import FloatArray, IntArray


@dataclass(frozen=True)
class KnotStates:
    """Kinematic states of K knots, stacked (world frame, metres, radians).

    Attributes:
        q: configurations (K, nv).
        positions: task frame origins (K, F, 3).
        rotations: task frame orientations (K, F, 3, 3).
        jacobians: task frame Jacobians (K, F, 6, nv), rows [linear; angular], LOCAL_WORLD_ALIGNED.
        states: the per-knot KinematicState objects (for proximities and point Jacobians).
        frame_names: names of the F task frames.
        robot, placements, twists: when the batch came from ``Kinematics.batch`` (the
            planner's), its robot, joint placements (K, njoints, 4, 4) and WORLD joint twists
            (K, 6, nvExtended + 1), which ProximityModel.compute_knots reads instead of
            computing them again; None otherwise.
    """

    q: FloatArray
    positions: FloatArray
    rotations: FloatArray
    jacobians: FloatArray
    states: tuple[KinematicState, ...]
    frame_names: tuple[str, ...]
    robot: Robot | None = None
    placements: FloatArray | None = None
    twists: FloatArray | None = None

    @classmethod
    def stack(cls, states: Sequence[KinematicState]) -> KnotStates:
        return cls(np.stack([s.q for s in states]), np.stack([s.positions for s in states]),
                   np.stack([s.rotations for s in states]), np.stack([s.jacobians for s in states]),
                   tuple(states), states[0].frame_names)

    @classmethod
    def from_batch(cls, batch: KnotBatch) -> KnotStates:
        """The knots of one ``Kinematics.batch`` call (its arrays, not copies)."""
        return cls(batch.q, batch.positions, batch.rotations, batch.jacobians, batch.states(),
                   batch.frame_names, batch.robot, batch.placements, batch.twists)

    def take(self, knots: IntArray) -> KnotStates:
        """The sub-batch of the given knot indices (the batch itself when they are all of
        its knots in order: most terms act at every knot, and copying the Jacobians of all
        knots per term was 10 % of an evaluation)."""
        idx: IntArray = np.asarray(knots, dtype=np.intp)
        if idx.size == len(self.states) and np.array_equal(idx, np.arange(idx.size)):
            return self
        sel: IntArray | slice = idx
        if idx.size and np.array_equal(idx, np.arange(idx[0], idx[0] + idx.size)):
            # Consecutive knots (the ramps over the last knots): views, not copies (the
            # batch's arrays are read-only by convention, as its states' are).
            sel = slice(int(idx[0]), int(idx[0]) + idx.size)
            states = self.states[sel]
        else:
            states = tuple(self.states[i] for i in idx)
        return KnotStates(self.q[sel], self.positions[sel], self.rotations[sel],
                          self.jacobians[sel], states, self.frame_names, self.robot,
                          None if self.placements is None else self.placements[sel],
                          None if self.twists is None else self.twists[sel])

    def frame(self, names: Sequence[str]) -> list[int]:
        try:
            return [self.frame_names.index(n) for n in names]
        except ValueError:
            raise InputError(f"frames {list(names)} are not all task frames "
                             f"{list(self.frame_names)}") from None

    @property
    def nv(self) -> int:
        return int(self.q.shape[1])

    def __len__(self) -> int:
        return int(self.q.shape[0])


def need_reading(reading: SurfaceReading | None, name: str) -> SurfaceReading:
    """The reading a belief TV asked for; a clear error if the caller skipped request()."""
    if reading is None:
        raise InputError(f"task variable {name!r} reads the belief: evaluate it through "
                         "TrajectoryProblem (request -> read_surface -> value), "
                         "not without a reading")
    return reading


def check_precision(value: float, name: str) -> float:
    value = float(value)
    if not np.isfinite(value) or value < 0:
        raise InputError(f"{name}: precision must be finite and >= 0, got {value!r}")
    return value


def check_target(value: object, name: str) -> FloatArray:
    try:
        arr = np.atleast_1d(np.asarray(value, dtype=float))
    except (TypeError, ValueError):
        raise InputError(f"{name}: target must be a number or a sequence of numbers, "
                         f"got {value!r}") from None
    if not np.all(np.isfinite(arr)):
        raise InputError(f"{name}: target must be finite, got {value!r}")
    return arr


class Kind(str, Enum):
    """How a term enters the trajectory problem (KOMO's sos / eq / ineq).

    COST: the sum of squares sum rho s_t |phi - y*|^2. EQ: the rows phi - y* = 0. INEQ: the rows
    g <= 0, where g = ``TaskVariable.constraint`` (phi - y* unless the TV defines its own
    unhinged form, as the collision and limit TVs do). Constraints ignore precision and scale.
    """

    COST = "cost"
    EQ = "eq"
    INEQ = "ineq"


@dataclass(frozen=True)
class TaskVariable(ABC):
    """Base of every task variable.

    Subclasses are frozen dataclasses that define ``dim``, ``value`` and, when they read the
    belief, ``request``. ``target`` is a scalar or a (dim,) vector; ``precision`` is rho >= 0.

    Attributes:
        name: the term's name in logs and results.
        target: y*, broadcast to (dim,).
        precision: rho.
    """

    name: str
    target: float | tuple[float, ...] = 0.0
    precision: float = 1.0
    reads_belief: ClassVar[bool] = False
    """True for TVs that read the belief: they define ``request`` and get a SurfaceReading."""

    def __post_init__(self) -> None:
        check_precision(self.precision, f"task variable {self.name!r}")
        check_target(self.target, f"task variable {self.name!r}")
        if self.reads_belief == (type(self).request is TaskVariable.request):
            raise InputError(f"task variable {self.name!r}: reads_belief = {self.reads_belief} "
                             f"but request() is {'not ' if self.reads_belief else ''}defined")

    @property
    def exact_jacobian(self) -> bool:
        """False for TVs whose Jacobian is deliberately not d(phi)/dq (the tangential variance
        TV); the finite-difference tests check those differently."""
        return True

    @property
    def frames(self) -> tuple[str, ...]:
        """Task frames this TV reads (checked against the robot when added to a problem)."""
        return ()

    @property
    def order(self) -> int:
        """KOMO's order: how many knots before the current one the TV reads (0: one knot;
        1: a velocity over knots t-1, t; 2: an acceleration). A TV of order k > 0 gets a
        window of k + 1 KnotStates (``window[-1]`` the current knots) and returns Jacobians
        (K, d, k + 1, nv), one block per knot of the window; see tasks/motion.py."""
        return 0

    @abstractmethod
    def dim(self, nv: int) -> int:
        """Dimension d of phi."""

    def request(self, knots: KnotStates) -> SurfaceRequest | None:
        """Belief points (K, m, 3) this TV needs read, or None if it does not read the belief."""
        return None

    @abstractmethod
    def value(self, knots: KnotStates, reading: SurfaceReading | None
              ) -> tuple[FloatArray, FloatArray]:
        """phi (K, d) and its Jacobian (K, d, nv) at every knot of the batch."""

    def constraint(self, knots: KnotStates, reading: SurfaceReading | None
                   ) -> tuple[FloatArray, FloatArray]:
        """The rows g (K, d) and Jacobian of the TV as a constraint: g = 0 (Kind.EQ) or
        g <= 0 (Kind.INEQ). Default: phi - y*. Hinge TVs (whose phi is max(0, .), with a zero
        Jacobian while inactive) override it with the unhinged form, so that the QP sees a
        constraint before it is violated."""
        phi, J = self.value(knots, reading)
        return phi - np.broadcast_to(np.asarray(self.target, dtype=float), phi.shape[1:]), J

    def residual(self, knots: KnotStates, reading: SurfaceReading | None,
                 scale: FloatArray | None = None, *, root_weights: FloatArray | None = None
                 ) -> tuple[FloatArray, FloatArray]:
        """r = sqrt(rho s_k) (phi - y*) (K, d) and J = dr/dq (K, d, nv), or (K, d, order + 1,
        nv) for a TV over several knots (``knots`` is then its window); s_k = per-knot scale.
        ``root_weights``: sqrt(rho s_k) (K,) when the caller has it (``Term.root_weights``)."""
        phi, J = self.value(knots, reading)
        K = phi.shape[0]
        if root_weights is not None:
            sw = root_weights
        else:
            sw = np.sqrt(np.full(K, self.precision) if scale is None else self.precision * scale)
        y = self._target_array  # () or (d,): broadcasts against (K, d)
        return sw[:, None] * (phi - y), sw.reshape((K,) + (1,) * (J.ndim - 1)) * J

    @functools.cached_property
    def _target_array(self) -> FloatArray:
        """y* as a float array, () or (d,), made once (the TV is immutable)."""
        y = np.asarray(self.target, dtype=float)
        y.flags.writeable = False
        return y

    def __repr__(self) -> str:
        return (f"{type(self).__name__}(name={self.name!r}, target={self.target}, "
                f"precision={self.precision})")


@dataclass(frozen=True, repr=False, kw_only=True)
class FramePointsTaskVariable(TaskVariable):
    """Base of TVs measured at the origins of named task frames ``points``: one row each.

    Attributes:
        points: the task frames (e.g. the fingertips), at least one.
    """

    points: tuple[str, ...]

    def __post_init__(self) -> None:
        super().__post_init__()
        if len(self.points) == 0:
            raise InputError(f"{self.name}: at least one frame is required")

    @property
    def frames(self) -> tuple[str, ...]:
        return tuple(self.points)

    def dim(self, nv: int) -> int:
        return len(self.points)

    def positions(self, knots: KnotStates) -> FloatArray:
        """The frame origins (K, m, 3)."""
        return knots.positions[:, knots.frame(self.points)]

    def linear_jacobians(self, knots: KnotStates) -> FloatArray:
        """The frame origins' Jacobians (K, m, 3, nv)."""
        return knots.jacobians[:, knots.frame(self.points), :3, :]
