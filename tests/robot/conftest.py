"""Fixtures for the robot tests (helpers live in robot_helpers.py, a unique module name)."""

from __future__ import annotations

import pytest

from uagrasp.robot import Kinematics, Robot


@pytest.fixture(scope="session")
def robot() -> Robot:
    return Robot()


@pytest.fixture(scope="session")
def kin(robot: Robot) -> Kinematics:
    return Kinematics(robot)

