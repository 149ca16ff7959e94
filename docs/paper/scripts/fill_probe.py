"""What would better-placed touches give? The fill probe on an experiment's final beliefs.

    python docs/paper/scripts/fill_probe.py RESULTS_DIR [--controller explore] [--k 5 10]
        [--objects big,long] [--workers 2]

For every finished run of the controller on the objects named (runs/<sample>_<controller>.json,
which holds the final belief's observations), rebuild its final GPISP from the experiment's
config.toml and add K exact touches (point and outward normal) drawn on the true object's side
walls: on their lower half, or anywhere on them at least 3 cm above the table. Also spread the
run's own number of observations uniformly over the exposed surface (the sides and the top).
Prints one Markdown row per object: mean eps of the loop's belief and of each probe.

It reads the truth: a diagnosis (issue 23, docs/paper/diagnosis.md), never a controller.
"""

from __future__ import annotations

import argparse
import json
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

WALL_NZ = 0.5  # |n_z| below this: a side wall
TABLE_MARGIN = 0.03  # m: the second probe's walls start this far above the table


def _eps(settings, scene, points, normals) -> float:
    from uagrasp.experiments.loop import make_belief
    from uagrasp.gpisp.metrics import evaluate

    gp = make_belief(settings)
    gp.add(np.asarray(points), np.asarray(normals))
    lower, upper = scene.metric_box(settings.metrics.padding)
    spacing = float(np.max(upper - lower)) / settings.metrics.resolution
    m = evaluate(gp, scene.true_object.mesh(), lower=lower, upper=upper, spacing=spacing,
                 n_samples=settings.metrics.surface_samples, rng=np.random.default_rng(0))
    return float(m.approximation_error)


def probe(job: tuple[str, str, tuple[int, ...]]) -> tuple[str, dict[str, float]]:
    """(object, {column: eps}) of one run record (its path), the experiment's directory and
    the touch counts K."""
    from uagrasp.experiments.scenes import sample_scene
    from uagrasp.experiments.settings import load_settings
    from uagrasp.experiments.worker import home_robot

    run_path, directory, ks = job
    run = json.loads(Path(run_path).read_text())
    settings = load_settings(Path(directory) / "config.toml")
    scene = sample_scene(settings.scene, run["sample"], run["seed"],
                         robot=home_robot(settings.robot.preset, settings.loop.home),
                         clearance=settings.loop.contact_tolerance)
    P, N = np.asarray(run["final_points"]), np.asarray(run["final_normals"])
    rng = np.random.default_rng([run["seed"], run["sample"], 0xF111])
    pts, nrm = scene.true_object.sample_surface(4000, rng)
    bottom, top = scene.true_object.bounds()[:, 2]
    walls = np.abs(nrm[:, 2]) < WALL_NZ
    rise = pts[:, 2] - bottom
    pools = {"lower half of the walls": np.flatnonzero(walls & (rise < 0.5 * (top - bottom))
                                                       & (rise > 0.002)),
             "walls >= 3 cm up": np.flatnonzero(walls & (rise >= TABLE_MARGIN))}
    row = {"the loop": float(run["records"][-1]["eps"])}
    for k in ks:
        for name, pool in pools.items():
            i = rng.choice(pool, min(k, len(pool)), replace=False)
            row[f"+{k} on the {name}"] = _eps(settings, scene, np.vstack([P, pts[i]]),
                                              np.vstack([N, nrm[i]]))
    exposed = np.flatnonzero(nrm[:, 2] > -WALL_NZ)
    j = rng.choice(exposed, min(len(P), len(exposed)), replace=False)
    row["the loop's count, spread uniformly"] = _eps(settings, scene, pts[j], nrm[j])
    return run["object"], row


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("directory", type=Path)
    ap.add_argument("--controller", default="explore")
    ap.add_argument("--objects", type=lambda t: t.split(","), default=["big", "long"])
    ap.add_argument("--k", type=int, nargs="+", default=[5, 10])
    ap.add_argument("--workers", type=int, default=2)
    a = ap.parse_args()
    jobs = []
    for path in sorted((a.directory / "runs").glob(f"*_{a.controller}.json")):
        run = json.loads(path.read_text())
        if run.get("object") in a.objects and "final_points" in run:
            jobs.append((str(path), str(a.directory), tuple(a.k)))
    if not jobs:
        raise SystemExit(f"no finished {a.controller} runs on {a.objects} with final beliefs "
                         f"in {a.directory / 'runs'}")
    with ProcessPoolExecutor(a.workers) as ex:
        res = list(ex.map(probe, jobs))
    cols = list(res[0][1])
    print("| object | runs | " + " | ".join(cols) + " |")
    print("|---|---|" + "---|" * len(cols))
    for obj in sorted({o for o, _ in res}):
        rows = [r for o, r in res if o == obj]
        print(f"| {obj} | {len(rows)} | "
              + " | ".join(f"{np.mean([r[c] for r in rows]):.2f}" for c in cols) + " |")


if __name__ == "__main__":
    main()
