"""Kinematic state at one configuration: computed once, read by every task variable."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import pinocchio as pin

from uagrasp import kernels
from uagrasp.checks import as_finite_array
from uagrasp.errors import InputError
from uagrasp.robot.batched import BatchedKinematics, cross
from uagrasp.robot.model import Robot
from uagrasp.types import FloatArray


@dataclass(frozen=True)
class KinematicState:
    """Frames and Jacobians of a robot at one configuration q.

    All quantities are in the world frame; frame Jacobians are 6 x nv with rows
    [linear; angular] in LOCAL_WORLD_ALIGNED convention (the linear rows are the velocity of the
    frame origin).

    Attributes:
        q: the configuration, (nq,), radians.
        frame_names: the task frames: robot.task_frames, then the Kinematics' extra frames.
        positions: frame origins, (F, 3), metres.
        rotations: frame orientations R_world_frame, (F, 3, 3).
        jacobians: frame Jacobians, (F, 6, nv).
        dof_columns: WORLD-frame twist of every joint (6, nvExtended + 1): Pinocchio's joint
            Jacobian buffer (one column per joint, mimic joints included; linear rows are the
            velocity of the point at the world origin) and a zero column. Body Jacobians index
            into it (``Robot.body_columns``): one array read instead of a call per body.
    """

    q: FloatArray
    frame_names: tuple[str, ...]
    positions: FloatArray
    rotations: FloatArray
    jacobians: FloatArray
    dof_columns: FloatArray

    @classmethod
    def _trusted(cls, q: FloatArray, frame_names: tuple[str, ...], positions: FloatArray,
                 rotations: FloatArray, jacobians: FloatArray, dof_columns: FloatArray
                 ) -> KinematicState:
        """The state without the dataclass __init__ (six frozen-field setattr calls, a few us
        per state): for Kinematics, whose arrays are fresh and of the documented shapes."""
        state = object.__new__(cls)
        object.__setattr__(state, "__dict__", {
            "q": q, "frame_names": frame_names, "positions": positions, "rotations": rotations,
            "jacobians": jacobians, "dof_columns": dof_columns})
        return state

    def index(self, name: str) -> int:
        """Row of a task frame in positions/rotations/jacobians."""
        try:
            return self.frame_names.index(name)
        except ValueError:
            raise InputError(f"{name!r} is not a task frame; task frames: "
                             f"{list(self.frame_names)}") from None

    def point_jacobians(self, robot: Robot, bodies: FloatArray, points: FloatArray) -> FloatArray:
        """Linear Jacobians (P, 3, nv) of world points (P, 3) rigidly attached to bodies (P,).

        v_p = v_0 + w x p with (v_0, w) the WORLD twist, so J_p = J_lin - [p]x J_ang,
        vectorised over the points.
        """
        cols = robot.body_columns[np.asarray(bodies, dtype=int)]  # (P, nv)
        J = np.moveaxis(self.dof_columns[:, cols], 0, 1)  # (P, 6, nv)
        lin, ang = J[:, :3, :], J[:, 3:, :]
        return lin + np.cross(ang, points[:, :, None], axisa=1, axisb=1, axisc=1)


class Kinematics:
    """Computes KinematicState for a robot; holds the Pinocchio data buffer (one per thread)."""

    def __init__(self, robot: Robot, frames: Sequence[str] = ()):
        """``frames``: model frames to compute besides ``robot.task_frames`` (any frame of the
        model may be a task frame; InputError naming an unknown one)."""
        self.robot = robot
        self.model = robot.model
        extra = tuple(f for f in dict.fromkeys(frames) if f not in robot.task_frames)
        self.frame_names: tuple[str, ...] = (*robot.task_frames, *extra)
        self._frame_ids = [*robot.task_frame_ids, *(robot.frame_id(f) for f in extra)]
        self._n_ext = int(robot.model.nvExtended)
        # robot/batched.py's BatchedKinematics, built at the first states()
        self._batched: BatchedKinematics | None = None
        # state()'s model: the frame model, or the robot's for a model with mimic joints.
        self._frames = _FrameModel.build(robot, self._frame_ids)
        self.data = (robot.model if self._frames is None else self._frames.model).createData()
        # The frame model's configuration: q, then the extra joints' zeros. Pinocchio only
        # reads it, so one buffer serves every call (a concatenate per call costs 2 us).
        self._q_frames = None if self._frames is None else np.concatenate(
            (np.zeros(robot.nq), self._frames.q_pad))

    def state(self, q: FloatArray, check: bool = True) -> KinematicState:
        """Forward kinematics, task frame placements and Jacobians, coordinate twists.

        Computed on ``_FrameModel`` (the robot's model with a fixed joint at every task frame):
        one Pinocchio call for the joint twists, one for all frame poses
        (``computeStaticRegressor``), and the LOCAL_WORLD_ALIGNED frame Jacobians from one
        product of the frames' [[I, -[p]x], [0, I]] blocks with the twists. Pinocchio's
        per-frame calls and numpy's conversions were most of the cost, not the arithmetic. A
        model with mimic joints (which computeStaticRegressor rejects) takes Pinocchio's
        per-frame calls. Equal to them to 1e-12 (tests/robot/test_kinematics.py).

        Args:
            q: configuration (nq,), radians; validated (finite, in limits) unless check=False.

        Returns:
            A KinematicState whose arrays belong to this call only (fresh arrays or views into
            them, never Pinocchio's buffers): it stays valid after later calls.
        """
        if check:
            q = self.robot.check_q(q)
        fm, data = self._frames, self.data
        if fm is None:
            return self._per_frame(q, data)
        model = fm.model
        # q into the frame model's configuration (the extra joints stay 0); the state gets a copy.
        q_frames = self._q_frames
        assert q_frames is not None  # built with the frame model
        q_frames[:fm.nq] = q
        # computeJointJacobians returns a fresh copy of data.J (6, width); its column n_ext is
        # the first extra joint's, zero (zero axis): dof_columns' trailing zero column.
        twists = pin.computeJointJacobians(model, data, q_frames)
        poses = pin.computeStaticRegressor(model, data, q_frames).take(fm.pose_index)  # (F, 16)
        # J_f = [[I, -[p_f]x], [0, I]] @ the twists of f's chain: all frames' 6 x 6 blocks from
        # [1, p_f] in one product, every block against every twist, each frame's own columns.
        shift = (poses[:, 12:] @ _SHIFT).reshape(6 * fm.n_frames, 6)
        jacobians = (shift @ twists).take(fm.jacobian_index)
        return KinematicState._trusted(q_frames[:fm.nq].copy(), self.frame_names, poses[:, :3],
                                       poses[:, 3:12].reshape(fm.n_frames, 3, 3), jacobians,
                                       twists[:, :self._n_ext + 1])

    def _per_frame(self, q: FloatArray, data: Any) -> KinematicState:
        """``state`` through Pinocchio's per-frame calls on the robot's model (a model with
        mimic joints)."""
        model = self.model
        pin.computeJointJacobians(model, data, q)
        lwa = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        # Only the task frames are placed (not all of the model's frames), and lists are
        # converted once: per-element numpy assignment costs more than the calls themselves.
        H = np.array([pin.updateFramePlacement(model, data, f).homogeneous
                      for f in self._frame_ids])
        jacobians = np.array([pin.getFrameJacobian(model, data, f, lwa) for f in self._frame_ids])
        cols = np.zeros((6, self._n_ext + 1))
        cols[:, :self._n_ext] = data.J
        return KinematicState(np.array(q, dtype=float), self.frame_names,
                              H[:, :3, 3].copy(), H[:, :3, :3].copy(), jacobians, cols)

    def states(self, Q: FloatArray, check: bool = True) -> list[KinematicState]:
        """``state`` at K configurations at once (the planner's knots), equal to it to 1e-12.

        The joint placements and twists of all knots come from one batched forward kinematics
        (robot/batched.py); a frame's pose is its joint's times its placement, its
        LOCAL_WORLD_ALIGNED Jacobian the joint twist columns on its chain with the linear rows
        moved to the frame origin (v_p = v_0 + w x p). Pinocchio's per-frame calls and
        conversions are what a single ``state`` pays for.

        Args:
            Q: configurations (K, nq), radians; validated (finite, in limits) unless check=False.

        Returns:
            K KinematicState (their arrays are views into shared batch arrays: read, do not
            write).
        """
        Q = as_finite_array(Q, "states: Q", (None, self.robot.nq))
        robot = self.robot
        if check and (np.any(robot.lower - 1e-9 > Q) or np.any(robot.upper + 1e-9 < Q)):
            for k, q in enumerate(Q):  # the first bad knot, named by check_q's message
                robot.check_q(q, f"states: Q[{k}]")
        return list(self.batch(Q).states())

    def batch(self, Q: FloatArray) -> KnotBatch:
        """``states``' arrays for K configurations (K, nq), not checked: the frames of all knots
        stacked, and the joint placements they came from (which ProximityModel.compute_knots
        can take instead of computing them again)."""
        Q = np.asarray(Q, dtype=float)
        if self._batched is None:
            self._batched = BatchedKinematics(self.robot)
            self._frame_joint = np.array([self.model.frames[f].parentJoint
                                          for f in self._frame_ids], dtype=int)
            self._frame_placement = np.array([self.model.frames[f].placement.homogeneous
                                              for f in self._frame_ids])
            self._frame_columns = np.array([self.robot.joint_columns(j)
                                            for j in self._frame_joint], dtype=int)
        if kernels.compiled():
            return self._compiled_batch(Q)
        T = self._batched.placements(Q)
        H = T[:, self._frame_joint] @ self._frame_placement  # (K, F, 4, 4)
        cols = self._batched.twists(T)  # (K, 6, n_ext + 1)
        J = np.swapaxes(cols[:, :, self._frame_columns], 1, 2)  # (K, F, 6, nv)
        p = H[..., :3, 3]
        # v_p = v_0 + w x p, column by column.
        J[:, :, :3] += cross(J[:, :, 3:], p[..., :, None], axis=2)
        return KnotBatch(self.robot, self.frame_names, Q.copy(), p, H[..., :3, :3], J, cols, T)

    def _compiled_batch(self, Q: FloatArray) -> KnotBatch:
        """``batch`` through robot/_jit.py's knot_kinematics (one compiled pass)."""
        from uagrasp.robot import _jit  # numba's import, only when used

        bk = self._batched
        assert bk is not None  # built by batch()
        args = bk.compiled_arrays(self._frame_joint, self._frame_placement, self._frame_columns)
        K, nj, F = len(Q), bk.njoints, len(self._frame_joint)
        T = np.empty((K, nj, 4, 4))
        H = np.empty((K, F, 4, 4))
        cols = np.zeros((K, 6, bk.n_ext + 1))
        J = np.empty((K, F, 6, self.robot.nv))
        Q = np.ascontiguousarray(Q)
        _jit.knot_kinematics(Q, *args, T, H, cols, J)
        return KnotBatch(self.robot, self.frame_names, Q.copy(), H[..., :3, 3], H[..., :3, :3], J,
                         cols, T)


@dataclass(frozen=True)
class KnotBatch:
    """Kinematic states of K configurations as stacked arrays (``Kinematics.batch``).

    Attributes:
        robot: the robot they belong to.
        frame_names: the F task frames.
        q: (K, nq), radians.
        positions: task frame origins (K, F, 3), metres, world frame.
        rotations: (K, F, 3, 3).
        jacobians: LOCAL_WORLD_ALIGNED frame Jacobians (K, F, 6, nv).
        twists: WORLD joint twist columns (K, 6, nvExtended + 1) (KinematicState.dof_columns).
        placements: joint placements T_world_joint (K, njoints, 4, 4) of BatchedKinematics.
    """

    robot: Robot
    frame_names: tuple[str, ...]
    q: FloatArray
    positions: FloatArray
    rotations: FloatArray
    jacobians: FloatArray
    twists: FloatArray
    placements: FloatArray

    def states(self) -> tuple[KinematicState, ...]:
        """One KinematicState per knot, views into the batch's arrays (read, do not write)."""
        return tuple(KinematicState._trusted(self.q[k], self.frame_names, self.positions[k],
                                             self.rotations[k], self.jacobians[k],
                                             self.twists[k]) for k in range(len(self.q)))


# [[I, -[p]x], [0, I]] (6 x 6, flattened) as a linear map of [1, p]: rows 0-2 of -[p]x are
# (0, p_z, -p_y), (-p_z, 0, p_x), (p_y, -p_x, 0).
_shift = np.zeros((4, 6, 6))
_shift[0] = np.eye(6)
_shift[3, 0, 4], _shift[2, 0, 5] = 1.0, -1.0
_shift[3, 1, 3], _shift[1, 1, 5] = -1.0, 1.0
_shift[2, 2, 3], _shift[1, 2, 4] = 1.0, -1.0
_SHIFT = _shift.reshape(4, 36)


class _FrameModel:
    """The robot's Pinocchio model with one fixed joint at every task frame, for ``state``.

    Each task frame f becomes a joint on its parent joint at the frame's placement, prismatic
    with a zero axis: its configuration (always 0) moves nothing, so its placement is the
    frame's pose and its twist column in data.J is zero. One more such joint on the universe
    at the identity makes the static regressor hold exact ones. The extra joints come after
    every joint of the robot, whose coordinates keep their indices: the first nvExtended columns
    of data.J are the robot's, the next one is zero.

    Frame poses: ``pin.computeStaticRegressor`` returns every joint's [translation, rotation]
    divided by the total mass of joints 1.., all frames in one call; the model's inertias are
    replaced by a total mass of exactly 1 (kinematics do not read them), which leaves the poses
    bit for bit.

    Attributes:
        model: the frame model.
        n_frames: F.
        q_pad: zeros, the extra joints' configuration.
        nq: the robot's.
        pose_index: (F, 16) flat indices into the static regressor (3, 4 (njoints - 1)), whose
            columns 4 (j - 1) + (0 | 1..3) hold joint j's translation | rotation: per frame
            p_f (3), R_f row by row (9), then [1, p_f] (4).
        jacobian_index: (F, 6, nv) flat indices into the (6F, width) products of the frames'
            6 x 6 blocks with the twists: row 6 f + r, the columns of f's chain (the zero
            column where a coordinate does not move f).
    """

    @classmethod
    def build(cls, robot: Robot, frame_ids: Sequence[int]) -> _FrameModel | None:
        """The frame model, or None for a model with mimic joints (which
        computeStaticRegressor rejects)."""
        model = robot.model
        if any(model.joints[j].shortname() == "JointModelMimic" for j in range(1, model.njoints)):
            return None
        return cls(robot, frame_ids)

    def __init__(self, robot: Robot, frame_ids: Sequence[int]) -> None:
        base = robot.model
        self.model = model = pin.Model(base)
        fixed = pin.JointModelPrismaticUnaligned(np.zeros(3))
        joints = [int(model.addJoint(int(base.frames[f].parentJoint), fixed,
                                     base.frames[f].placement, f"__uagrasp_frame_{k}"))
                  for k, f in enumerate(frame_ids)]
        one = int(model.addJoint(0, fixed, pin.SE3.Identity(), "__uagrasp_identity"))
        self.n_frames = F = len(joints)
        self.q_pad = np.zeros(model.nq - base.nq)
        self.nq = robot.nq
        for j in range(model.njoints):
            model.inertias[j] = pin.Inertia.Zero()
        model.inertias[1] = pin.Inertia(1.0, np.zeros(3), np.eye(3))
        width = 4 * (model.njoints - 1)
        first = 4 * (np.array(joints, dtype=np.intp) - 1)[:, None]  # (F, 1)
        position = first + np.arange(3) * width  # p_f[a]: row a, column 4 (j - 1)
        rotation = (first[:, :, None] + np.arange(3)[:, None] * width
                    + np.arange(1, 4)).reshape(F, 9)  # R_f[a, b]: row a, column 4 (j - 1) + 1 + b
        ones = np.full((F, 1), 4 * (one - 1) + 1)  # row 0 of the identity's rotation: 1
        self.pose_index = np.concatenate([position, rotation, ones, position], axis=1)
        chains = np.array([robot.joint_columns(int(base.frames[f].parentJoint))
                           for f in frame_ids], dtype=np.intp).reshape(F, robot.nv)
        rows = (np.arange(6 * F, dtype=np.intp) * model.nv).reshape(F, 6)
        self.jacobian_index = rows[:, :, None] + chains[:, None, :]
