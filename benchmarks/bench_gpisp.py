"""Speed of the GPISP: fit, incremental add, queries and shape metrics, and what this core can do.

Writes benchmarks/out/bench_gpisp.json and prints it. One BLAS thread (the machine's cores are
shared); every figure is the median over repeats, in milliseconds. Run from the repository root:
    .venv/bin/python benchmarks/bench_gpisp.py [--quick] [--clock cpu]

"floors" (measured in the same run) are the bare BLAS/LAPACK calls an exact dense method cannot
avoid, at the benchmark's shapes, and the peak DGEMM rate: compare each target with them.
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"  # before numpy is imported

import argparse
import json
import platform
import sys
import time
from pathlib import Path

import numpy as np
import scipy
import trimesh

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from uagrasp import gpisp
from uagrasp.gpisp import _blas
from uagrasp.gpisp.metrics import approximation_error, chamfer, sample_surface, surface_variance

TARGETS_MS = {  # the targets (N = contacts, M = 1000 query points)
    "200": {"fit": 8.0, "add_10": 1.0, "mean_gradient_1000": 1.0, "full_query_1000": 20.0},
    "500": {"full_query_1000": 100.0},
}


CLOCK = {"wall": time.perf_counter, "cpu": time.process_time}
_clock = time.perf_counter


def median_ms(fn, repeats: int, setup=None) -> float:
    """Median of ``repeats`` timings of fn(setup()) in ms, on the clock chosen by --clock."""
    times = []
    for _ in range(repeats):
        arg = setup() if setup is not None else None
        t0 = _clock()
        fn(arg)
        times.append(_clock() - t0)
    return 1e3 * float(np.median(times))


def bench_contacts(N: int, pts_all, nrm_all, queries, rep: int, rep_slow: int) -> dict[str, float]:
    """Fit, add, and query timings for a belief of N contacts (1000 query points)."""
    pts, nrm = pts_all[:N], nrm_all[:N]
    extra_p, extra_n = pts_all[N : N + 10], nrm_all[N : N + 10]

    def fit(_):
        gp = gpisp.GPISP()
        gp.add(pts, nrm)
        return gp

    base = fit(None)
    base.query(queries[:10])  # warm-up
    return {
        "fit": median_ms(fit, rep_slow),
        # each repeat adds 10 contacts to a fresh copy of the N-contact model
        "add_10": median_ms(lambda gp: gp.add(extra_p, extra_n), rep, setup=base.copy),
        "refit_N_plus_10": median_ms(
            lambda _: gpisp.GPISP().add(pts_all[: N + 10], nrm_all[: N + 10]), rep_slow),
        "mean_gradient_1000": median_ms(lambda _: base.query_mean_gradient(queries), rep),
        "mean_1000": median_ms(lambda _: base.query_mean(queries), rep),
        "variance_1000": median_ms(lambda _: base.query_variance(queries), rep_slow),
        "full_query_1000": median_ms(lambda _: base.query(queries), rep_slow),
    }


def _spd(n: int, rng: np.random.Generator) -> np.ndarray:
    x = rng.standard_normal((n, n))
    return np.asfortranarray(x @ x.T / n + np.eye(n))


def floors(rep: int, rep_slow: int) -> dict[str, float]:
    """Bare products at the benchmark's shapes (ms) and the peak DGEMM rate (GFLOP/s).

    - trmm_pair_N{N}: the two triangular products of a full query, L^-1 k* then L^-T (.), of a
      4N x 4N lower triangle with 1000 right-hand sides (2 (4N)^2 1000 flops).
    - trmm_one_N{N}: one of them (what a variance-only query needs).
    - add_products_N200: the two products of an add of 10 contacts, 800 x 800 by 40 columns.
    - chol_inv_800 / potrf_trtri_800 / potrf_800: L^-1 of an 800 x 800 SPD matrix by
      _blas.chol_inv_lower (the model's recursion), by LAPACK potrf + trtri, and the Cholesky
      alone.
    - *_at_peak: the same flop counts at the peak DGEMM rate (the arithmetic floor).
    """
    from scipy.linalg import lapack

    rng = np.random.default_rng(1)
    out: dict[str, float] = {}
    a, b = rng.random((1000, 1000)), rng.random((1000, 1000))
    t = median_ms(lambda _: a @ b, rep)
    peak = 2e9 / (t * 1e-3) / 1e9  # GFLOP/s of a 1000^3 DGEMM
    out["peak_dgemm_gflops"] = peak

    def at_peak(flops: float) -> float:
        return flops / (peak * 1e9) * 1e3

    for N in (200, 500):
        n = 4 * N
        buf = np.zeros((n + 256, n + 256), order="F")  # like the model's buffer (lda > n)
        buf[:n, :n] = np.tril(rng.random((n, n))) + n * np.eye(n)
        R = buf[:n, :n]
        B = np.asfortranarray(rng.random((n, 1000)))
        out[f"trmm_pair_N{N}"] = median_ms(
            lambda _, R=R, B=B: (_blas.trmm_lower(R, B, False), _blas.trmm_lower(R, B, True)),
            rep_slow)
        out[f"trmm_one_N{N}"] = median_ms(lambda _, R=R, B=B: _blas.trmm_lower(R, B, False),
                                          rep_slow)
        out[f"trmm_pair_N{N}_at_peak"] = at_peak(2.0 * n * n * 1000)
        if N == 200:
            C = buf[:n, n : n + 40]
            C[...] = rng.random((n, 40))
            out["add_products_N200"] = median_ms(
                lambda _, R=R, C=C: (_blas.trmm_lower(R, C, False), _blas.trmm_lower(R, C, True)),
                rep)
            out["add_products_N200_at_peak"] = at_peak(2.0 * n * n * 40)
    G = _spd(800, rng)
    work = np.zeros((1056, 1056), order="F")

    def fresh(_=None):
        work[:800, :800] = G

    out["chol_inv_800"] = median_ms(lambda _: _blas.chol_inv_lower(work[:800, :800]), rep,
                                    setup=fresh)
    out["potrf_trtri_800"] = median_ms(
        lambda _: lapack.dtrtri(lapack.dpotrf(G, lower=1, clean=0)[0], lower=1), rep)
    out["potrf_800"] = median_ms(lambda _: lapack.dpotrf(G, lower=1, clean=0), rep)
    out["chol_inv_800_at_peak"] = at_peak(2.0 * 800**3 / 3.0)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--quick", action="store_true", help="fewer repeats (a smoke run)")
    ap.add_argument("--clock", choices=sorted(CLOCK), default="wall",
                    help="wall time (default) or this process's CPU time: on a shared, loaded "
                         "machine CPU time excludes the time spent waiting for a core")
    args = ap.parse_args()
    global _clock
    _clock = CLOCK[args.clock]
    rep = 3 if args.quick else 15
    rep_slow = 3 if args.quick else 7
    load_at_start = round(os.getloadavg()[0], 2)

    # The experiment's big object (16 x 14 x 12 cm box) on the table; contacts on its surface.
    truth = trimesh.creation.box((0.16, 0.14, 0.12))
    truth.apply_translation([0.05, -0.66, 0.76])
    rng = np.random.default_rng(0)
    pts_all, nrm_all = sample_surface(truth, 600, rng)
    queries = rng.uniform(truth.bounds[0] - 0.05, truth.bounds[1] + 0.05, size=(1000, 3))

    floor = {k: round(v, 3) for k, v in floors(rep, rep_slow).items()}
    print(f"floors: {floor}", file=sys.stderr, flush=True)
    results: dict[str, dict[str, float]] = {}
    for N in (50, 200, 500):
        row = bench_contacts(N, pts_all, nrm_all, queries, rep, rep_slow)
        results[str(N)] = {k: round(v, 3) for k, v in row.items()}
        print(f"N={N}: {results[str(N)]}", file=sys.stderr, flush=True)

    # Metrics on a 200-contact belief, as after a run of the experiment.
    gp = gpisp.GPISP()
    gp.add(pts_all[:200], nrm_all[:200])
    lo, hi = gpisp.metrics.default_box(gp, truth)
    spacing = float(np.max(hi - lo)) / 63.0
    res = tuple(int(np.ceil((hi[i] - lo[i]) / spacing)) + 1 for i in range(3))
    belief = gpisp.zero_level_mesh(gp, lo, hi, res)
    metrics = {
        "grid_nodes": int(np.prod(res)),
        "zero_level_mesh": median_ms(lambda _: gpisp.zero_level_mesh(gp, lo, hi, res), rep_slow),
        "approximation_error_booleans": median_ms(
            lambda _: approximation_error(belief, truth), rep_slow),
        "surface_variance_4000": median_ms(
            lambda _: surface_variance(gp, truth, 4000, 0), rep_slow),
        "chamfer_4000": median_ms(lambda _: chamfer(belief, truth, 4000, 0), rep_slow),
        "evaluate_all_default": median_ms(lambda _: gpisp.evaluate(gp, truth), rep_slow),
    }
    metrics = {k: round(v, 3) if isinstance(v, float) else v for k, v in metrics.items()}

    checks = {
        f"N={n} {name} <= {lim} ms": results[n][name] <= lim
        for n, lims in TARGETS_MS.items() for name, lim in lims.items()
    }
    out = {
        "units": "milliseconds, median over repeats; N = contacts, 1000 query points",
        "clock": args.clock,
        "load_average_1min_at_start": load_at_start,
        "machine": {
            "python": platform.python_version(),
            "numpy": np.__version__,
            "scipy": scipy.__version__,
            "cpu_count": os.cpu_count(),
            "blas_threads": os.environ["OPENBLAS_NUM_THREADS"],
            "copy_free_trmm": _blas.HAVE_FAST_TRMM,
        },
        "repeats": {"fast": rep, "slow": rep_slow},
        "gpisp": results,
        "floors": floor,
        "metrics_N200": metrics,
        "targets_ms": TARGETS_MS,
        "targets_met": checks,
    }
    out_dir = ROOT / "benchmarks" / "out"
    out_dir.mkdir(parents=True, exist_ok=True)
    text = json.dumps(out, indent=2)
    (out_dir / "bench_gpisp.json").write_text(text + "\n")
    print(text)


if __name__ == "__main__":
    main()
