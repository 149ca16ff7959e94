"""A lift test of a grasp in MuJoCo: squeeze, lift the palm, hold; does the object stay?

The test starts where the kinematic ``World.close`` ended (the hand around the object, every
finger stopped at its contact): the robot at q, the true object resting on the table. Then, in
MuJoCo (CPU, the scene of :mod:`uagrasp.robot.mjcf`):

1. **squeeze** (``squeeze_time``): each finger's first joint (its proximal flexion; a gripper's
   finger slide) pushes toward its close target with a bounded torque (``finger_torque`` N m, or
   ``finger_force`` N for a prismatic finger); the finger's other joints and the knuckles hold
   their close() angles, with the same bound. Closing the distal joints too curls the
   fingertips under a box and lifts it before the arm does (measured: 2.5 cm, against 0.3 mm
   with the distals held), which would judge the squeeze, not the grasp.
2. **lift** (``lift_time``): the arm joints follow the inverse kinematics of the palm frame
   (``HandSpec.palm_center``) raised by ``lift_height`` along world +z, keeping its orientation,
   on a minimum-jerk profile; the fingers keep squeezing.
3. **hold** (``hold_time``): the arm stands still, the fingers keep squeezing.

The arm's joints are stiff position servos (``arm_stiffness``, bounded by ``arm_torque``) and
the robot's bodies are gravity compensated (MuJoCo ``gravcomp``), as a real arm's controller
would do: what is judged is the hand's grip, not the arm's sag.

The grasp **holds** (``LiftResult.lifted``) if at the end of the hold the object's pose in the
palm frame is within ``max_displacement`` (m) and ``max_rotation`` (deg) of its pose at the
start (before the squeeze), and its lowest point is at least ``min_clearance`` above the table.

Contacts: MuJoCo's elliptic friction cones with ``impratio`` 10 (the default pyramidal cone
with impratio 1 let a 1.3 kg box held 1 s creep 2.6 cm; this, 7 mm), sliding ``friction`` and
torsional friction (``condim`` 4: a finger pad resists spinning about its normal, as a soft
finger does) on every geom; MuJoCo combines a pair's coefficients by their maximum.

Deterministic: the same inputs give the same result (MuJoCo is deterministic on one machine).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pinocchio as pin

from uagrasp.checks import as_finite_array
from uagrasp.errors import InputError
from uagrasp.robot.mjcf import robot_mjcf, shape_mass_properties, world_body
from uagrasp.robot.model import Robot
from uagrasp.robot.world import WorldObject, default_table
from uagrasp.types import FloatArray

IK_WAYPOINTS = 5
"""Palm heights at which the lift's arm configuration is solved (linear in between)."""


@dataclass(frozen=True)
class LiftSettings:
    """The lift test's physics and criteria. SI units: m, s, kg, N, N m; angles in degrees.

    Attributes:
        friction: sliding friction coefficient of every geom (robot, object, table), > 0.
        torsional_friction: torsional friction (m: torque per newton of normal force) of every
            geom, >= 0; 0 gives point contacts (condim 3).
        density: the object's density, kg/m^3 (its mass = density x volume); 500 = a dense wood
            (the big box 0.16 x 0.14 x 0.12 weighs 1.34 kg).
        finger_torque: the bound of every revolute finger joint's torque, N m (the SDH's
            proximal joints give about 2 N m).
        finger_force: the bound of every prismatic finger joint's force, N.
        squeeze_angle: how far past its close() angle a revolute finger's first joint is
            driven, rad; the finger servos' stiffness is finger_torque / squeeze_angle, so a
            finger blocked at its contact pushes with finger_torque, and one pushed back by
            the others pushes harder (up to the bound): the grip finds a balance instead of
            the stronger side pushing the object out.
        squeeze_slide: the same for a prismatic finger, m (stiffness finger_force /
            squeeze_slide).
        arm_torque: the bound of every arm joint's torque (N m; N for a prismatic joint).
        arm_stiffness: the arm servos' stiffness, N m/rad (critically damped with the joint's
            armature).
        timestep: MuJoCo's time step, s.
        impratio: MuJoCo's frictional-to-normal impedance ratio (elliptic cones), >= 1.
        squeeze_time, lift_time, hold_time: the phases' durations, s.
        lift_height: how far the palm rises (world +z), m.
        max_displacement: the largest displacement of the object in the palm frame, m.
        max_rotation: the largest rotation of the object in the palm frame, degrees.
        min_clearance: the smallest height of the object's lowest point above the table at the
            end, m.
        record_interval: the recording's sampling interval, s (rounded to whole steps).
    """

    friction: float = 1.0
    torsional_friction: float = 0.005
    density: float = 500.0
    finger_torque: float = 1.5
    finger_force: float = 20.0
    squeeze_angle: float = 0.1
    squeeze_slide: float = 0.01
    arm_torque: float = 300.0
    arm_stiffness: float = 3000.0
    timestep: float = 0.002
    impratio: float = 10.0
    squeeze_time: float = 0.4
    lift_time: float = 1.0
    hold_time: float = 1.0
    lift_height: float = 0.10
    max_displacement: float = 0.02
    max_rotation: float = 15.0
    min_clearance: float = 0.01
    record_interval: float = 0.01

    def __post_init__(self) -> None:
        for name, (lo, hi, lo_open) in _RANGES.items():
            value = getattr(self, name)
            ok = isinstance(value, (int, float)) and not isinstance(value, bool)
            v = float(value) if ok else math.nan
            if not (math.isfinite(v) and (v > lo if lo_open else v >= lo) and v <= hi):
                raise InputError(f"LiftSettings.{name} must be a finite number in "
                                 f"{'(' if lo_open else '['}{lo:g}, {hi:g}], got {value!r}")
            object.__setattr__(self, name, v)
        if self.record_interval < self.timestep:
            raise InputError(f"LiftSettings.record_interval ({self.record_interval:g} s) must "
                             f"be at least the timestep ({self.timestep:g} s)")

    @property
    def duration(self) -> float:
        """The simulated time, s."""
        return self.squeeze_time + self.lift_time + self.hold_time


# field -> (lower bound, upper bound, lower bound excluded)
_RANGES: dict[str, tuple[float, float, bool]] = {
    "friction": (0.0, 10.0, True), "torsional_friction": (0.0, 0.1, False),
    "density": (0.0, 1e5, True), "finger_torque": (0.0, 1e3, True),
    "finger_force": (0.0, 1e4, True), "squeeze_angle": (0.0, 1.0, True),
    "squeeze_slide": (0.0, 0.1, True), "arm_torque": (0.0, 1e4, True),
    "arm_stiffness": (0.0, 1e6, True), "timestep": (0.0, 0.01, True),
    "impratio": (1.0, 1e3, False), "squeeze_time": (0.0, 10.0, True),
    "lift_time": (0.0, 10.0, True), "hold_time": (0.0, 10.0, False),
    "lift_height": (0.0, 1.0, True), "max_displacement": (0.0, 1.0, True),
    "max_rotation": (0.0, 180.0, True), "min_clearance": (0.0, 1.0, False),
    "record_interval": (0.0, 10.0, True),
}


@dataclass(frozen=True)
class LiftResult:
    """The outcome of one lift test, and its recording.

    Attributes:
        lifted: the grasp held (displacement, rotation and clearance within the settings).
        fingers_in_contact: fingers touching the object at the end of the hold.
        fingers_after_squeeze: fingers touching the object at the end of the squeeze.
        displacement: the object's displacement in the palm frame, start to end, m.
        rotation: the object's rotation in the palm frame, start to end, degrees.
        clearance: the height of the object's lowest point above the table top at the end, m
            (inf without a table).
        reason: "" if lifted, else why not: "left on the table" (below min_clearance) or
            "moved in the hand" (lifted, but displaced or rotated beyond the bounds).
        times: the recording's times (M,), s.
        q: the robot's configurations (M, nq), in the Robot's q order.
        object_pose: the object's world pose (M, 7): position (m), then the quaternion
            (w, x, y, z).
        phases: the times (s) at which the squeeze, lift and hold end.
        build_seconds, sim_seconds: wall-clock time of the model build and the simulation.
    """

    lifted: bool
    fingers_in_contact: int
    fingers_after_squeeze: int
    displacement: float
    rotation: float
    clearance: float
    reason: str
    times: FloatArray = field(repr=False)
    q: FloatArray = field(repr=False)
    object_pose: FloatArray = field(repr=False)
    phases: tuple[float, float, float] = (0.0, 0.0, 0.0)
    build_seconds: float = field(default=0.0, compare=False)
    sim_seconds: float = field(default=0.0, compare=False)

    def object_transforms(self) -> FloatArray:
        """The recorded object poses as T_world_object (M, 4, 4)."""
        T = np.tile(np.eye(4), (len(self.object_pose), 1, 1))
        T[:, :3, 3] = self.object_pose[:, :3]
        for k, quat in enumerate(self.object_pose[:, 3:]):
            T[k, :3, :3] = _rotation(quat)
        return T


def _rotation(quat: FloatArray) -> FloatArray:
    """Rotation matrix (3, 3) of a MuJoCo quaternion (w, x, y, z)."""
    w, x, y, z = (float(v) for v in quat)
    return np.array(pin.Quaternion(w, x, y, z).normalized().matrix())


# --- inverse kinematics of the palm -----------------------------------------------------------
def arm_dofs(robot: Robot) -> list[int]:
    """The coordinates of q that are not the hand's (``Robot.hand_dofs``): the arm's."""
    hand = set(robot.hand_dofs)
    return [k for k in range(robot.nq) if k not in hand]


def palm_ik(robot: Robot, q0: object, T_world_palm: object, dofs: list[int] | None = None,
            iters: int = 200, tol: float = 1e-10) -> tuple[FloatArray, float, float]:
    """A configuration whose palm frame (``HandSpec.palm_center``) is at ``T_world_palm``.

    Damped least squares on the frame's 6D error (the log of the pose error, in the palm
    frame), moving only ``dofs`` (default: :func:`arm_dofs`), clipped into the joint limits at
    every step, from ``q0`` (nq,). Returns (q (nq,), position error m, rotation error rad); the
    caller decides whether the errors are small enough (a target out of reach is not an error
    here).
    """
    q = robot.check_q(q0, "palm_ik q0", tol=1e-6).copy()
    target = pin.SE3(as_finite_array(T_world_palm, "T_world_palm", (4, 4)))
    model, data = robot.model, robot.model.createData()
    fid = robot.frame_id(robot.hand.palm_center)
    cols = arm_dofs(robot) if dofs is None else list(dofs)
    err = np.zeros(6)
    for _ in range(int(iters)):
        pin.framesForwardKinematics(model, data, q)
        err = np.array(pin.log6(data.oMf[fid].actInv(target)).vector)
        if float(err @ err) < tol * tol:
            break
        J = pin.computeFrameJacobian(model, data, q, fid, pin.ReferenceFrame.LOCAL)[:, cols]
        # Damping grows with the error: a far target takes bounded steps, a near one Newton's.
        lam = 1e-6 + 1e-3 * float(err @ err)
        free = np.ones(len(cols), dtype=bool)
        for _ in range(len(cols)):
            # A joint at a limit that the step pushes further is held there and the step
            # solved again without it: clipping it would turn Newton's steps into a crawl.
            Jf = J[:, free]
            dq = np.zeros(len(cols))
            dq[free] = Jf.T @ np.linalg.solve(Jf @ Jf.T + lam * np.eye(6), err)
            stuck = free & (((q[cols] >= robot.upper[cols]) & (dq > 0))
                            | ((q[cols] <= robot.lower[cols]) & (dq < 0)))
            if not stuck.any():
                break
            free &= ~stuck
        q[cols] = np.clip(q[cols] + dq, robot.lower[cols], robot.upper[cols])
    pin.framesForwardKinematics(model, data, q)
    err = np.array(pin.log6(data.oMf[fid].actInv(target)).vector)
    return q, float(np.linalg.norm(err[:3])), float(np.linalg.norm(err[3:]))


def palm_pose(robot: Robot, q: object) -> FloatArray:
    """T_world_palm (4, 4) of the palm frame (``HandSpec.palm_center``) at q (nq,)."""
    q = robot.check_q(q, "q", tol=1e-6)
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, q)
    return np.array(data.oMf[robot.frame_id(robot.hand.palm_center)].homogeneous)


# --- the scene and the test ---------------------------------------------------------------------
ARM_ARMATURE = 0.1
"""kg m^2 (kg for a slide): the arm joints' reflected motor inertia (a real arm's gear train;
it keeps stiff servos on the light links stable at a 2 ms step)."""

FINGER_ARMATURE = 0.005
"""kg m^2 (kg): the same for the finger joints."""


class LiftScene:
    """A MuJoCo model of the robot, the table and the true object as a free body, built once
    and run from any start configuration (:meth:`run`).

    Args:
        robot: the robot (any preset; its MJCF is written once per Robot instance).
        true_object: the object, resting on the table, a free body of ``settings.density``.
        table: the table (a static box; default ``default_table()``), or None.
        settings: the physics and the criteria.

    Raises:
        InputError: naming a setting, a body or a joint MuJoCo cannot represent.
    """

    def __init__(self, robot: Robot, true_object: WorldObject,
                 table: WorldObject | str | None = "default",
                 settings: LiftSettings | None = None):
        import mujoco

        t0 = time.perf_counter()
        self.robot = robot
        self.true_object = true_object
        self.table = default_table() if isinstance(table, str) else table
        self.settings = settings if settings is not None else LiftSettings()
        self.parts = robot_mjcf(robot)
        xml = self._xml()
        try:
            self.model = mujoco.MjModel.from_xml_string(xml)
        except ValueError as exc:
            raise InputError(f"the lift scene of {robot.name} with {true_object!r} does not "
                             f"compile in MuJoCo: {exc}") from exc
        m = self.model
        self._qadr = np.array([m.jnt_qposadr[m.joint(n).id] for n in self.parts.joints])
        self._vadr = np.array([m.jnt_dofadr[m.joint(n).id] for n in self.parts.joints])
        self._mimic = [(int(m.jnt_qposadr[m.joint(a).id]), int(m.jnt_qposadr[m.joint(b).id]),
                        c0, c1) for a, b, c0, c1 in self.parts.mimics]
        self._obj_adr = int(m.jnt_qposadr[m.joint("object").id])
        self._palm = int(m.site("palm_center").id)
        finger = np.full(m.ngeom, -2)  # -2: not the robot's
        for name, f in self.parts.geom_finger.items():
            finger[m.geom(name).id] = f
        self._geom_finger = finger
        self._object_geom = np.array([m.geom_bodyid[g] == m.body("object").id
                                      for g in range(m.ngeom)])
        self._lowest = shape_mass_properties(true_object.shape)[2]  # hull vertices (n, 3)
        self.build_seconds = time.perf_counter() - t0

    def _xml(self) -> str:
        s, parts, robot = self.settings, self.parts, self.robot
        assets: list[str] = [parts.assets]
        world = [parts.bodies, world_body(self.true_object, True, s.density, assets, "object")]
        if self.table is not None:
            world.append(world_body(self.table, False, s.density, assets, "table"))
        condim = 4 if s.torsional_friction > 0 else 3
        friction = f"{s.friction!r} {s.torsional_friction!r} 0.0001"
        return "".join([
            '<mujoco model="uagrasp lift"><compiler angle="radian" autolimits="true" '
            'balanceinertia="true"/>',
            f'<option timestep="{s.timestep!r}" cone="elliptic" impratio="{s.impratio!r}" '
            'integrator="implicitfast"/>',
            f'<default><geom condim="{condim}" friction="{friction}"/>',
            '<default class="robot"/><default class="world"/>',
            f'<default class="arm"><joint armature="{ARM_ARMATURE!r}"/></default>',
            f'<default class="finger"><joint armature="{FINGER_ARMATURE!r}"/></default>',
            '</default>', f'<asset>{"".join(assets)}</asset>',
            f'<worldbody>{"".join(world)}</worldbody>',
            f'<equality>{parts.equality}</equality>' if parts.equality else "",
            f'<actuator>{"".join(self._actuator(k) for k in range(robot.nq))}</actuator>',
            '</mujoco>'])

    def _actuator(self, k: int) -> str:
        """A torque-bounded position servo on coordinate k, critically damped (MuJoCo's
        ``dampratio`` 1: the damping from the joint's reflected inertia, armature included):
        stiff on the arm; on a finger reaching its bound at the squeeze's travel."""
        s, robot = self.settings, self.robot
        hinge = self.parts.hinge[k]
        if k in set(arm_dofs(robot)):
            kp, bound = s.arm_stiffness, s.arm_torque
        else:
            bound = s.finger_torque if hinge else s.finger_force
            kp = bound / (s.squeeze_angle if hinge else s.squeeze_slide)
        return (f'<position name="a{k}" joint="{self.parts.joints[k]}" kp="{kp!r}" '
                f'dampratio="1" forcelimited="true" forcerange="{-bound!r} {bound!r}"/>')

    # --- running --------------------------------------------------------------------------
    def run(self, q: object) -> LiftResult:
        """The lift test from configuration q (nq,): the robot at the end of ``World.close``.

        Raises:
            InputError: naming ``q`` when it has the wrong shape, is not finite or is outside
                the joint limits.
        """
        import mujoco

        robot, s, m = self.robot, self.settings, self.model
        q = robot.check_q(q, "q", tol=1e-6)
        t0 = time.perf_counter()
        data = mujoco.MjData(m)
        data.qpos[self._qadr] = q
        for qa, qb, offset, scaling in self._mimic:
            data.qpos[qa] = offset + scaling * data.qpos[qb]
        mujoco.mj_forward(m, data)
        T_palm_object0 = np.linalg.inv(self._palm_pose(data)) @ self._object_pose(data)
        arm = np.array(arm_dofs(robot), dtype=int)
        data.ctrl[:] = self._squeeze_targets(q)
        dt = s.timestep
        ends = np.cumsum([s.squeeze_time, s.lift_time, s.hold_time])
        n_squeeze, n_steps = round(s.squeeze_time / dt), round(float(ends[-1]) / dt)
        # The arm's targets at every step of the lift, then its last one for the hold.
        tau = (np.arange(n_squeeze + 1, n_steps + 1) * dt - s.squeeze_time) / s.lift_time
        arm_targets = _interpolate(self._arm_plan(q), tau)
        every = max(1, round(s.record_interval / dt))
        times, Q, poses = [0.0], [q.copy()], [self._object_qpos(data)]
        after_squeeze = 0
        for i in range(1, n_steps + 1):
            if i > n_squeeze:
                data.ctrl[arm] = arm_targets[i - n_squeeze - 1]
            mujoco.mj_step(m, data)
            if i == n_squeeze:
                after_squeeze = self._fingers_touching(data)
            if i % every == 0 or i == n_steps:
                times.append(i * dt)
                Q.append(data.qpos[self._qadr].copy())
                poses.append(self._object_qpos(data))
        T_palm_object = np.linalg.inv(self._palm_pose(data)) @ self._object_pose(data)
        delta = np.linalg.inv(T_palm_object0) @ T_palm_object
        displacement = float(np.linalg.norm(T_palm_object[:3, 3] - T_palm_object0[:3, 3]))
        rotation = float(np.degrees(np.linalg.norm(pin.log3(delta[:3, :3]))))
        clearance = self._clearance(data)
        reason = ("left on the table" if clearance < s.min_clearance else
                  "moved in the hand" if displacement > s.max_displacement
                  or rotation > s.max_rotation else "")
        return LiftResult(
            lifted=not reason, fingers_in_contact=self._fingers_touching(data),
            fingers_after_squeeze=after_squeeze, displacement=displacement, rotation=rotation,
            clearance=clearance, reason=reason, times=np.array(times), q=np.array(Q),
            object_pose=np.array(poses), phases=(float(ends[0]), float(ends[1]), float(ends[2])),
            build_seconds=self.build_seconds, sim_seconds=time.perf_counter() - t0)

    def _squeeze_targets(self, q: FloatArray) -> FloatArray:
        """Servo targets of the squeeze (nq,): every finger's first joint squeeze_angle (or
        squeeze_slide) past q toward its close target, every other coordinate at q."""
        robot, s = self.robot, self.settings
        target = q.copy()
        for dofs in robot.finger_dofs:
            d = dofs[0]
            closing = robot.close_target[d] - q[d]
            if abs(closing) < 1e-9:  # at its close target already: close away from mid-range
                closing = robot.close_target[d] - 0.5 * (robot.lower[d] + robot.upper[d])
            travel = s.squeeze_angle if self.parts.hinge[d] else s.squeeze_slide
            target[d] = q[d] + math.copysign(travel, closing)
        return target

    def _arm_plan(self, q: FloatArray) -> FloatArray:
        """Arm configurations (IK_WAYPOINTS + 1, n_arm) at evenly spaced palm heights from 0 to
        ``lift_height`` above the start, each warm-started from the one below."""
        T = palm_pose(self.robot, q)
        arm = arm_dofs(self.robot)
        plan, qk = [q[arm]], q
        for k in range(1, IK_WAYPOINTS + 1):
            Tk = T.copy()
            Tk[2, 3] += self.settings.lift_height * k / IK_WAYPOINTS
            qk, _, _ = palm_ik(self.robot, qk, Tk, arm, iters=50)
            plan.append(qk[arm])
        return np.array(plan)

    def _palm_pose(self, data: Any) -> FloatArray:
        T = np.eye(4)
        T[:3, :3] = np.asarray(data.site_xmat[self._palm]).reshape(3, 3)
        T[:3, 3] = data.site_xpos[self._palm]
        return T

    def _object_qpos(self, data: Any) -> FloatArray:
        return np.array(data.qpos[self._obj_adr:self._obj_adr + 7])

    def _object_pose(self, data: Any) -> FloatArray:
        qpos = self._object_qpos(data)
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = _rotation(qpos[3:]), qpos[:3]
        return T

    def _fingers_touching(self, data: Any) -> int:
        """How many fingers have a geom in contact (penetration >= 0) with the object."""
        contact = data.contact
        if len(contact) == 0:
            return 0
        g = np.asarray(contact.geom, dtype=int).reshape(-1, 2)
        active = np.asarray(contact.dist) <= 0.0
        obj, finger = self._object_geom[g], self._geom_finger[g]
        hit = np.where(obj[:, 0], finger[:, 1], np.where(obj[:, 1], finger[:, 0], -2))
        return len(set(hit[active & (hit >= 0)].tolist()))

    def _clearance(self, data: Any) -> float:
        """Height of the object's lowest point above the table top, m (inf without a table)."""
        if self.table is None:
            return math.inf
        T = self._object_pose(data)
        lowest = float(np.min(self._lowest @ T[:3, :3].T[:, 2] + T[2, 3]))
        return lowest - float(self.table.bounds()[1, 2])


def _interpolate(plan: FloatArray, tau: FloatArray) -> FloatArray:
    """The arm's targets (len(tau), n_arm) at lift progress tau (0..1, clipped) on a
    minimum-jerk profile, linear between the plan's waypoints (K, n_arm)."""
    tau = np.clip(tau, 0.0, 1.0)
    s = tau**3 * (10.0 - 15.0 * tau + 6.0 * tau**2) * (len(plan) - 1)
    k = np.minimum(s.astype(int), len(plan) - 2)
    return plan[k] + (s - k)[:, None] * (plan[k + 1] - plan[k])


def lift_test(robot: Robot, q: object, true_object: WorldObject,
              table: WorldObject | str | None = "default",
              settings: LiftSettings | None = None) -> LiftResult:
    """The lift test of the grasp at q (nq,), the end of ``World.close`` (see the module):
    ``LiftScene(robot, true_object, table, settings).run(q)``."""
    return LiftScene(robot, true_object, table, settings).run(q)
