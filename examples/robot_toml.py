"""A robot of your own
===================

A TOML file naming a URDF, its hand frames and its workspace.

The file below is the Franka Panda with its gripper, from example-robot-data: the fingertip
frames are added where the URDF has none, the fingers close to 0, and the workspace sets the
scene's defaults (table height, object region). The format is in docs/robots.md; any command
takes the file as ``--robot my_panda.toml``. Here it is loaded, checked, and run for a grasp
or two of the explore controller.

    python examples/robot_toml.py [--quick] [--out DIR]
"""

from __future__ import annotations

import argparse
from pathlib import Path

from uagrasp.experiments.loop import Episode, run_episode
from uagrasp.experiments.scenes import sample_scene
from uagrasp.experiments.settings import Settings, build_settings, load_settings
from uagrasp.experiments.worker import home_robot
from uagrasp.robot import Robot
from uagrasp.robots import get_preset, load_robot

ROBOT_TOML = """\
name = "my_panda"
urdf = "example-robot-data:panda_description/urdf/panda.urdf"
mimic = false                      # the two fingers move independently

[base]                             # world pose of the URDF root
xyz = [0.0, -0.15, 0.69]
rpy = [0.0, 0.0, -1.5707963267948966]

[hand]                             # frame and joint names of the hand
fingertips = ["left_tip", "right_tip"]
proximal_pads = []
palm_center = "panda_hand_tcp"
wrist = "panda_hand"
finger_joints = [["panda_finger_joint1"], ["panda_finger_joint2"]]
knuckle_joints = []
close_targets = [[0.0], [0.0]]     # close() drives each finger joint to 0

[[frames]]                         # operational frames added where the URDF has none
name = "left_tip"
parent = "panda_leftfinger"
xyz = [0.0, 0.0, 0.045]
rpy = [1.5707963267948966, 0.0, 0.0]

[[frames]]
name = "right_tip"
parent = "panda_rightfinger"
xyz = [0.0, 0.0, 0.045]
rpy = [-1.5707963267948966, 0.0, 0.0]

[home]                             # joint = position (radians, metres); others 0
panda_joint2 = -0.785398
panda_joint4 = -2.35619
panda_joint6 = 1.5707
panda_joint7 = 0.785398
panda_finger_joint1 = 0.04
panda_finger_joint2 = 0.04

[workspace]                        # the scene's defaults for this robot
table_top = 0.69
x_range = [-0.1, 0.1]
y_range = [-0.72, -0.6]
"""


def main(quick: bool = False, out: Path = Path("examples-output/robot_toml")) -> tuple[
        Robot, Episode]:
    """Write the robot file into ``out``, load it, and run 1 (quick) or 3 grasps on it."""
    out.mkdir(parents=True, exist_ok=True)
    path = out / "my_panda.toml"
    path.write_text(ROBOT_TOML, encoding="utf-8")
    robot = load_robot(str(path))
    print(f"{path}: nq = {robot.nq}, {len(robot.bodies)} collision bodies, "
          f"fingertips {robot.hand.fingertips}")

    # As `uagrasp run --robot my_panda.toml`: the robot's workspace is the scene's default.
    preset, _ = get_preset(str(path))
    base = build_settings({"robot": {"preset": str(path)}, "scene": preset.scene}, Settings())
    settings = load_settings(None, [f"loop.grasps={1 if quick else 3}"], base)
    scene = sample_scene(settings.scene, 0, robot=home_robot(str(path), settings.loop.home))
    episode = run_episode(settings, scene, "explore", robot=robot)
    print("contacts per grasp:", [r.n_contacts for r in episode.records])
    return robot, episode


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.partition("\n")[0])
    parser.add_argument("--quick", action="store_true", help="one grasp (the tests)")
    parser.add_argument("--out", type=Path, default=Path("examples-output/robot_toml"))
    args = parser.parse_args()
    main(args.quick, args.out)
