"""Recordings
==========

A run as one self-contained HTML file, its Fig. 3 picture and a robot still.

``run_episode(..., keep_traces=True)`` keeps what a recording needs (each grasp's motions,
contacts and the belief's observations after it), so a recording never runs anything again.
``record_episode`` writes the meshcat page (open it in a browser, offline; ``run.html#grasp=N``
starts at grasp N), ``fig3_picture`` the paper's Fig. 3 and ``robot_picture`` a still, both
PNGs drawn without a browser. With ``--viewer`` the run is also shown live on 127.0.0.1.

    python examples/recording.py [--quick] [--viewer] [--out DIR]
"""

from __future__ import annotations

import argparse
from pathlib import Path

from uagrasp.experiments.loop import run_episode
from uagrasp.experiments.recording import (
    LiveViewer,
    fig3_picture,
    record_episode,
    robot_picture,
)
from uagrasp.experiments.scenes import sample_scene
from uagrasp.experiments.settings import load_settings
from uagrasp.robot import Robot


def main(quick: bool = False, out: Path = Path("examples-output/recording"),
         viewer: bool = False) -> dict[str, Path]:
    """Run 2 (quick) or 6 grasps of explore on sample 4 and write the recording and the
    pictures into ``out``; returns their paths by kind."""
    settings = load_settings(None, [f"loop.grasps={2 if quick else 6}"])
    robot = Robot()
    scene = sample_scene(settings.scene, 4)
    live = LiveViewer(port=0).start() if viewer else None
    try:
        if live is not None:
            print(f"watch the run at {live.url}")
            live.show_scene(scene, robot)
        episode = run_episode(settings, scene, "explore", robot=robot, keep_traces=True)
        if live is not None:
            live.show_episode(episode, robot)
            input("press Enter to close the viewer")
    finally:
        if live is not None:
            live.close()
    out.mkdir(parents=True, exist_ok=True)
    paths = {
        "html": record_episode(episode, robot, out / "run.html", title="explore, sample 4"),
        "fig3": fig3_picture(episode, out / "fig3.png"),
        "still": robot_picture(episode, robot, out / "still.png"),
    }
    for kind, path in paths.items():
        print(f"{kind}: {path} ({path.stat().st_size / 1e3:.0f} kB)")
    return paths


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.partition("\n")[0])
    parser.add_argument("--quick", action="store_true", help="two grasps (the tests)")
    parser.add_argument("--viewer", action="store_true", help="show the run live too")
    parser.add_argument("--out", type=Path, default=Path("examples-output/recording"))
    args = parser.parse_args()
    main(args.quick, args.out, args.viewer)
