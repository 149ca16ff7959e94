"""Collision avoidance task variables: robot bodies vs obstacles, and vs the belief."""

from __future__ import annotations

import functools
from dataclasses import dataclass, field

import numpy as np

from uagrasp.errors import InputError
from uagrasp.robot.proximity import ProximityModel
from uagrasp.taskspace.surface import SurfaceReading, SurfaceRequest
from uagrasp.taskspace.tasks.base import KnotStates, TaskVariable, need_reading
from uagrasp.taskspace.tasks.points import frame_points
from uagrasp.types import FloatArray


@dataclass(frozen=True, repr=False, kw_only=True)
class CollisionAvoidance(TaskVariable):
    """Clearance of a fixed set of pairs (paper IV-D-3), at the knots and, if ``swept``, along
    the straight joint-space segments between them.

    d_p(q) is the signed distance of pair p of ``proximity`` (a robot.ProximityModel), metres.
    ``margin`` is one clearance for every pair, or a tuple of one per pair (m_p; e.g. the
    fingers nearer the table than the arm, ``GraspSettings.finger_table_relief``).

    As a cost: phi_p = max(0, m_p - d_p), dimension P, target 0; J_p = -dd_p/dq where the
    hinge is active, 0 elsewhere (so the row count, and the QP pattern, never change).

    As a constraint (``kind="ineq"``, ``constraint``): g_p = m_p - d_p <= 0 for the pairs
    within ``activation`` metres (default margin + 5 cm), so the QP sees an obstacle before
    the plan reaches it; farther pairs give the constant g_p = margin - activation with a zero
    row, which the QP leaves out.

    ``swept=True`` makes it a TV of order 1 (knots t-1, t) with 2 P rows: the P knot rows
    above at knot t, then one row per pair for the segment from q_{t-1} to q_t. Along that
    segment the gap changes by at most sum_k W_pk |dq_k| (``Robot.pair_reach`` for two robot
    bodies, ``Robot.motion_bound``'s rates for a body and a static obstacle), so

        min_s d_p(s) >= (d_p(q_{t-1}) + d_p(q_t) - sum_k W_pk a(dq_k)) / 2,

    with a(x) = sqrt(x^2 + eps^2) >= |x| (smooth, eps = 1e-4 rad, still a bound). The segment
    row keeps that bound >= ``swept_margin``: no point of the segment comes nearer, which a
    knot-wise row cannot promise (two fingers can cross between two knots that are clear).
    """

    # Its coal buffers are scratch space: GJK's warm start is off, so no call depends on an
    # earlier one and the TV's value depends on q alone.
    proximity: ProximityModel = field(compare=False)
    margin: float | tuple[float, ...] = 0.03
    activation: float | None = None
    swept: bool = False
    swept_margin: float = 0.0

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.proximity is None:
            raise InputError(f"{self.name}: a robot.ProximityModel is required")
        if not isinstance(self.margin, (int, float)):
            object.__setattr__(self, "margin", tuple(float(m) for m in self.margin))
            if len(self.margin) != self.proximity.size:
                raise InputError(f"{self.name}: margin needs one value per pair "
                                 f"({self.proximity.size}), got {len(self.margin)}")
        m = np.asarray(self.margin, dtype=float)
        if not np.all(np.isfinite(m)) or np.any(m < 0):
            raise InputError(f"{self.name}: margin must be finite and >= 0 m, got {self.margin!r}")
        if self.activation is not None and not (np.isfinite(self.activation)
                                                and self.activation > m.max(initial=0.0)):
            raise InputError(f"{self.name}: activation must be finite and > margin "
                             f"({m.max(initial=0.0)} m), got {self.activation!r}")
        if not np.isfinite(self.swept_margin) or self.swept_margin < 0:
            raise InputError(f"{self.name}: swept_margin must be finite and >= 0 m")

    @property
    def order(self) -> int:
        return 1 if self.swept else 0

    @functools.cached_property
    def margins(self) -> FloatArray:
        """m_p per pair (P,), metres (computed once: the TV is immutable)."""
        m = np.broadcast_to(np.asarray(self.margin, dtype=float), (self.proximity.size,)).copy()
        m.flags.writeable = False
        return m

    @property
    def reach(self) -> float:
        """The distance (m) within which a pair has a constraint row."""
        return (float(self.margins.max(initial=0.0)) + 0.05 if self.activation is None
                else float(self.activation))

    def dim(self, nv: int) -> int:
        return int(self.proximity.size) * (2 if self.swept else 1)

    def _gaps(self, knots: KnotStates, within: float) -> tuple[FloatArray, FloatArray]:
        """Distances (K, P) and dd/dq (K, P, nv), the latter only for pairs within ``within``;
        a pair the broad phase puts at least ``within`` away holds a lower bound (>= within)."""
        prox = self.proximity.compute_knots(knots, within=within)  # all knots at once
        assert prox.gradient is not None  # asked for (the default)
        return prox.distance, prox.gradient

    def _rows(self, knots: KnotStates | tuple[KnotStates, ...], within: float
              ) -> tuple[FloatArray, FloatArray, FloatArray | None, FloatArray | None]:
        """Knot gaps margin - d (K, P) with J, and for a swept TV the segment gaps with their
        Jacobian blocks (K, P, 2, nv) (None otherwise). Gradients only within ``within``."""
        if not self.swept:
            d, grad = self._gaps(knots, within)  # type: ignore[arg-type]
            return self.margins - d, -grad, None, None
        prev, cur = knots  # type: ignore[misc]
        # The window's knots share states: each distinct configuration is computed once.
        states = {id(s): s for s in (*prev.states, *cur.states)}
        order = list(states)
        batch = KnotStates.stack([states[i] for i in order])
        d_all, g_all = self._gaps(batch, within + self._rates_bound(prev, cur))
        at = {i: n for n, i in enumerate(order)}
        ip = [at[id(s)] for s in prev.states]
        ic = [at[id(s)] for s in cur.states]
        d0, d1, g0, g1 = d_all[ip], d_all[ic], g_all[ip], g_all[ic]
        W = self.proximity.gap_rates
        dq = cur.q - prev.q
        a = np.sqrt(dq * dq + _EPS * _EPS)
        da = dq / a  # d a / d dq
        bound = 0.5 * (d0 + d1 - np.einsum("pi,ki->kp", W, a))  # (K, P)
        seg = self.swept_margin - bound
        J = np.zeros((len(cur), self.proximity.size, 2, cur.nv))
        J[:, :, 0] = -0.5 * g0 - 0.5 * W[None] * da[:, None, :]
        J[:, :, 1] = -0.5 * g1 + 0.5 * W[None] * da[:, None, :]
        return self.margins - d1, -g1, seg, J

    def _rates_bound(self, prev: KnotStates, cur: KnotStates) -> float:
        """How much farther than ``within`` a pair may be at a knot and still be within it
        on the segment: the largest gap change over the window's segments."""
        W = self.proximity.gap_rates
        return float(np.max(np.abs(cur.q - prev.q) @ W.T, initial=0.0))

    def value(self, knots: KnotStates | tuple[KnotStates, ...], reading: SurfaceReading | None
              ) -> tuple[FloatArray, FloatArray]:
        gap, Jk, seg, Js = self._rows(knots, float(self.margins.max(initial=0.0)))
        phi = np.maximum(gap, 0.0)
        Jk = Jk * (gap > 0)[..., None]
        if seg is None or Js is None:
            return phi, Jk
        K, P, nv = Jk.shape
        J = np.zeros((K, 2 * P, 2, nv))
        J[:, :P, 1] = Jk
        J[:, P:] = Js * (seg > 0)[..., None, None]
        return np.concatenate([phi, np.maximum(seg, 0.0)], axis=1), J

    def constraint(self, knots: KnotStates | tuple[KnotStates, ...],
                   reading: SurfaceReading | None) -> tuple[FloatArray, FloatArray]:
        floor = self.margins - self.reach  # g of a pair at the activation distance (< 0), (P,)
        gap, Jk, seg, Js = self._rows(knots, self.reach)
        live = gap > floor
        g = np.where(live, gap, floor)
        Jk = Jk * live[..., None]
        if seg is None or Js is None:
            return g, Jk
        K, P, nv = Jk.shape
        live_s = seg > floor
        J = np.zeros((K, 2 * P, 2, nv))
        J[:, :P, 1] = Jk
        J[:, P:] = Js * live_s[..., None, None]
        return np.concatenate([g, np.where(live_s, seg, floor)], axis=1), J

    def __repr__(self) -> str:
        return (f"CollisionAvoidance(name={self.name!r}, pairs={self.proximity.size}, "
                f"margin={self.margin}, swept={self.swept})")


_EPS = 1e-4  # rad: the smoothing of |dq| in the swept bound (a(x) = sqrt(x^2 + eps^2))


@dataclass(frozen=True, repr=False, kw_only=True)
class BeliefCollision(TaskVariable):
    """Keep points of the arm and palm out of the belief object: psi(x_i) >= margin_i.

    Points x_i = p_f + R_f o_i are attached to task frames (``frames[i]``, ``offsets[i]`` in
    metres). phi_i = max(0, margin_i - psi(x_i)), dimension m, target 0;
    J_i = -grad psi(x_i)^T J_x_i where active. Near the surface psi approximates the signed
    distance (its gradient is the unit normal at contacts), so margins are roughly metres.
    """

    reads_belief = True

    point_frames: tuple[str, ...]
    offsets: tuple[tuple[float, float, float], ...]
    margins: tuple[float, ...]

    def __post_init__(self) -> None:
        super().__post_init__()
        m = len(self.point_frames)
        if m == 0 or len(self.offsets) != m or len(self.margins) != m:
            raise InputError(f"{self.name}: point_frames, offsets and margins must have the same "
                             f"non-zero length")
        if not np.all(np.isfinite(np.asarray(self.offsets, dtype=float))) or \
                not np.all(np.isfinite(self.margins)):
            raise InputError(f"{self.name}: offsets and margins must be finite")

    @property
    def frames(self) -> tuple[str, ...]:
        return tuple(self.point_frames)

    def dim(self, nv: int) -> int:
        return len(self.point_frames)

    def request(self, knots: KnotStates) -> SurfaceRequest:
        x, Jx = frame_points(knots, knots.frame(self.point_frames), np.asarray(self.offsets, float))
        return SurfaceRequest(x, carry=Jx)

    def _point_jacobians(self, knots: KnotStates, reading: SurfaceReading) -> FloatArray:
        """J_x (K, m, 3, nv): from the request (its reading carries them), else computed."""
        if reading.carry is not None:
            return reading.carry
        return frame_points(knots, knots.frame(self.point_frames),
                            np.asarray(self.offsets, float))[1]

    def value(self, knots: KnotStates, reading: SurfaceReading | None
              ) -> tuple[FloatArray, FloatArray]:
        reading = need_reading(reading, self.name)
        Jx = self._point_jacobians(knots, reading)
        gap = np.asarray(self.margins)[None, :] - reading.mean
        active = gap > 0
        phi = np.where(active, gap, 0.0)
        J = -np.einsum("kmi,kmij->kmj", reading.gradient, Jx) * active[..., None]
        return phi, J

    def constraint(self, knots: KnotStates, reading: SurfaceReading | None
                   ) -> tuple[FloatArray, FloatArray]:
        """g_i = margin_i - psi(x_i) <= 0, unhinged (psi flattens to the prior mean far from
        the contacts, so the row fades out by itself)."""
        reading = need_reading(reading, self.name)
        Jx = self._point_jacobians(knots, reading)
        g = np.asarray(self.margins)[None, :] - reading.mean
        return g, -np.einsum("kmi,kmij->kmj", reading.gradient, Jx)
