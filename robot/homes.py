"""A robot's home postures (loop.home): the postures every grasp starts from and returns to.

Each robot has "urdf" (every joint at 0, clipped into the limits) and DEFAULT_HOME ("top_down":
its preset's ``home``, unless the preset's ``homes`` names a posture so), and its preset's other
``homes`` (a robot file's ``[homes.NAME]`` tables of joint = position).
"""

from __future__ import annotations

import numpy as np

from uagrasp.errors import InputError
from uagrasp.robot.model import Robot, default_urdf_path
from uagrasp.robot.presets import SCHUNK_SDH, RobotPreset, _home_posture, reachable_self_pairs

DEFAULT_HOME = "top_down"
"""The name of a preset's default home posture (its ``home``), unless its ``homes`` name one so."""

URDF_HOME = "urdf"
"""Every robot's home of the URDF's q = 0, clipped into the limits."""


def preset_of(robot: Robot) -> RobotPreset | None:
    """The preset ``robot`` was built from; a Robot of the bundled URDF built directly
    (``Robot()``) is the schunk_sdh preset's robot (build_robot loads that preset exactly so)."""
    if robot.preset is not None:
        return robot.preset
    if robot.urdf_path.resolve() == default_urdf_path().resolve():
        return SCHUNK_SDH
    return None


def home_names(robot: Robot) -> list[str]:
    """The names loop.home may take for this robot."""
    preset = preset_of(robot)
    named = [n for n, _ in preset.homes] if preset is not None else []
    return list(dict.fromkeys([DEFAULT_HOME, URDF_HOME, *named]))


def home_posture(robot: Robot, name: str) -> np.ndarray:
    """The home posture (nq,) named ``name`` (loop.home) of this robot: one of its preset's
    ``homes``, "urdf" (q = 0 clipped into the limits) or DEFAULT_HOME (the preset's ``home``,
    ``Robot.home`` of a robot built without a preset). InputError naming the robot's homes."""
    preset = preset_of(robot)
    named = dict(preset.homes) if preset is not None else {}
    if name in named:
        assert preset is not None
        return _home_posture(preset, robot.model, named[name], f"homes.{name}")
    if name == URDF_HOME:
        return np.clip(np.zeros(robot.nq), robot.lower, robot.upper)
    if name == DEFAULT_HOME:
        return robot.home.copy()
    raise InputError(f"loop.home: robot {robot.name} has no home {name!r}; its homes: "
                     f"{home_names(robot)}")


def robot_at_home(robot: Robot, name: str) -> Robot:
    """The robot standing at its home ``name`` (see :func:`home_posture`): ``robot`` itself when
    it stands there, else the same model (its arm, its attached hand, its frames) with that home,
    its self pairs found at it."""
    q = home_posture(robot, name)
    if np.array_equal(q, robot.home):
        return robot
    new = Robot(robot.urdf_path, robot.hand, q, models=(robot.model, robot.geometry),
                visual=robot.visual, name=robot.name, task_frames=robot.task_frames,
                neighbour_gap=robot.neighbour_gap, adjacency=robot.adjacency)
    preset = robot.preset
    if preset is not None and preset.self_pair_reach is not None:
        new.self_pairs = reachable_self_pairs(new, preset.self_pair_reach,
                                              preset.self_pair_samples)
    new.preset = preset
    return new


__all__ = ["DEFAULT_HOME", "URDF_HOME", "home_names", "home_posture", "preset_of",
           "robot_at_home"]
