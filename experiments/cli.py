"""The ``uagrasp`` command line: experiment, report, demo, run, plan, objects, doctor.

Settings come from defaults < ``--profile NAME`` (a bundled profile, experiments/profiles:
"paper", the default, or "best"; or a TOML file) < ``--config FILE`` (TOML) <
``--set section.key=value`` <
the dedicated flags (``--grasps``, ``--object``). Any project error (uagrasp.errors.UagraspError:
a bad setting, an unknown object, a malformed mesh, an unwritable or locked directory) prints
``error: <message>`` to stderr and exits with status 2, without a traceback, before anything is
written; argparse's own usage errors exit 2 as well. A sweep with failed runs exits 1, and so
does a command the machine stopped (uagrasp.errors.ResourceError: a full disk, a lost Dask
scheduler or one without workers), with one line naming the cause and what was kept; Ctrl-C
exits 130 with one line saying what was kept (rerun the same command to resume).
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import importlib.metadata
import os
import platform
import shutil
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import uagrasp
from uagrasp.errors import ResourceError, UagraspError
from uagrasp.experiments.cli_args import controller_list, int_at_least, int_in, int_list
from uagrasp.experiments.plan_command import add_plan_arguments
from uagrasp.experiments.store import MAX_SAMPLES, MAX_SEED

DEFAULT_SAMPLES = 200
LOOP_CONTROLLERS = ["naive", "naive-bias", "explore"]
"""The experiment's controllers by default: the paper's two and the fair baseline."""
DEFAULT_GRASPS_DEMO = 6
DEMO_SAMPLES = 4
DEMO_PROFILE = "best"
CHROMIUM_NAMES = ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable", "chrome")


# --- settings -----------------------------------------------------------------------------
def _add_settings_arguments(p: argparse.ArgumentParser, grasps_default: str = "20") -> None:
    g = p.add_argument_group("settings")
    g.add_argument("--profile", metavar="NAME|FILE", default=None,
                   help="a bundled profile: 'paper' (the default: faithful wherever the paper "
                        "is explicit), 'best' (what measurably beats it, "
                        "docs/paper/variants.md) or 'pads' (best, sensing with the tactile "
                        "pads only: docs/paper/sensing.md), or a TOML file; --config and --set "
                        "apply on top")
    g.add_argument("--config", metavar="FILE", help="TOML settings file (see config.toml of a "
                   "finished experiment for every key)")
    g.add_argument("--set", metavar="KEY=VALUE", action="append", default=[], dest="overrides",
                   help="override one setting, e.g. --set loop.grasps=5 (repeatable)")
    g.add_argument("--object", metavar="KIND|MESH", action="append", default=[], dest="objects",
                   help="a built-in object kind (small, long, big) or a closed mesh file; "
                        "repeatable, samples draw among them (sets scene.objects)")
    g.add_argument("--grasps", type=int_at_least(1), default=None,
                   help=f"grasps per run (sets loop.grasps, at most 10000; default "
                        f"{grasps_default})")
    g.add_argument("--repair-mesh", action="store_true",
                   help="repair nearly closed mesh files (drop degenerate faces, merge vertices,"
                        " fill small holes) and say what changed (sets scene.repair_mesh)")
    g.add_argument("--seed", type=int_in(0, MAX_SEED), default=0,
                   help=f"experiment seed, an integer in 0..{MAX_SEED} (default 0)")
    g.add_argument("--lift", action="store_true",
                   help="lift-test every grasp in MuJoCo and measure its force closure "
                        "(sets outcome.lift; results.csv gains lifted, force_closure, "
                        "ferrari_canny, fingers_in_contact)")
    g.add_argument("--robot", metavar="NAME|FILE", default=None,
                   help="robot preset (schunk_sdh, panda, panda_allegro) or a robot TOML file "
                        "(sets robot.preset; its workspace sets the scene's defaults; "
                        "default schunk_sdh)")


def _grasps_given(args: argparse.Namespace) -> bool:
    """Whether --config or --set already sets loop.grasps (demo's default then yields)."""
    if any(o.split("=", 1)[0].strip() == "loop.grasps" for o in args.overrides):
        return True
    if args.config and Path(args.config).is_file():
        from uagrasp.experiments.settings import read_toml

        loop = read_toml(args.config).get("loop", {})  # ConfigError for a bad file
        return isinstance(loop, dict) and "grasps" in loop
    return False


def _add_overwrite_argument(p: argparse.ArgumentParser) -> None:
    p.add_argument("--overwrite", action="store_true",
                   help="first remove what an earlier experiment left in the output directory "
                        "(config, runs, results, recordings, figures; it says what)")


def resolve_settings(args: argparse.Namespace, default_grasps: int | None = None) -> Any:
    """Settings of the command line, every key validated, every object loaded and checked
    against the size and placement limits (experiments.scenes), before anything is written;
    ConfigError / InputError naming the bad input."""
    from uagrasp.experiments.runner import check_objects, worker_robot
    from uagrasp.experiments.settings import Settings, build_settings, load_settings

    base = None
    if getattr(args, "robot", None) is not None:
        from uagrasp.robot.presets import get_preset

        # The robot's workspace (table height, object region) is the scene's default, its
        # planner settings (RobotPreset.planner) the planner's; --config and --set override.
        preset, _ = get_preset(args.robot)
        base = build_settings({"robot": {"preset": args.robot}, "scene": preset.scene,
                               "planner": dict(preset.planner)}, Settings())
    if getattr(args, "profile", None) is not None:
        from uagrasp.experiments.settings import profile_settings

        base = profile_settings(args.profile, base)
    settings = load_settings(args.config, args.overrides, base)
    data: dict[str, dict[str, Any]] = {}
    grasps = args.grasps
    if grasps is None and default_grasps is not None and not _grasps_given(args):
        grasps = default_grasps
    if grasps is not None:
        data["loop"] = {"grasps": grasps}
    if args.objects:
        data["scene"] = {"objects": list(args.objects)}
    if getattr(args, "repair_mesh", False):
        data.setdefault("scene", {})["repair_mesh"] = True
    if getattr(args, "lift", False):
        data["outcome"] = {"lift": True}
    if data:
        settings = build_settings(data, settings)
    for note in check_objects(settings, placement=True):
        print(f"note: {note}", file=sys.stderr)
    worker_robot(settings.robot.preset)  # a bad robot file fails here, before any run
    return settings


# --- recording hooks ------------------------------------------------------------------------
def _recording_hooks(*needs: str) -> Any:
    """experiments.recording, for --record, ``--viewer`` and ``uagrasp demo``, checked to
    provide the functions named in ``needs`` (InputError otherwise)."""
    from uagrasp.errors import InputError
    from uagrasp.experiments.runner import recording_module

    recording = recording_module()
    missing = [n for n in needs if not callable(getattr(recording, n, None))]
    if missing:
        raise InputError(f"experiments.recording has no {', '.join(missing)}; run without "
                         f"--record (demo: --no-record)")
    return recording


def _add_viewer_arguments(p: argparse.ArgumentParser) -> None:
    """``--viewer [PORT]``: a live meshcat viewer of ``uagrasp run`` on 127.0.0.1."""
    p.add_argument("--viewer", nargs="?", const=7000, default=None, type=int_at_least(0),
                   metavar="PORT", help="show the run in a meshcat viewer at "
                   "http://127.0.0.1:PORT/static/ (default port 7000; 0: any free port)")


def _live_callbacks(args: argparse.Namespace, robot: Any, scene: Any
                    ) -> list[Callable[[Any], None]]:
    """--viewer: start the viewer before the run (a port in use is an InputError naming it,
    before any work) and show the scene; :func:`_finish_live` shows the run when it ends."""
    if getattr(args, "viewer", None) is None:
        return []
    from uagrasp.experiments.recording import LiveViewer

    viewer = LiveViewer(port=args.viewer).start()
    args.live_viewer = viewer
    viewer.show_scene(scene, robot)
    print(f"viewer: {viewer.url}", flush=True)
    return []


def _finish_live(args: argparse.Namespace, episode: Any, robot: Any) -> None:
    """Show the finished run in the --viewer until Enter (or end of input), then stop it.
    Called after the run's records are written: a viewer failure only prints a warning."""
    viewer = getattr(args, "live_viewer", None)
    if viewer is None:
        return
    try:
        viewer.show_episode(episode, robot)
        print(f"viewer: the run plays at {viewer.url}; press Enter to stop", flush=True)
        # no (readable) standard input: stop right away
        with contextlib.suppress(EOFError, OSError):
            input()
    except Exception as exc:
        print(f"warning: viewer failed ({type(exc).__name__}: {exc}); the run is saved",
              file=sys.stderr)
    finally:
        viewer.close()


# --- commands -----------------------------------------------------------------------------
def _print_headlines(summary: Path) -> None:
    text = summary.read_text(encoding="utf-8")
    start = text.find("## Headline checks")
    if start >= 0:
        end = text.find("\n## ", start + 3)
        print(text[start:end if end >= 0 else None].strip())


def cmd_experiment(args: argparse.Namespace) -> int:
    from uagrasp.experiments.report import make_report
    from uagrasp.experiments.runner import check_controllers, run_sweep

    settings = resolve_settings(args)
    given = args.controllers is not LOOP_CONTROLLERS  # argparse keeps the default object
    default = ["naive", "naive-bias", "explore", "exploit"] if args.design == "grasp" else None
    controllers = check_controllers(args.controllers if given or default is None else default)
    if args.record:
        _recording_hooks("record_episode")
    out = Path(args.out)
    args.out_dir = out
    result = run_sweep(settings, out, samples=args.samples, controllers=controllers,
                       seed=args.seed, workers=args.workers, scheduler=args.scheduler,
                       record=args.record, progress=not args.no_progress,
                       command=["uagrasp", *sys.argv[1:]] if args.argv is None else args.argv,
                       overwrite=args.overwrite, design=args.design,
                       explore_grasps=args.explore_grasps or ())
    print(f"{result.total} runs: {result.finished} ran now, {result.skipped} finished before, "
          f"{len(result.failed)} failed ({result.executor}, {result.elapsed:.1f} s)")
    for key, message in result.failed[:10]:
        print(f"  failed {key.name}: {message.splitlines()[0] if message else ''}")
    if result.failed:
        print(f"  tracebacks in {out / 'runs'}/*.error.json")
        _print_failure_advice(result)
    print(f"results: {out / ('grasp_results.csv' if args.design == 'grasp' else 'results.csv')}")
    if not args.no_report:
        report = make_report(out)
        print(f"summary: {report.summary}")
        _print_headlines(report.summary)
    return 1 if result.failed else 0


def _print_failure_advice(result: Any) -> None:
    """A rerun retries failed runs: say so only for the failures a rerun can mend."""
    repeating = set(result.repeating)
    others = [k for k, _ in result.failed if k not in repeating]
    if repeating:
        print(f"  {len(repeating)} failed on their input (InputError): a rerun fails the same "
              f"way; fix the input named above")
    if others:
        print(f"  {len(others)} failed otherwise: rerun the same command to retry them")


def cmd_report(args: argparse.Namespace) -> int:
    from uagrasp.experiments.report import make_report

    report = make_report(Path(args.directory))
    print(f"summary: {report.summary}")
    for key in ("fig4",):
        for p in report.figures.get(key, []):
            print(f"figure: {p}")
    _print_headlines(report.summary)
    return 0


def cmd_demo(args: argparse.Namespace) -> int:
    from uagrasp.experiments.demo import run_demo
    from uagrasp.experiments.runner import check_controllers

    settings = resolve_settings(args, default_grasps=DEFAULT_GRASPS_DEMO)
    controllers = check_controllers(args.controllers)
    recording = None if args.no_record else _recording_hooks("record_episode", "fig3_picture")
    args.out_dir = Path(args.out)
    return run_demo(args, settings, controllers, recording)


def _grasp_line(r: Any) -> str:
    return (f"{r.grasp:5d} {r.eps:8.4f} {r.omega:9.5f} {r.n_contacts:8d} "
            f"{('closed' if r.closed else 'played'):7s} {r.plan_status:15s} "
            f"{r.t_plan + r.t_play + r.t_close + r.t_update + r.t_metrics + r.t_test:7.2f}  "
            f"{r.bodies}"
            + ("" if r.lifted is None else f"  lifted {'yes' if r.lifted else 'no'}"))


def cmd_run(args: argparse.Namespace) -> int:
    from uagrasp.experiments.runner import (
        RunTask,
        check_controllers,
        home_robot,
        run_one,
        worker_robot,
    )
    from uagrasp.experiments.scenes import sample_scene
    from uagrasp.experiments.store import ExperimentStore, RunKey, check_writable, config_digest

    settings = resolve_settings(args)
    (controller,) = check_controllers([args.controller])
    recording = _recording_hooks("record_episode") if args.record else None
    out = Path(args.out) if args.out else (Path("results/run") if args.record else None)
    store = ExperimentStore(out) if out is not None else None
    args.out_dir = out
    if store is not None:
        args.store = store
        # Every check of the output before the run: its records are never lost to a folder.
        store.prepare(settings, args.seed, overwrite=args.overwrite)
        if recording is not None:
            check_writable(store.recordings_dir)
    robot = worker_robot(settings.robot.preset)
    scene = sample_scene(settings.scene, args.sample, args.seed,
                         robot=home_robot(settings.robot.preset, settings.loop.home),
                         clearance=settings.loop.contact_tolerance)
    callbacks = _live_callbacks(args, robot, scene)
    print(f"sample {args.sample}: {scene.object_name} at "
          f"({scene.true_object.pose[0, 3]:.3f}, {scene.true_object.pose[1, 3]:.3f}) m, "
          f"controller {controller}, seed {args.seed}, {settings.loop.grasps} grasps")
    print("grasp      eps     omega contacts motion  plan status      time s  bodies")

    def on_grasp(r: Any) -> None:
        print(_grasp_line(r), flush=True)
        for cb in callbacks:
            cb(r)

    digest = config_digest(settings, args.seed)
    key = RunKey(args.sample, controller)
    task = RunTask(args.sample, controller, args.seed, settings, digest, args.record,
                   grasp_log=str(store.grasp_log_path(key)) if store is not None else None)
    episode, record, timing = run_one(task, keep_traces=args.record or args.viewer is not None,
                                      on_grasp=on_grasp)
    if episode.stopped_early:
        print(f"stopped early after {len(episode.records)} grasps (flat variance)")
    if store is not None:
        store.write_timing(timing)
        store.write_run(record)
        store.write_results(digest)
        print(f"run record: {store.run_path(task.key)}")
        if recording is not None:
            path = store.recording_path(task.key)
            path.parent.mkdir(parents=True, exist_ok=True)
            from uagrasp.experiments.runner import recording_title

            recording.record_episode(episode, robot, path,
                                     title=recording_title(task, scene.object_name))
            print(f"recording: {path}")
            if any(t.outcome is not None for t in episode.traces):  # --lift: the held object
                still = recording.lift_picture(episode, robot, path.with_suffix(".lift.png"))
                print(f"lift picture: {still}")
        store.close()
    _finish_live(args, episode, robot)
    return 0


def cmd_plan(args: argparse.Namespace) -> int:
    from uagrasp.experiments.plan_command import run_plan

    return run_plan(args)


def cmd_objects(args: argparse.Namespace) -> int:
    from uagrasp.experiments.scenes import BUILTIN_OBJECTS, object_shape

    print("built-in objects (metres):")
    for name, shape in BUILTIN_OBJECTS.items():
        ext = shape.mesh().extents
        print(f"  {name:6s} {shape!r}: extents {ext[0]:.3f} x {ext[1]:.3f} x {ext[2]:.3f}, "
              f"volume {shape.volume * 1e6:.1f} cm^3")
    for spec in args.objects:
        shape = object_shape(spec, args.mesh_scale, args.repair_mesh)
        for note in getattr(shape, "notes", []):
            print(f"note: {note}")
        mesh = shape.mesh()
        ext = mesh.extents
        kind = "built-in" if spec in BUILTIN_OBJECTS else "mesh file"
        print(f"{spec}: OK ({kind}, closed surface, {len(mesh.faces)} faces, extents "
              f"{ext[0]:.3f} x {ext[1]:.3f} x {ext[2]:.3f} m, volume {shape.volume * 1e6:.1f} cm^3"
              f" at scale {args.mesh_scale})")
    return 0


def find_chromium() -> str | None:
    """A headless-capable Chromium/Chrome: $CHROME_PATH / $CHROMIUM, then the PATH."""
    for var in ("CHROME_PATH", "CHROMIUM", "CHROMIUM_PATH"):
        if os.environ.get(var) and Path(os.environ[var]).is_file():
            return os.environ[var]
    for name in CHROMIUM_NAMES:
        found = shutil.which(name)
        if found:
            return found
    return None


def cmd_doctor(args: argparse.Namespace) -> int:
    from uagrasp.experiments.runner import BLAS_ENV, VERSION_PACKAGES, git_info

    failures = 0

    def line(ok: bool | None, what: str, detail: str) -> None:
        nonlocal failures
        mark = {True: "ok  ", False: "FAIL", None: "--  "}[ok]
        failures += ok is False
        print(f"[{mark}] {what}: {detail}")

    print(f"uagrasp {uagrasp.__version__}")
    print(f"python {platform.python_version()} ({sys.executable}) on {platform.platform()}, "
          f"{os.cpu_count()} cpus")
    for name in (n for n in VERSION_PACKAGES if n != "uagrasp"):  # uagrasp's is printed above
        try:
            line(True, name, importlib.metadata.version(name))
        except importlib.metadata.PackageNotFoundError:
            optional = name in ("dask", "distributed", "meshcat")
            line(None if optional else False, name, "not installed"
                 + (" (optional: pip install 'uagrasp[dask]')" if name in ("dask", "distributed")
                    else ""))
    for module in ("uagrasp", "uagrasp.robot", "uagrasp.gpisp", "uagrasp.gpisp.metrics",
                   "uagrasp.taskspace", "uagrasp.taskspace.tasks", "uagrasp.experiments",
                   "uagrasp.experiments.loop", "uagrasp.urdf", "pinocchio", "coal", "proxsuite"):
        try:
            mod = importlib.import_module(module)
            line(True, f"import {module}", str(Path(getattr(mod, "__file__", "") or "?")))
        except Exception as exc:
            line(False, f"import {module}", f"{type(exc).__name__}: {exc}")
    try:
        mod = importlib.import_module("uagrasp.experiments.recording")
        line(True, "import uagrasp.experiments.recording", str(mod.__file__))
    except ImportError as exc:
        line(None, "import uagrasp.experiments.recording",
             f"not available ({exc}): no --record, demo needs --no-record")
    try:
        from uagrasp.robot.model import Robot, default_urdf_path

        t0 = time.perf_counter()
        robot = Robot()
        line(True, "URDF", f"{default_urdf_path()} loads: nq = {robot.nq}, "
             f"{len(robot.bodies)} collision bodies ({time.perf_counter() - t0:.2f} s)")
    except Exception as exc:
        line(False, "URDF", f"{type(exc).__name__}: {exc}")
    from uagrasp import kernels

    line(*kernels.doctor_line())
    chromium = find_chromium()
    line(True if chromium else None, "chromium", chromium or "not found (only needed to open "
         "recordings headless, e.g. the browser tests; set CHROME_PATH)")
    line(None, "BLAS threads", ", ".join(f"{k}={os.environ.get(k, 'unset')}" for k in BLAS_ENV))
    git = git_info()
    line(None, "source", f"uagrasp checkout at {git['revision']}"
         f"{' (dirty)' if git['dirty'] else ''}" if git else "installed package (no checkout)")
    print("all required checks passed" if not failures else f"{failures} check(s) failed")
    return 0 if not failures else 1


# --- the parser ---------------------------------------------------------------------------
def _add_demo_parser(sub: Any) -> None:
    p = sub.add_parser("demo", help="a few paired samples, naive vs. explore, beside the full "
                       "run's Fig. 4 (about a minute)",
                       description="experiments.demo: --samples pairs with the best profile "
                                   "(unless --profile), 6 grasps each; the first recorded.")
    p.add_argument("--out", default="demo-output", help="output directory (default demo-output)")
    p.add_argument("--sample", type=int_at_least(0), default=0,
                   help="the first sample's index (default 0)")
    p.add_argument("--samples", type=int_in(1, 100), default=DEMO_SAMPLES,
                   help=f"paired samples (default {DEMO_SAMPLES}); all but the first run on "
                        f"--workers processes")
    p.add_argument("--workers", type=int_at_least(0), default=min(2, os.cpu_count() or 1),
                   help="worker processes of the samples after the first (default 2)")
    p.add_argument("--controllers", type=controller_list, default=["naive", "explore"],
                   help="comma list of controllers (default naive,explore)")
    p.add_argument("--no-record", action="store_true",
                   help="no meshcat recordings or Fig. 3 pictures")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    _add_overwrite_argument(p)
    _add_settings_arguments(p, grasps_default=str(DEFAULT_GRASPS_DEMO))
    p.set_defaults(func=cmd_demo, profile=DEMO_PROFILE)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="uagrasp",
        description="Uncertainty aware grasping and tactile exploration (Dragiev, Toussaint, "
                    "Gienger): experiments, reports and demos.")
    parser.add_argument("--version", action="version", version=f"uagrasp {uagrasp.__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)

    p = sub.add_parser("experiment", help="the paired sweep of the paper's experiment (Fig. 4)",
                       description="N samples x controllers x G grasps, paired: each sample's "
                                   "scene runs every controller. Resumable: rerun to continue.")
    p.add_argument("--samples", type=int_in(1, MAX_SAMPLES), default=DEFAULT_SAMPLES,
                   help=f"scene samples, at most {MAX_SAMPLES} (default {DEFAULT_SAMPLES})")
    p.add_argument("--controllers", type=controller_list, default=LOOP_CONTROLLERS,
                   help="comma list of controllers (default naive,naive-bias,explore: the paper's "
                        "two and the fair baseline, naive with explore's random bias; also "
                        "exploit, mixed, explore-exploit, adaptive, and the studies that read "
                        "the truth, oracle and explore-study; --design grasp: "
                        "naive,naive-bias,explore,exploit)")
    p.add_argument("--design", choices=("loop", "grasp"), default="loop",
                   help="loop: Algorithm 1's runs (Fig. 4); grasp: the exploit experiment, "
                        "which grasp holds from the same belief after k explore grasps (Fig. 5)")
    p.add_argument("--explore-grasps", type=int_list, default=None, metavar="K,K,...",
                   help="--design grasp: the k at which the belief is frozen (default "
                        "0,1,2,5,10)")
    p.add_argument("--workers", type=int_at_least(0), default=os.cpu_count() or 1,
                   help="worker processes (default: cpu count); 0 or 1 runs in this process")
    p.add_argument("--scheduler", metavar="ADDR", default=None,
                   help="run on Dask: 'local' (a local cluster of --workers processes) or "
                        "tcp://host:port (needs uagrasp[dask])")
    p.add_argument("--out", default="results/experiment", help="output directory "
                   "(default results/experiment)")
    p.add_argument("--record", action="store_true",
                   help="record every run as meshcat HTML into OUT/recordings/")
    p.add_argument("--no-report", action="store_true", help="skip figures and summary.md")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    _add_overwrite_argument(p)
    _add_settings_arguments(p)
    p.set_defaults(func=cmd_experiment)

    p = sub.add_parser("report", help="Fig. 4, paired tests and summary.md of an experiment")
    p.add_argument("directory", metavar="DIR", help="an experiment's output directory")
    p.set_defaults(func=cmd_report)

    _add_demo_parser(sub)

    p = sub.add_parser("run", help="one controller on one sample, printing every grasp")
    p.add_argument("--controller", default="explore", help="controller (default explore)")
    p.add_argument("--sample", type=int_at_least(0), default=0, help="sample index (default 0)")
    p.add_argument("--out", default=None, help="write the run record (and recording) here")
    p.add_argument("--record", action="store_true",
                   help="write a meshcat HTML recording to OUT/recordings/ (OUT default "
                        "results/run)")
    _add_overwrite_argument(p)
    _add_viewer_arguments(p)
    _add_settings_arguments(p)
    p.set_defaults(func=cmd_run)

    p = sub.add_parser("plan", help="a grasp for a real setup from observed contacts: status "
                       "and a timed trajectory (exit 0 only when safe)")
    add_plan_arguments(p)
    p.set_defaults(func=cmd_plan)

    p = sub.add_parser("objects", help="list the built-in objects; validate mesh files")
    p.add_argument("--object", metavar="KIND|MESH", action="append", default=[], dest="objects",
                   help="a kind or mesh file to validate (repeatable)")
    p.add_argument("--mesh-scale", type=float, default=1.0,
                   help="factor from mesh units to metres (default 1; 0.001 for millimetres)")
    p.add_argument("--repair-mesh", action="store_true",
                   help="repair nearly closed meshes and say what changed")
    p.set_defaults(func=cmd_objects)

    p = sub.add_parser("doctor", help="versions, import paths, URDF, chromium")
    p.set_defaults(func=cmd_doctor)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """The console script ``uagrasp``; returns the exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    args.argv = None if argv is None else ["uagrasp", *argv]
    try:
        return int(args.func(args) or 0)
    except ResourceError as exc:  # the disk or the executor, not the input: one line, exit 1
        print(f"error: {exc}; {_kept_message(args)}", file=sys.stderr)
        return 1
    except UagraspError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(_interrupted_message(args), file=sys.stderr)
        return 130
    finally:
        store = getattr(args, "store", None)
        if store is not None:
            store.close()


def _interrupted_message(args: argparse.Namespace) -> str:
    """One line: what an interrupted command kept on disk."""
    if getattr(args, "out_dir", None) is None:
        return "interrupted: nothing was kept (no --out given)"
    return f"interrupted: {_kept_message(args)}"


def _kept_message(args: argparse.Namespace) -> str:
    """What a stopped command kept on disk, and how to go on."""
    out = getattr(args, "out_dir", None)
    if out is None:
        return "rerun the same command"
    from uagrasp.experiments.store import ExperimentStore

    try:
        kept = ExperimentStore(out).kept_summary()
    except OSError:
        kept = f"what was written in {out}"
    return f"kept {kept}; rerun the same command to resume"


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
