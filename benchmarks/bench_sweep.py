"""The paper run's wall time against another checkout, and the two kernel paths' results.

Three arms run the same paired sweep (``uagrasp experiment`` with its defaults: the paper
profile, naive, naive-bias and explore, up to 20 grasps): ``base`` (another checkout with its
own venv, e.g. 1ab0c3b before issue 24) and this checkout with ``UAGRASP_KERNELS`` = numpy
and compiled. The samples are added in chunks (the sweep is resumable), the arms alternating
chunk by chunk (the order flips every chunk), so that load from elsewhere on the machine
falls on all alike. Reports each arm's total wall seconds (process starts included) and the
ratios, and, from the numpy and compiled arms' results.csv, the paired eps difference
compiled - numpy at the last grasp per controller: mean, standard error, and whether it is
within one s.e. of zero (the loop's chaos amplifies the last bits, so whole sweeps agree
statistically, not digit for digit).

    .venv/bin/python benchmarks/bench_sweep.py --base /tmp/base [--samples 40 --chunk 10]

Writes benchmarks/out/bench_sweep.json and prints it. The sweeps' folders go to a temporary
directory (``--keep DIR`` keeps them).
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from statistics import mean, stdev
from typing import Any

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from bench_against import arm as arm_program

OUT = HERE / "out" / "bench_sweep.json"


def run_chunk(checkout: Path, kernels: str | None, out: Path, samples: int,
              args: argparse.Namespace) -> float:
    """Seconds of one ``uagrasp experiment`` call that extends ``out`` to ``samples``."""
    exe, env = arm_program(checkout, kernels, "uagrasp")
    cmd = [exe, "experiment", "--samples", str(samples), "--seed", str(args.seed),
           "--workers", str(args.workers), "--out", str(out), "--no-report", "--no-progress"]
    t0 = time.perf_counter()
    subprocess.run(cmd, cwd=checkout, env=env, check=True, capture_output=True, text=True)
    return time.perf_counter() - t0


def last_eps(results: Path) -> dict[tuple[str, int], float]:
    """eps at each run's last grasp, by (controller, sample)."""
    last: dict[tuple[str, int], tuple[int, float]] = {}
    with results.open() as f:
        for row in csv.DictReader(f):
            key, g = (row["controller"], int(row["sample"])), int(row["grasp"])
            if key not in last or g > last[key][0]:
                last[key] = (g, float(row["eps"]))
    return {k: v[1] for k, v in last.items()}


def paired_difference(a: dict[tuple[str, int], float], b: dict[tuple[str, int], float]
                      ) -> dict[str, Any]:
    """Per controller: mean and s.e. of a - b over the samples both have."""
    out: dict[str, Any] = {}
    for controller in sorted({c for c, _ in a}):
        d = [a[k] - b[k] for k in a if k[0] == controller and k in b]
        se = stdev(d) / math.sqrt(len(d)) if len(d) > 1 else float("nan")
        out[controller] = {"n": len(d), "mean": mean(d), "se": se,
                           "within_1_se": abs(mean(d)) <= se,
                           "identical_runs": sum(x == 0.0 for x in d)}
    return out


def main(argv: list[str] | None = None) -> dict[str, Any]:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--base", type=Path, required=True, help="the other checkout")
    parser.add_argument("--base-rev", default="", help="the base's commit (for the report)")
    parser.add_argument("--samples", type=int, default=40)
    parser.add_argument("--chunk", type=int, default=10)
    parser.add_argument("--seed", type=int, default=7)
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--keep", type=Path, default=None, help="keep the sweeps here")
    parser.add_argument("--out", type=Path, default=OUT)
    args = parser.parse_args(argv)
    arms: dict[str, tuple[Path, str | None]] = {"base": (args.base.resolve(), None),
                                                "numpy": (HERE.parent, "numpy"),
                                                "compiled": (HERE.parent, "compiled")}
    work = args.keep or Path(tempfile.mkdtemp(prefix="bench_sweep_"))
    seconds = {arm: 0.0 for arm in arms}
    chunks = list(range(args.chunk, args.samples + 1, args.chunk))
    if not chunks or chunks[-1] != args.samples:
        chunks.append(args.samples)
    for i, n in enumerate(chunks):
        for arm in (list(arms) if i % 2 == 0 else list(arms)[::-1]):
            seconds[arm] += run_chunk(*arms[arm], work / arm, n, args)
            print(f"[bench_sweep] {arm}: {n} samples, {seconds[arm]:.0f} s", file=sys.stderr)
    eps = {arm: last_eps(work / arm / "results.csv") for arm in arms}
    report = {"benchmark": "bench_sweep", "base": args.base_rev or str(args.base),
              "samples": args.samples, "chunk": args.chunk, "seed": args.seed,
              "workers": args.workers, "wall_s": seconds,
              "ratio": {arm: seconds[arm] / seconds["base"] for arm in ("numpy", "compiled")},
              "compiled_over_numpy": seconds["compiled"] / seconds["numpy"],
              "eps_last_grasp_compiled_minus_numpy": paired_difference(eps["compiled"],
                                                                       eps["numpy"]),
              "target": {"ratio": 0.4}, "load_average": list(os.getloadavg()),
              "sweeps": str(work) if args.keep else None}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(report, indent=2) + "\n")
    print(json.dumps(report, indent=2))
    return report


if __name__ == "__main__":
    sys.exit(0 if main() else 1)
