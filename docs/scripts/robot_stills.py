"""The robots' stills of README.md and the site (docs/robots/still_NAME.png), drawn by the code.

    python docs/scripts/robot_stills.py [--sample 4] [--grasp 3] [--out docs/robots]

Each built-in robot preset runs the explore controller on one sample with its own workspace
(as ``uagrasp run --robot NAME``), and ``recording.robot_picture`` draws the robot with its own
meshes at the contact of one grasp (matplotlib's Agg canvas, no browser).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from uagrasp.experiments.loop import run_episode
from uagrasp.experiments.recording import robot_picture
from uagrasp.experiments.scenes import sample_scene
from uagrasp.experiments.settings import Settings, build_settings, load_settings
from uagrasp.experiments.worker import home_robot
from uagrasp.robots import get_preset, load_robot

ROBOTS = ("schunk_sdh", "panda", "panda_allegro")


def still(name: str, sample: int, grasp: int, out: Path) -> Path:
    """Run ``grasp`` grasps of explore on ``sample`` with robot preset ``name``; draw the last."""
    preset, _ = get_preset(name)
    base = build_settings({"robot": {"preset": name}, "scene": preset.scene}, Settings())
    settings = load_settings(None, [f"loop.grasps={grasp}"], base)
    robot = load_robot(name)
    scene = sample_scene(settings.scene, sample, robot=home_robot(name, settings.loop.home),
                         clearance=settings.loop.contact_tolerance)
    episode = run_episode(settings, scene, "explore", robot=robot, keep_traces=True)
    return robot_picture(episode, robot, out / f"still_{name}.png", grasp=grasp)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.partition("\n")[0])
    ap.add_argument("--sample", type=int, default=4)
    ap.add_argument("--grasp", type=int, default=3)
    ap.add_argument("--out", type=Path, default=Path("docs/robots"))
    args = ap.parse_args()
    for name in ROBOTS:
        print(still(name, args.sample, args.grasp, args.out))


if __name__ == "__main__":
    main()
