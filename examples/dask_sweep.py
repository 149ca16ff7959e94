"""A small paired sweep on Dask
============================

A small paired sweep on a Dask cluster (or a local process pool), and its report.

``run_sweep`` runs every controller on every sample's scene (paired), writes one record per
run and rebuilds results.csv as each finishes; rerunning the same call resumes. It runs on a
local process pool (``workers=N``) or on Dask (``scheduler="tcp://host:8786"``; ``"local"``
starts a local cluster; ``pip install "uagrasp[dask]"``). ``make_report`` draws Fig. 4 and
writes the paired tests and summary.md from results.csv alone.

    python examples/dask_sweep.py [--quick] [--pool] [--out DIR]
"""

from __future__ import annotations

import argparse
from pathlib import Path

from uagrasp.experiments.report import make_report
from uagrasp.experiments.runner import SweepResult, run_sweep
from uagrasp.experiments.settings import load_settings


def main(quick: bool = False, out: Path = Path("examples-output/dask_sweep"),
         pool: bool = False) -> SweepResult:
    """2 samples x naive, explore x 2 grasps (quick: 1 grasp), on a local Dask cluster of two
    workers (``pool``: a local process pool); returns what the sweep did."""
    settings = load_settings(None, [f"loop.grasps={1 if quick else 2}"])
    result = run_sweep(settings, out, samples=2, controllers=("naive", "explore"), workers=2,
                       scheduler=None if pool else "local", progress=False, overwrite=True)
    print(f"{result.finished} runs finished on {result.executor} in {result.elapsed:.1f} s; "
          f"results in {out / 'results.csv'}")
    make_report(out)
    print(f"report: {out / 'summary.md'}")
    return result


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.partition("\n")[0])
    parser.add_argument("--quick", action="store_true", help="one grasp per run (the tests)")
    parser.add_argument("--pool", action="store_true", help="a local process pool, not Dask")
    parser.add_argument("--out", type=Path, default=Path("examples-output/dask_sweep"))
    args = parser.parse_args()
    main(args.quick, args.out, args.pool)
