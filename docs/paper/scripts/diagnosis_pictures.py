"""Fig. 3 style pictures for docs/paper/diagnosis.md: one sample, before and after.

    python docs/paper/scripts/diagnosis_pictures.py [--sample 4] [--out docs/paper/diagnosis]

"before": the defaults of the earlier reproduction (the URDF's q = 0 home, fingertips aimed at
psi = 0); "after": the settings of the final paper run (docs/paper/config.toml). Each for the
fair baseline (naive-bias) and the aware controller (explore), on the same scene and draws.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from uagrasp.experiments.loop import run_episode
from uagrasp.experiments.recording import fig3_picture
from uagrasp.experiments.scenes import sample_scene
from uagrasp.experiments.settings import load_settings
from uagrasp.robot import Robot

BEFORE = ["loop.home=urdf", "planner.tips_target=0.0", "loop.candidates=0", "loop.check_plan=false"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--sample", type=int, default=4)
    ap.add_argument("--out", default="docs/paper/diagnosis")
    ap.add_argument("--config", default="docs/paper/config.toml")
    args = ap.parse_args()
    out = Path(args.out)
    robot = Robot()
    for label, overrides in (("before", BEFORE), ("after", [])):
        settings = load_settings(args.config, overrides)
        scene = sample_scene(settings.scene, args.sample, seed=0)
        for controller in ("naive-bias", "explore"):
            ep = run_episode(settings, scene, controller, seed=0, robot=robot, keep_traces=True)
            path = out / f"{label}_{controller}_sample{args.sample}.png"
            fig3_picture(ep, path, title=f"{label}: {controller}, sample {args.sample} "
                         f"({scene.object_name}), eps {ep.records[-1].eps:.2f} at grasp "
                         f"{len(ep.records)}")
            print(path)


if __name__ == "__main__":
    main()
