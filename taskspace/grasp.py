"""The paper's grasp problem (IV-D-2/3): the TV catalogue composed over a trajectory.

Every knot: collision avoidance against the table/obstacles and between the robot's own bodies
(``Robot.self_pairs``), the arm and palm kept out of the belief, joint-limit avoidance, a mild
posture term, and the transition metric. Before the grasp knots, the fingers are kept out of the
belief too. Over the last ``align_knots`` knots the
palm's inner side and the finger pads turn toward the belief surface. The last ``grasp_knots``
knots, ramping up: the palm centre weakly toward the contacts' centroid ("move wrist towards the
object") and onto the belief surface, the fingertips onto the surface, and (uncertainty-aware
controllers only) the fingertip variance TV with the tangential Jacobian.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from uagrasp.config import parse_fields
from uagrasp.errors import ConfigError
from uagrasp.robot.model import Robot
from uagrasp.robot.proximity import ProximityModel
from uagrasp.taskspace.problem import TrajectoryProblem
from uagrasp.taskspace.surface import SurfaceModel
from uagrasp.taskspace.tasks import (
    BeliefCollision,
    CollisionAvoidance,
    FingertipVariance,
    JointLimits,
    PositionTarget,
    Posture,
    SurfaceAlignment,
    SurfacePotential,
)


@dataclass(frozen=True)
class GraspSettings:
    """Weights and shapes of the grasp problem (the ``[planner]`` settings).

    Distances are metres, angles radians; the potential psi ~ signed distance (m) near the
    contacts. A precision rho weighs a squared residual: rho |r|^2 in the cost, so its unit is
    that of 1 / r^2 (per m^2 for a distance). Why each default is what it is, with the runs that
    measured it: docs/paper/variants.md.
    """

    #: Knots of the trajectory after the start (the plan's time steps, each a configuration).
    n_knots: int = 20
    #: The last knots the grasp TVs (palm reach, palm and tip potentials, variance) act on,
    #: ramped up by ``ramp_power``; 1 .. n_knots.
    grasp_knots: int = 5
    #: The last knots the palm and finger-pad alignment TVs act on (at most n_knots): longer
    #: than the grasp knots, so that the hand turns to face the belief before it arrives.
    align_knots: int = 10
    #: The transition cost's factor c_w in c_w dq^T W dq between consecutive knots (paper
    #: IV-D-2), dimensionless.
    c_w: float = 1.0
    #: W's diagonal entry of each arm joint (rad^-2).
    arm_metric: float = 1.0
    #: W's diagonal entry of each hand joint (rad^-2): the fingers move more cheaply.
    hand_metric: float = 0.2
    #: Every body's clearance from the table and obstacles (m).
    table_margin: float = 0.03
    #: How much closer the finger bodies may come to the table (m, at most table_margin): their
    #: clearance is table_margin minus this; the arm's and palm's stays table_margin.
    finger_table_relief: float = 0.0
    #: Precision of the table clearance (per m^2).
    table_precision: float = 1e4
    #: The robot's own bodies (``Robot.self_pairs``) kept this far apart at the knots (m; 0
    #: disables), with room for the straight joint-space segments between knots.
    self_margin: float = 0.01
    #: Precision of the self clearance (per m^2).
    self_precision: float = 1e5
    #: The joint-limit band: this fraction of each joint's range inside either limit.
    limit_margin: float = 0.03
    #: Precision of the joint-limit band (per rad^2).
    limit_precision: float = 1e3
    #: A mild pull of every knot toward the home posture (per rad^2).
    posture_precision: float = 1e-2
    #: The palm housing kept this far outside the belief surface at every knot (psi units, ~m).
    belief_margin: float = 0.04
    #: Precision of the belief clearances (per psi^2).
    belief_precision: float = 3e3
    #: The fingertips and pads kept this far outside the belief on the approach (psi units,
    #: ~m; 0 disables), so that the first touch lands at the frontier of the known surface.
    finger_belief_margin: float = 0.02
    #: The palm centre weakly toward the contacts' centroid ("move wrist towards the object"),
    #: a pull that never vanishes where psi is flat (per m^2).
    reach_precision: float = 10.0
    #: The palm centre's potential target (psi units, ~m): 0.02 aims a pre-grasp 2 cm outside
    #: the belief surface.
    palm_target: float = 0.02
    #: Precision of the palm potential target (per psi^2).
    palm_precision: float = 3e2
    #: The palm's inner side facing the belief surface: per (a . n + 1)^2, a the hand axis and
    #: n the surface's unit normal (dimensionless).
    palm_alignment_precision: float = 3e1
    #: The fingertips' potential target (psi units, ~m). 0 puts them on the belief surface (the
    #: paper's "fingertips to the surface"); 0.02 aims 2 cm outside it: the belief lies inside
    #: the true object, so tips aimed at psi = 0 run into it on the way in.
    tips_target: float = 0.02
    #: Precision of the fingertip potential targets (per psi^2).
    tips_precision: float = 1e3
    #: The finger pads facing the belief surface: per (a . n + 1)^2, a a pad's normal
    #: (dimensionless).
    tips_alignment_precision: float = 1e1
    #: Precision of the fingertip variance TV, per (V / V* - 1)^2 (dimensionless): the residual
    #: is normalised by the explore target V*, the largest V on the belief's own surface.
    variance_precision: float = 3.0
    #: The floor of V* (the paper's "V_max"; psi^2, ~m^2): the prior variance cannot be
    #: reached near the belief and made the term a constant.
    variance_floor: float = 0.02
    #: The last knots the variance TV acts on (at most n_knots).
    variance_knots: int = 5
    #: The exponent p of the grasp knots' ramp: knot i of the last n weighs (i / n)^p.
    ramp_power: float = 2.0
    #: 1: the table and self clearances are inequality rows of the QP (d + J dq >= margin),
    #: and the straight segments between knots are kept clear of self-contact; 0 (the default):
    #: penalties.
    collision_constraints: int = 0
    #: With collision_constraints, a pair gets its row when it is within this distance beyond
    #: its margin (m).
    collision_activation: float = 0.02
    #: With collision_constraints, the self clearance of the straight segments between knots
    #: (m; CollisionAvoidance(swept=True)).
    self_swept_margin: float = 0.002

    @classmethod
    def from_mapping(cls, data: Mapping[str, Any], where: str = "planner") -> GraspSettings:
        """Build from a settings mapping (``where``: its name in messages, the settings
        file's section); unknown keys and bad values raise ConfigError."""
        s = parse_fields(cls, data, where)
        for key in data:
            v = getattr(s, key)
            if not np.isfinite(v) or v < 0:
                raise ConfigError(f"{where}.{key}: must be finite and >= 0, got {data[key]!r}")
        if s.n_knots < 2 or not 1 <= s.grasp_knots <= s.n_knots or s.align_knots < 1 \
                or s.variance_knots < 1:
            raise ConfigError("planner: need n_knots >= 2, 1 <= grasp_knots <= n_knots, and "
                              "align_knots, variance_knots >= 1")
        if s.finger_table_relief > s.table_margin:
            raise ConfigError(f"{where}.finger_table_relief: at most table_margin "
                              f"({s.table_margin} m), got {s.finger_table_relief!r}")
        if s.collision_constraints not in (0, 1) or s.collision_activation <= 0:
            raise ConfigError("planner: collision_constraints must be 0 or 1, and "
                              "collision_activation > 0 m")
        return s


def grasp_problem(robot: Robot, belief: SurfaceModel, obstacles: ProximityModel,
                  settings: GraspSettings | None = None,
                  variance_target: Sequence[float] | None = None,
                  start: np.ndarray | None = None, tangential: bool = True,
                  reach_target: Sequence[float] | None = None,
                  self_proximity: ProximityModel | None = None) -> TrajectoryProblem:
    """The paper's grasp trajectory problem on a belief.

    Args:
        robot: the robot.
        belief: the surface model (a GPISP); the planner never sees the true object.
        obstacles: proximities of the robot's bodies to the table and other obstacles.
        settings: weights (default GraspSettings()).
        variance_target: None for the naive controller (no variance TV); else one target per
            fingertip: V* to explore (the loop's belief-relative V_max), 0 to exploit (IV-C).
        start: first configuration (default robot.home).
        tangential: the variance TV's Jacobian variant (paper IV-B-2) or the plain eq. 2.
        reach_target: the world point (3,) the palm centre is weakly pulled toward; default the
            centroid of the belief's ``observations`` (SurfaceModel) when it has any, else none.
        self_proximity: the robot's self pairs (default: built from ``robot.self_pairs``; pass
            one to reuse it across plans).
    """
    s = settings or GraspSettings()
    metric = np.full(robot.nv, s.arm_metric)
    metric[robot.hand_dofs] = s.hand_metric
    prob = TrajectoryProblem(robot, robot.home if start is None else start, s.n_knots, metric,
                             s.c_w, belief)
    # The terms in the paper's order (IV-D-3); the order also fixes the QP's summation order.
    _clearance_terms(prob, obstacles, self_proximity, s)
    knots, ramp = prob.ramp(s.grasp_knots, s.ramp_power)
    _belief_collision_terms(prob, s, [k for k in range(1, s.n_knots + 1) if k not in knots])
    if reach_target is None and belief.observations is not None:
        obs = belief.observations  # a GPISP's: its contacts, not its free-space values
        pts = np.asarray(getattr(obs, "surface_points", obs.points))
        reach_target = pts.mean(axis=0) if len(pts) else None
    _grasp_terms(prob, s, knots, ramp, reach_target)
    if variance_target is not None:
        v_knots, v_ramp = prob.ramp(s.variance_knots, s.ramp_power)
        # Normalised by the largest target: the residual is (V - V*) / V*, of order 1.
        scale = max(max(float(v) for v in variance_target), s.variance_floor, 1e-12)
        prob.add(FingertipVariance("variance", target=tuple(float(v) for v in variance_target),
                                   precision=s.variance_precision / scale ** 2,
                                   points=robot.hand.fingertips, tangential=tangential),
                 v_knots, v_ramp)
    return prob


def _clearance_terms(prob: TrajectoryProblem, obstacles: ProximityModel,
                     self_proximity: ProximityModel | None, s: GraspSettings) -> None:
    """Table (and obstacle) and self clearance, as penalties or inequality rows (with swept
    self segments), then the joint-limit band and the posture pull."""
    robot = prob.robot
    hard = bool(s.collision_constraints)
    kind = "ineq" if hard else "cost"
    margin: float | tuple[float, ...] = s.table_margin
    if s.finger_table_relief > 0:
        # The finger bodies (Body.finger >= 0) may come nearer the table and obstacles than
        # the arm and palm: a 3 cm margin for every body kept every contact at least ~3 cm
        # above the table, so the lower walls of an object standing on it were never touched.
        finger = s.table_margin - s.finger_table_relief
        margin = tuple(finger if robot.bodies[b].finger >= 0 else s.table_margin
                       for b in obstacles.body)
    prob.add(CollisionAvoidance("table", precision=s.table_precision, proximity=obstacles,
                                margin=margin, activation=s.table_margin + s.collision_activation),
             kind=kind)
    if s.self_margin > 0 and robot.self_pairs:
        if self_proximity is None:
            self_proximity = ProximityModel(robot, (), self_pairs=robot.self_pairs)
        prob.add(CollisionAvoidance("self_collision", precision=s.self_precision,
                                    proximity=self_proximity, margin=s.self_margin,
                                    activation=s.self_margin + s.collision_activation,
                                    swept=hard,
                                    swept_margin=s.self_swept_margin), kind=kind)
    prob.add(JointLimits("limits", precision=s.limit_precision, lower=tuple(robot.lower),
                         upper=tuple(robot.upper), margin=s.limit_margin))
    prob.add(Posture("posture", precision=s.posture_precision, reference=tuple(robot.home),
                     weights=tuple(np.ones(robot.nv))))


def _belief_collision_terms(prob: TrajectoryProblem, s: GraspSettings,
                            approach: list[int]) -> None:
    """The palm housing out of the belief at every knot, the fingers on the approach."""
    hand = prob.robot.hand
    # the palm housing and what is behind it (HandSpec.belief_points, wrist frame)
    prob.add(BeliefCollision("belief_collision", precision=s.belief_precision,
                             point_frames=tuple(hand.wrist for _ in hand.belief_points),
                             offsets=tuple(p for p, _ in hand.belief_points),
                             margins=tuple(m for _, m in hand.belief_points)))
    if approach and s.finger_belief_margin > 0:
        # On the way in, the fingers stay out of the belief too: cutting through the known
        # part of the object would only touch it again where it is already known, so the
        # first contact of a grasp lands at the frontier of the known surface instead.
        fingers = (*hand.fingertips, *hand.proximal_pads)
        prob.add(BeliefCollision("finger_belief_collision", precision=s.belief_precision,
                                 point_frames=fingers,
                                 offsets=tuple((0.0, 0.0, 0.0) for _ in fingers),
                                 margins=tuple(s.finger_belief_margin for _ in fingers)),
                 approach)


def _grasp_terms(prob: TrajectoryProblem, s: GraspSettings, knots: list[int], ramp: np.ndarray,
                 reach_target: Sequence[float] | None) -> None:
    """Move the wrist toward the object, palm and fingertips onto the belief surface, facing
    it (the grasp knots, ramped; the alignment over the last align_knots)."""
    hand = prob.robot.hand
    if reach_target is not None and s.reach_precision > 0:
        # psi is flat (the prior mean) away from the contacts: without a pull that never
        # vanishes, a plan that strays there (e.g. the variance TV seeking V_max) stays there.
        prob.add(PositionTarget("reach", target=tuple(float(v) for v in reach_target),
                                precision=s.reach_precision, points=(hand.palm_center,)),
                 knots, ramp)
    prob.add(SurfacePotential("palm", target=s.palm_target, precision=s.palm_precision,
                              points=(hand.palm_center,)), knots, ramp)
    # The hand may turn toward the object earlier than it closes in on it, so that it arrives
    # already facing the surface instead of sweeping in at the home orientation.
    a_knots, a_ramp = prob.ramp(s.align_knots, s.ramp_power)
    prob.add(SurfaceAlignment("palm_alignment", precision=s.palm_alignment_precision,
                              points=(hand.palm_center,)), a_knots, a_ramp)
    prob.add(SurfacePotential("fingertips", target=s.tips_target, precision=s.tips_precision,
                              points=hand.fingertips), knots, ramp)
    prob.add(SurfaceAlignment("finger_alignment", precision=s.tips_alignment_precision,
                              points=hand.fingertips), a_knots, a_ramp)
