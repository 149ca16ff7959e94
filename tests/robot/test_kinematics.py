"""KinematicState: frame and point Jacobians against central differences in the tangent space."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from robot_helpers import body_transforms

from uagrasp.robot import Kinematics, Robot

H = 1e-6  # finite-difference step, rad
SEEDS = [21, 22, 23, 24]


def _step(robot: Robot, q: np.ndarray, k: int, h: float) -> np.ndarray:
    e = np.zeros(robot.nv)
    e[k] = h
    return pin.integrate(robot.model, q, e)


@pytest.mark.parametrize("seed", SEEDS)
def test_frame_jacobians_match_central_differences(robot: Robot, kin: Kinematics,
                                                   seed: int) -> None:
    rng = np.random.default_rng(seed)
    q = robot.random_q(rng, margin=0.02)
    s = kin.state(q)
    assert s.frame_names == robot.hand.task_frames
    F = len(s.frame_names)
    J_fd = np.zeros((F, 6, robot.nv))
    for k in range(robot.nv):
        sp = kin.state(_step(robot, q, k, H), check=False)
        sm = kin.state(_step(robot, q, k, -H), check=False)
        J_fd[:, :3, k] = (sp.positions - sm.positions) / (2 * H)
        for f in range(F):
            # World-frame angular velocity: R(+h) R(-h)^T = exp([w] 2h).
            J_fd[f, 3:, k] = pin.log3(sp.rotations[f] @ sm.rotations[f].T) / (2 * H)
    scale = max(1.0, np.abs(J_fd).max())
    for f, name in enumerate(s.frame_names):
        assert np.allclose(s.jacobians[f, :3], J_fd[f, :3], atol=1e-7 * scale), f"{name} linear"
        assert np.allclose(s.jacobians[f, 3:], J_fd[f, 3:], atol=1e-7 * scale), f"{name} angular"
    # The mimic knuckle moves finger 2: its column is not zero for f2 frames, zero for the thumb.
    k = robot.joint_dof("sdh_f1_knuckle")
    assert np.linalg.norm(s.jacobians[s.index("f2_tip"), :, k]) > 0.01
    assert np.linalg.norm(s.jacobians[s.index("thumb_tip"), :, k]) == 0.0


@pytest.mark.parametrize("seed", SEEDS)
def test_point_jacobians_match_central_differences(robot: Robot, kin: Kinematics,
                                                   seed: int) -> None:
    rng = np.random.default_rng(seed)
    q = robot.random_q(rng, margin=0.02)
    # Three random points rigidly attached to each body (its geometry frame), incl. base.
    bodies = np.repeat(np.arange(len(robot.bodies)), 3)
    local = rng.uniform(-0.1, 0.1, (len(bodies), 3))

    def points(qq: np.ndarray) -> np.ndarray:
        Ts = body_transforms(robot, qq)
        return np.array([Ts[b][:3, :3] @ p + Ts[b][:3, 3] for b, p in zip(bodies, local)])

    J = kin.state(q).point_jacobians(robot, bodies, points(q))
    assert J.shape == (len(bodies), 3, robot.nv)
    J_fd = np.zeros_like(J)
    for k in range(robot.nv):
        J_fd[:, :, k] = (points(_step(robot, q, k, H)) - points(_step(robot, q, k, -H))) / (2 * H)
    assert np.abs(J_fd).max() > 0.1  # not vacuous
    assert np.allclose(J, J_fd, atol=1e-7)


def test_state_is_a_snapshot(robot: Robot, kin: Kinematics) -> None:
    """A later state() call must not change an earlier state's arrays (shared Pinocchio data)."""
    rng = np.random.default_rng(25)
    q1, q2 = robot.random_q(rng), robot.random_q(rng)
    s1 = kin.state(q1)
    copies = [a.copy() for a in (s1.q, s1.positions, s1.rotations, s1.jacobians, s1.dof_columns)]
    q1_input = q1.copy()
    kin.state(q2)
    for before, after in zip(copies, (s1.q, s1.positions, s1.rotations, s1.jacobians,
                                      s1.dof_columns)):
        assert np.array_equal(before, after)
    q1[:] = 0.0  # mutating the caller's array must not change the state either
    assert np.array_equal(s1.q, q1_input)
    fresh = Kinematics(robot).state(q1_input)
    assert np.array_equal(fresh.jacobians, s1.jacobians)


def test_frames_are_rigid_transforms(robot: Robot, kin: Kinematics) -> None:
    rng = np.random.default_rng(26)
    s = kin.state(robot.random_q(rng))
    for R in s.rotations:
        assert np.allclose(R @ R.T, np.eye(3), atol=1e-12)
        assert np.linalg.det(R) == pytest.approx(1.0)
