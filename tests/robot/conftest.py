"""Fixtures for the robot tests (helpers live in robot_helpers.py, a unique module name)."""

from __future__ import annotations

import pytest

from uagrasp.robot import Kinematics, Robot
from uagrasp.robot.presets import load_robot


@pytest.fixture(scope="session")
def robot() -> Robot:
    return Robot()


@pytest.fixture(scope="session")
def kin(robot: Robot) -> Kinematics:
    return Kinematics(robot)



@pytest.fixture(scope="session")
def panda() -> Robot:
    """The Panda preset (read-only: shared by every robot test)."""
    return load_robot("panda")


@pytest.fixture(scope="session")
def allegro() -> Robot:
    """The Panda with the Allegro hand (read-only: shared by every robot test)."""
    return load_robot("panda_allegro")
