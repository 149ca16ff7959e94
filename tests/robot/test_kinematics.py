"""KinematicState: frame and point Jacobians against central differences in the tangent space."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from robot_helpers import body_transforms, reference_state

from uagrasp.robot import Kinematics, Robot
from uagrasp.robots import load_robot

H = 1e-6  # finite-difference step, rad
SEEDS = [21, 22, 23, 24]


def _step(robot: Robot, q: np.ndarray, k: int, h: float) -> np.ndarray:
    e = np.zeros(robot.nv)
    e[k] = h
    return pin.integrate(robot.model, q, e)


def _fd_frame_jacobians(kin: Kinematics, q: np.ndarray) -> np.ndarray:
    """Central differences (F, 6, nv) of every task frame's LOCAL_WORLD_ALIGNED Jacobian."""
    robot = kin.robot
    F = len(kin.frame_names)
    J_fd = np.zeros((F, 6, robot.nv))
    for k in range(robot.nv):
        sp = kin.state(_step(robot, q, k, H), check=False)
        sm = kin.state(_step(robot, q, k, -H), check=False)
        J_fd[:, :3, k] = (sp.positions - sm.positions) / (2 * H)
        for f in range(F):
            # World-frame angular velocity: R(+h) R(-h)^T = exp([w] 2h).
            J_fd[f, 3:, k] = pin.log3(sp.rotations[f] @ sm.rotations[f].T) / (2 * H)
    return J_fd


@pytest.mark.parametrize("seed", SEEDS)
def test_frame_jacobians_match_central_differences(robot: Robot, kin: Kinematics,
                                                   seed: int) -> None:
    rng = np.random.default_rng(seed)
    q = robot.random_q(rng, margin=0.02)
    s = kin.state(q)
    assert s.frame_names == robot.hand.task_frames
    J_fd = _fd_frame_jacobians(kin, q)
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


# --- every preset: state() against Pinocchio's own per-frame calls -------------------------

@pytest.fixture(scope="module", params=["schunk_sdh", "panda", "panda_allegro"])
def preset(request: pytest.FixtureRequest) -> Kinematics:
    robot = load_robot(request.param)
    # Extra frames too: the universe frame and the model's last frame.
    return Kinematics(robot, frames=[robot.model.frames[0].name, robot.model.frames[-1].name])


def _pinocchio_frames(robot: Robot, frame_ids: list[int], q: np.ndarray
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Positions, rotations, LOCAL_WORLD_ALIGNED Jacobians and data.J, one Pinocchio call per
    frame, on a fresh data of the robot's own model."""
    model = robot.model
    data = model.createData()
    pin.computeJointJacobians(model, data, q)
    H = [pin.updateFramePlacement(model, data, f).homogeneous for f in frame_ids]
    J = [pin.getFrameJacobian(model, data, f, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
         for f in frame_ids]
    H = np.array(H)
    return H[:, :3, 3], H[:, :3, :3], np.array(J), np.array(data.J)


def test_state_equals_pinocchio_per_frame_calls(preset: Kinematics) -> None:
    robot = preset.robot
    ids = [robot.model.getFrameId(name) for name in preset.frame_names]
    rng = np.random.default_rng(27)
    for k in range(25):
        q = robot.random_q(rng) if k else robot.home
        s = preset.state(q, check=False)
        p, R, J, cols = _pinocchio_frames(robot, ids, q)
        np.testing.assert_allclose(s.q, q, rtol=0, atol=0)
        np.testing.assert_allclose(s.positions, p, rtol=0, atol=1e-12)
        np.testing.assert_allclose(s.rotations, R, rtol=0, atol=1e-12)
        np.testing.assert_allclose(s.jacobians, J, rtol=0, atol=1e-12)
        assert s.dof_columns.shape == (6, robot.model.nvExtended + 1)
        np.testing.assert_allclose(s.dof_columns[:, :-1], cols, rtol=0, atol=1e-12)
        assert np.all(s.dof_columns[:, -1] == 0.0)
        assert s.positions.shape == (len(ids), 3) and s.jacobians.shape == (len(ids), 6, robot.nv)
        ref = reference_state(preset, q)  # the benchmark's reference is the same
        for field in ("positions", "rotations", "jacobians", "dof_columns"):
            np.testing.assert_allclose(getattr(s, field), getattr(ref, field), rtol=0,
                                       atol=1e-12, err_msg=field)


def test_state_jacobians_match_central_differences_on_every_preset(preset: Kinematics) -> None:
    robot = preset.robot
    rng = np.random.default_rng(28)
    q = robot.random_q(rng, margin=0.05)
    s = preset.state(q)
    J_fd = _fd_frame_jacobians(preset, q)
    assert np.abs(J_fd).max() > 0.1  # not vacuous
    np.testing.assert_allclose(s.jacobians, J_fd, rtol=0, atol=1e-7 * max(1.0, np.abs(J_fd).max()))


def test_state_is_a_snapshot_on_every_preset(preset: Kinematics) -> None:
    """The frame model's buffers are reused by the next call; no state may share them."""
    robot = preset.robot
    rng = np.random.default_rng(29)
    q1 = robot.random_q(rng)
    s1 = preset.state(q1)
    fields = ("q", "positions", "rotations", "jacobians", "dof_columns")
    copies = [getattr(s1, f).copy() for f in fields]
    q1_input = q1.copy()
    preset.state(robot.random_q(rng))
    q1[:] = 0.0
    for field, before in zip(fields, copies):
        assert np.array_equal(getattr(s1, field), before), field
    assert np.array_equal(s1.q, q1_input)
    # The robot's own model is untouched by the frame model (its joints, its masses).
    fresh = load_robot(robot.name).model
    assert robot.model.njoints == fresh.njoints and robot.model.nq == fresh.nq
    assert [i.mass for i in robot.model.inertias] == [i.mass for i in fresh.inertias]
