"""Kinematic state at one configuration: computed once, read by every task variable."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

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
        self.data = robot.model.createData()
        extra = tuple(f for f in dict.fromkeys(frames) if f not in robot.task_frames)
        self.frame_names: tuple[str, ...] = (*robot.task_frames, *extra)
        self._frame_ids = [*robot.task_frame_ids, *(robot.frame_id(f) for f in extra)]
        self._n_ext = int(robot.model.nvExtended)
        self._batched = None  # robot/batched.py's BatchedKinematics, built at the first states()

    def state(self, q: FloatArray, check: bool = True) -> KinematicState:
        """Forward kinematics, task frame placements and Jacobians, coordinate twists.

        Args:
            q: configuration (nq,), radians; validated (finite, in limits) unless check=False.
        """
        if check:
            q = self.robot.check_q(q)
        model, data = self.model, self.data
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
                              H[:, :3, 3].copy(), H[:, :3, :3].copy(), jacobians,
                              cols)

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
        if self._batched is None:
            self._batched = BatchedKinematics(self.robot)
            self._frame_joint = np.array([self.model.frames[f].parentJoint
                                          for f in self._frame_ids], dtype=int)
            self._frame_placement = np.array([self.model.frames[f].placement.homogeneous
                                              for f in self._frame_ids])
            self._frame_columns = np.array([self.robot.joint_columns(j)
                                            for j in self._frame_joint], dtype=int)
        T = self._batched.placements(Q)
        H = T[:, self._frame_joint] @ self._frame_placement  # (K, F, 4, 4)
        cols = self._batched.twists(T)  # (K, 6, n_ext + 1)
        J = np.swapaxes(cols[:, :, self._frame_columns], 1, 2)  # (K, F, 6, nv)
        p = H[..., :3, 3]
        # v_p = v_0 + w x p, column by column.
        J[:, :, :3] += cross(J[:, :, 3:], p[..., :, None], axis=2)
        Qc = Q.copy()
        return [KinematicState(Qc[k], self.frame_names, p[k], H[k, :, :3, :3], J[k], cols[k])
                for k in range(len(Q))]
