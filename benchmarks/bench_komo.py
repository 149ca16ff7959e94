"""Side-by-side benchmark against KOMO (issue 14): one problem, both planners, one evaluator.

The common problem: the Schunk arm (``Robot()``, preset schunk_sdh) with the SDH's joints frozen
at 0, starting at home; frame ``palm_center`` at (0.42, -0.62, 0.80) at the last knot; every
moving body at least 3 cm from the table (``default_table()``) and from a 10 x 12 x 12 cm box
standing on it; joint limits; cost sum |q_t+1 - q_t|^2; T = 20 and T = 50 free knots.

- **The box** stands under the straight joint-space path from home to the nearest IK solution
  (the minimiser of |q - home| with palm_center at the target: the optimum of sum dq^2 without
  obstacles is the straight line to it). It is centred under palm_center's position at the
  path's midpoint and shifted along -y (away from the robot) until the deepest penetration of
  a robot body into it along that path is BLOCK_DEPTH (37 mm); the measured depth is reported.
- **KOMO** (Marc Toussaint's rai, PyPI ``robotic`` 0.4.x) runs in its own venv
  (``benchmarks/.komo-venv``, created on first use; its wheel needs Debian's liblapack3, which is
  installed with apt-get when missing), in a subprocess (``komo_driver.py``) in a temporary
  working directory (importing robotic writes ``z.log.global`` there), talking JSON lines. Its
  ry.Config is built from our Pinocchio model: one hinge frame per free joint, the hand rigid on
  the wrist, the same capsules and boxes; ``palm_center`` and every pair's distance are checked
  against Pinocchio + coal at random configurations and along the straight path. KOMO states
  the reach as eq and each (body, obstacle) distance >= 3 cm as ineq (scale 10, its tutorials'
  choice), the joint limits are its NLP's bounds, its control cost is order 1 with scale
  1/sqrt(T) (= sum dq^2), every slice starts at home (its default start adds noise); its default
  solver (augmented Lagrangian, stopTolerance 1e-2).
- **uagrasp**: ``uagrasp_problem(robot, T, obstacles, formulation)``: "penalty" states the reach
  as a PositionTarget and the clearance as CollisionAvoidance, both at precision 1e4 (the
  issue's table), and freezes the hand by a metric of 1e8 on its coordinates; "constrained"
  (when taskspace has it) states reach as eq and clearance as ineq with frozen joints.
- **Timing**: one BLAS thread; the planners alternate within each repeat (the order flips every
  repeat); medians. KOMO is timed inside its subprocess around ``NLP_Solver.solve`` only; the
  problem setup of both and KOMO's process start are reported separately.
- **Quality**, one evaluator (Pinocchio + coal, ``ProximityModel`` with the table and the box)
  for every trajectory: reach error, minimum clearance at the knots and along the straight
  joint-space segments between knots (SUBSTEPS = 50 samples per segment, plus a certified lower
  bound from the bodies' motion bound between samples), maximum joint-limit violation, sum dq^2
  over all 14 coordinates (frozen ones included).

Writes benchmarks/out/bench_komo.json and prints a table. From the repository root:

    .venv/bin/python benchmarks/bench_komo.py [--repeats 7] [--quick]
"""

from __future__ import annotations

import os

# Single-threaded BLAS before numpy is imported (2 shared cores; the KOMO subprocess gets the same).
os.environ["OPENBLAS_NUM_THREADS"] = "1"
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")

import argparse
import json
import platform
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from datetime import datetime, timezone
from importlib import metadata
from pathlib import Path
from statistics import median
from typing import Any

import numpy as np
import pinocchio as pin

from uagrasp.errors import InputError
from uagrasp.robot import Box, ProximityModel, Robot, WorldObject, default_table, pose
from uagrasp.taskspace import CollisionAvoidance, GaussNewton, PositionTarget, TrajectoryProblem
from uagrasp.types import FloatArray

HERE = Path(__file__).resolve().parent
OUT = HERE / "out" / "bench_komo.json"
KOMO_VENV = HERE / ".komo-venv"
DRIVER = HERE / "komo_driver.py"
ROBOTIC = "robotic==0.4.*"

FRAME = "palm_center"
TARGET = (0.42, -0.62, 0.80)
MARGIN = 0.03
BOX_SIZE = (0.10, 0.12, 0.12)
BLOCK_DEPTH = 0.037
PRECISION = 1e4
FROZEN_METRIC = 1e8
SUBSTEPS = 50
KNOTS = (20, 50)
KOMO_SCALES = {"reach": 1e1, "collision": 1e1}
KOMO_TIGHT = {"stopTolerance": 1e-4}
TARGETS = {"time_ratio_max": 0.5, "sum_dq2_ratio_max": 1.1}


# --- the common problem ------------------------------------------------------------------

def free_dofs(robot: Robot) -> list[int]:
    """Coordinates that move: all but the hand's (frozen at their home value)."""
    frozen = set(robot.hand_dofs)
    return [k for k in range(robot.nv) if k not in frozen]


def frame_position(robot: Robot, q: FloatArray, frame: str = FRAME) -> FloatArray:
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, q)
    return np.array(data.oMf[robot.frame_id(frame)].translation)


def nearest_ik(robot: Robot, target: tuple[float, float, float] = TARGET, frame: str = FRAME
               ) -> FloatArray:
    """argmin |q - home|^2 over the free coordinates with the frame's origin at ``target``
    (SLSQP from home, within the limits): the end of the obstacle-free optimum of sum dq^2."""
    from scipy.optimize import minimize

    free = free_dofs(robot)
    home = robot.home

    def full(x: FloatArray) -> FloatArray:
        q = home.copy()
        q[free] = x
        return q

    res = minimize(lambda x: float(np.sum((x - home[free]) ** 2)), home[free] + 1e-2,
                   jac=lambda x: 2 * (x - home[free]), method="SLSQP",
                   constraints=[{"type": "eq",
                                 "fun": lambda x: frame_position(robot, full(x), frame) - target}],
                   bounds=list(zip(robot.lower[free], robot.upper[free])),
                   options={"ftol": 1e-12, "maxiter": 500})
    q = full(res.x)
    err = float(np.linalg.norm(frame_position(robot, q, frame) - target))
    if not res.success or err > 1e-8:
        raise InputError(f"nearest_ik: the target {target} is not reached ({err:.2e} m): "
                         f"{res.message}")
    return q


def box_at(center_xy: tuple[float, float], table: WorldObject) -> WorldObject:
    top = float(table.pose[2, 3] + table.shape.size[2] / 2)
    return WorldObject("box", Box(BOX_SIZE),
                       pose((center_xy[0], center_xy[1], top + BOX_SIZE[2] / 2)))


def blocking_depth(robot: Robot, box: WorldObject, q_goal: FloatArray, samples: int = 2001
                   ) -> tuple[float, float, str]:
    """Deepest penetration (m, > 0 when blocked) of a robot body into ``box`` along the straight
    path home -> q_goal, the path parameter where it occurs, and the pair."""
    prox = ProximityModel(robot, [box])
    s = np.linspace(0.0, 1.0, samples)
    D = np.array([prox.distances((1 - si) * robot.home + si * q_goal) for si in s])
    k, p = np.unravel_index(int(np.argmin(D)), D.shape)
    return -float(D[k, p]), float(s[k]), prox.names[p]


def place_box(robot: Robot, table: WorldObject, q_goal: FloatArray, depth: float = BLOCK_DEPTH
              ) -> tuple[WorldObject, dict[str, Any]]:
    """The box under palm_center at the straight path's midpoint, shifted along -y by bisection
    until it blocks the path by ``depth`` metres (penetration is largest with no shift here)."""
    mid = frame_position(robot, 0.5 * (robot.home + q_goal))

    def at(dy: float) -> WorldObject:
        return box_at((mid[0], mid[1] - dy), table)

    lo, hi = 0.0, 0.2
    if (blocking_depth(robot, at(lo), q_goal)[0] < depth
            or blocking_depth(robot, at(hi), q_goal)[0] > depth):
        raise InputError("place_box: the requested depth is not bracketed by the shifts 0..0.2 m")
    for _ in range(30):
        dy = 0.5 * (lo + hi)
        if blocking_depth(robot, at(dy), q_goal, 401)[0] > depth:
            lo = dy
        else:
            hi = dy
    box = at(0.5 * (lo + hi))
    measured, s, pair = blocking_depth(robot, box, q_goal)
    return box, {"center": box.pose[:3, 3].tolist(), "size": list(BOX_SIZE),
                 "shift_y": -0.5 * (lo + hi),
                 "blocking_depth_m": measured, "at_path_fraction": s, "deepest_pair": pair,
                 "q_goal": q_goal.tolist()}


def uagrasp_problem(robot: Robot, T: int, obstacles: ProximityModel, formulation: str = "penalty"
                    ) -> TrajectoryProblem:
    """Our statement of the common problem. "penalty": reach (PositionTarget at the last knot)
    and clearance (CollisionAvoidance, margin 3 cm, every knot) at precision 1e4; the hand is
    frozen by a metric of 1e8 on its coordinates (no term pulls them, so they stay at home to
    ~1e-7 rad). "constrained": reach as an equality, clearance d >= margin as an inequality and
    the hand as frozen joints (the API of issue 14's constraints)."""
    if formulation == "penalty":
        W = np.ones(robot.nv)
        W[robot.hand_dofs] = FROZEN_METRIC
        problem = TrajectoryProblem(robot, robot.home, T, metric=W)
        problem.add(PositionTarget("reach", points=(FRAME,), target=TARGET, precision=PRECISION),
                    knots=[T])
        problem.add(CollisionAvoidance("clearance", proximity=obstacles, margin=MARGIN,
                                       precision=PRECISION))
        return problem
    if formulation == "constrained":
        if not constrained_available():
            raise InputError("formulation 'constrained' needs TrajectoryProblem(frozen=...) and "
                             "add(kind=...) in uagrasp.taskspace")
        frozen = tuple(robot.dof_names[k] for k in robot.hand_dofs)
        problem = TrajectoryProblem(robot, robot.home, T, frozen=frozen)  # type: ignore[call-arg]
        problem.add(PositionTarget("reach", points=(FRAME,), target=TARGET), knots=[T],  # type: ignore[call-arg]
                    kind="eq")
        problem.add(CollisionAvoidance("clearance", proximity=obstacles, margin=MARGIN),  # type: ignore[call-arg]
                    kind="ineq")
        return problem
    if formulation == "constrained-swept":
        # The same, with the clearance also kept along each straight segment between knots
        # (CollisionAvoidance(swept=True), a bound from the bodies' motion), which KOMO's
        # knot-wise distance constraints do not state.
        if not swept_available():
            raise InputError("formulation 'constrained-swept' needs CollisionAvoidance(swept=...)")
        frozen = tuple(robot.dof_names[k] for k in robot.hand_dofs)
        problem = TrajectoryProblem(robot, robot.home, T, frozen=frozen)  # type: ignore[call-arg]
        problem.add(PositionTarget("reach", points=(FRAME,), target=TARGET), knots=[T],  # type: ignore[call-arg]
                    kind="eq")
        problem.add(CollisionAvoidance("clearance", proximity=obstacles, margin=MARGIN,  # type: ignore[call-arg]
                                       swept=True), kind="ineq")
        return problem
    raise InputError(f"unknown formulation {formulation!r}; known: {FORMULATIONS}")


FORMULATIONS = ("penalty", "constrained", "constrained-swept")


def swept_available() -> bool:
    import dataclasses

    return (constrained_available()
            and "swept" in {f.name for f in dataclasses.fields(CollisionAvoidance)})


def constrained_available() -> bool:
    import inspect

    return ("frozen" in inspect.signature(TrajectoryProblem.__init__).parameters
            and "kind" in inspect.signature(TrajectoryProblem.add).parameters)


# --- one evaluator -----------------------------------------------------------------------

@dataclass(frozen=True)
class Quality:
    """Quality of a trajectory (T + 1, nv) on the common problem (metres, radians).

    Attributes:
        reach_error: |p_frame(q_T) - target|.
        clearance_knots: min signed distance over the pairs at knots 0..T.
        clearance_between: min over the pairs at the SUBSTEPS - 1 interior samples of every
            straight segment q_t -> q_t+1 (s = k / substeps).
        clearance_bound: a certified lower bound of the clearance along the whole continuous
            path: on each sub-interval of length h with end distances d0, d1, a body whose points
            move by at most m (Robot.motion_bound of the sub-step; Robot.pair_reach for self
            pairs) keeps d >= (d0 + d1 - m) / 2.
        worst_knot_pair, worst_between_pair: the pair names where the minima occur.
        limit_violation: max over knots and coordinates of the distance outside [lower, upper].
        sum_dq2: sum_t |q_t+1 - q_t|^2 over all coordinates.
    """

    reach_error: float
    clearance_knots: float
    clearance_between: float
    clearance_bound: float
    worst_knot_pair: str
    worst_between_pair: str
    limit_violation: float
    sum_dq2: float


def evaluate_trajectory(robot: Robot, proximity: ProximityModel, trajectory: FloatArray,
                        target: tuple[float, float, float] | FloatArray = TARGET,
                        frame: str = FRAME, substeps: int = SUBSTEPS) -> Quality:
    """Score one trajectory (T + 1, nv), knot 0 = the start; see Quality."""
    X = np.asarray(trajectory, dtype=float)
    if X.ndim != 2 or X.shape[1] != robot.nv or X.shape[0] < 2 or not np.all(np.isfinite(X)):
        raise InputError(f"trajectory: expected a finite (T + 1, {robot.nv}) array, got {X.shape}")
    if int(substeps) < 1:
        raise InputError(f"substeps must be >= 1, got {substeps!r}")
    substeps = int(substeps)
    T = X.shape[0] - 1
    # Every knot and sub-step sample, in path order: segment t covers rows t*n .. (t+1)*n.
    u = np.arange(substeps) / substeps
    Q = (X[:-1, None, :] + u[None, :, None] * np.diff(X, axis=0)[:, None, :]).reshape(-1, robot.nv)
    Q = np.vstack([Q, X[-1]])
    D = np.array([proximity.distances(q) for q in Q])  # (T n + 1, P)
    knots = np.arange(T + 1) * substeps
    interior = np.setdiff1d(np.arange(len(Q)), knots)
    dk, di = D[knots], D[interior] if interior.size else D[knots]
    # Lipschitz bound between consecutive samples: rate of every pair's gap per unit |dq|.
    # motion_bound is linear in |dq|: its columns are the per-body rates (B, nv).
    nb = len(robot.bodies)
    body_rate = np.array([robot.motion_bound(e) for e in np.eye(robot.nv)]).T
    rate = np.array([robot.pair_reach([(a, b)])[0] if b < nb else body_rate[a]
                     for a, b in proximity.pairs])  # (P, nv)
    m = np.abs(np.diff(Q, axis=0)) @ rate.T  # (rows - 1, P)
    bound = float(np.min(0.5 * (D[:-1] + D[1:] - m)))
    pk = np.unravel_index(int(np.argmin(dk)), dk.shape)[1]
    pi = np.unravel_index(int(np.argmin(di)), di.shape)[1]
    reach = float(np.linalg.norm(frame_position(robot, X[-1], frame) - np.asarray(target)))
    limits = float(np.max(np.maximum(0.0, np.maximum(robot.lower - X, X - robot.upper))))
    return Quality(reach, float(dk.min()), float(di.min()), bound, proximity.names[pk],
                   proximity.names[pi], limits, float(np.sum(np.diff(X, axis=0) ** 2)))


# --- KOMO: venv, scene, driver -----------------------------------------------------------

def ensure_liblapack() -> None:
    """robotic's wheel links liblapack.so.3 (Debian's liblapack3): install it if missing."""
    found = subprocess.run(["ldconfig", "-p"], capture_output=True, text=True, check=False).stdout
    if "liblapack.so.3" in found:
        return
    if shutil.which("apt-get") is None or os.geteuid() != 0:
        raise InputError("KOMO (PyPI robotic) needs liblapack.so.3: install Debian's liblapack3 "
                         "(apt-get install liblapack3) and rerun")
    env = {**os.environ, "DEBIAN_FRONTEND": "noninteractive"}
    print("[bench_komo] installing liblapack3 with apt-get", file=sys.stderr, flush=True)
    subprocess.run(["apt-get", "update", "-qq"], check=True, env=env)
    subprocess.run(["apt-get", "install", "-y", "-qq", "liblapack3"], check=True, env=env)


def ensure_komo_venv(venv: Path = KOMO_VENV) -> Path:
    """KOMO's own venv (created on first use, outside our package); returns its python."""
    ensure_liblapack()
    python = venv / "bin" / "python"
    probe = [str(python), "-c", "import importlib.metadata as m; print(m.version('robotic'))"]
    if python.exists() and subprocess.run(probe, capture_output=True, check=False).returncode == 0:
        return python
    print(f"[bench_komo] creating {venv} with {ROBOTIC} (once)", file=sys.stderr, flush=True)
    subprocess.run([sys.executable, "-m", "venv", "--clear", str(venv)], check=True)
    subprocess.run([str(python), "-m", "pip", "install", "--quiet", "--progress-bar", "off",
                    ROBOTIC], check=True)
    subprocess.run(probe, check=True, capture_output=True)
    return python


_HINGES = {"JointModelRX": "hingeX", "JointModelRY": "hingeY", "JointModelRZ": "hingeZ"}


def rai_scene(robot: Robot, objects: list[WorldObject], frames: tuple[str, ...] = (FRAME,)
              ) -> dict[str, Any]:
    """Our model as rai frames: for each free joint an ``<joint>_origin`` frame (its placement
    relative to the nearest free ancestor joint, with the frozen joints in between at their home
    value) and the joint's hinge frame; every moving body and named frame rigidly on its nearest
    free joint; the obstacles as root frames. Returns {"frames": [...], "bodies": [...],
    "joints": [...]} (JSON-ready)."""
    model = robot.model
    free = set(free_dofs(robot))
    q0 = robot.home.copy()
    q0[list(free)] = 0.0  # a hinge at 0 is the identity in both libraries
    data = model.createData()
    pin.framesForwardKinematics(model, data, q0)
    free_joints = [j for j in range(1, model.njoints)
                   if model.joints[j].nq == 1 and int(model.joints[j].idx_q) in free]

    def anchor(j: int) -> int:
        while j > 0 and j not in free_joints:
            j = int(model.parents[j])
        return j

    def oMi(j: int) -> FloatArray:
        return np.eye(4) if j == 0 else data.oMi[j].homogeneous

    def rel(j: int, T: FloatArray) -> list[list[float]]:
        return (np.linalg.inv(oMi(j)) @ T).tolist()

    name = {0: None, **{j: model.names[j] for j in free_joints}}
    out: list[dict[str, Any]] = []
    for j in free_joints:
        kind = model.joints[j].shortname()
        if kind not in _HINGES:
            raise InputError(f"rai_scene: joint {model.names[j]!r} is a {kind}; only RX/RY/RZ")
        k = int(model.joints[j].idx_q)
        out.append({"name": f"{model.names[j]}_origin",
                    "parent": name[anchor(int(model.parents[j]))],
                    "pose": rel(anchor(int(model.parents[j])), oMi(j))})
        out.append({"name": model.names[j], "parent": f"{model.names[j]}_origin",
                    "pose": np.eye(4).tolist(), "joint": _HINGES[kind],
                    "limits": [float(robot.lower[k]), float(robot.upper[k])]})
    for j in range(1, model.njoints):  # a mimic of a free joint would need rai's mimic
        joint = model.joints[j]
        if joint.shortname() == "JointModelMimic" and int(joint.extract().idx_v) in free:
            raise InputError(f"rai_scene: joint {model.names[j]!r} mimics a free joint")
    bodies = []
    for b in robot.bodies:
        if b.joint_id == 0:
            continue
        a = anchor(b.joint_id)
        f: dict[str, Any] = {"name": b.name, "parent": name[a],
                             "pose": rel(a, oMi(b.joint_id) @ b.placement)}
        geom = b.geometry
        if b.segment is not None:
            f.update(shape="capsule", length=2.0 * float(geom.halfLength), radius=float(b.radius))
        elif type(geom).__name__ == "Box":
            f.update(shape="box", size=(2.0 * np.asarray(geom.halfSide)).tolist())
        else:
            raise InputError(f"rai_scene: body {b.name} is a {type(geom).__name__}; "
                             "capsules and boxes only")
        out.append(f)
        bodies.append(b.name)
    for fr in frames:
        fid = robot.frame_id(fr)
        a = anchor(int(model.frames[fid].parentJoint))
        out.append({"name": fr, "parent": name[a], "pose": rel(a, data.oMf[fid].homogeneous)})
    for o in objects:
        if not isinstance(o.shape, Box):
            raise InputError(f"rai_scene: obstacle {o.name} must be a Box")
        out.append({"name": o.name, "parent": None, "pose": np.asarray(o.pose).tolist(),
                    "shape": "box", "size": list(o.shape.size)})
    return {"frames": out, "bodies": bodies, "joints": [model.names[j] for j in free_joints]}


class KomoDriver:
    """komo_driver.py in KOMO's venv, in a temporary working directory (z.log.global lands
    there and goes with it); line-delimited JSON over its stdin/stdout."""

    def __init__(self, python: Path):
        self.cwd = Path(tempfile.mkdtemp(prefix="bench_komo-"))
        env = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1",
               "MKL_NUM_THREADS": "1"}
        env.pop("PYTHONPATH", None)
        # rai's prints go to a file: a pipe nobody reads would fill and stall the driver.
        self.log = open(self.cwd / "driver.stderr", "w+")  # noqa: SIM115 - closed in close()
        t0 = time.perf_counter()
        self.proc = subprocess.Popen([str(python), str(DRIVER)], stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, stderr=self.log, text=True,
                                     cwd=self.cwd, env=env)
        self.hello = self._read()
        self.start_s = time.perf_counter() - t0

    def _read(self) -> dict[str, Any]:
        line = self.proc.stdout.readline() if self.proc.stdout else ""
        if not line:
            self.proc.wait(timeout=10)
            self.log.seek(0)
            raise RuntimeError(f"komo_driver exited ({self.proc.returncode}): "
                               f"{self.log.read()[-2000:]}")
        return json.loads(line)

    def request(self, cmd: str, **kwargs: Any) -> dict[str, Any]:
        assert self.proc.stdin is not None
        self.proc.stdin.write(json.dumps({"cmd": cmd, **kwargs}) + "\n")
        self.proc.stdin.flush()
        reply = self._read()
        if not reply.get("ok"):
            raise RuntimeError(f"komo_driver {cmd}: {reply.get('error')}")
        return reply

    def close(self) -> list[str]:
        """Stop the driver; returns the files it left in its working directory (then removed)."""
        try:
            if self.proc.poll() is None:
                self.request("quit")
                self.proc.wait(timeout=10)
        finally:
            if self.proc.poll() is None:
                self.proc.kill()
            self.log.close()
            left = sorted(p.name for p in self.cwd.iterdir() if p.name != "driver.stderr")
            shutil.rmtree(self.cwd, ignore_errors=True)
        return left


def check_scene(robot: Robot, driver: KomoDriver, scene: dict[str, Any], proximity: ProximityModel,
                q_goal: FloatArray, rng: np.random.Generator, n: int = 8) -> dict[str, Any]:
    """palm_center and every pair's distance, rai vs Pinocchio + coal, at n random
    configurations (free coordinates uniform in the limits) and n points of the straight path."""
    free = free_dofs(robot)
    qs = []
    for _ in range(n):
        q = robot.home.copy()
        q[free] = rng.uniform(robot.lower[free], robot.upper[free])
        qs.append(q)
    qs += [(1 - s) * robot.home + s * q_goal for s in np.linspace(0, 1, n)]
    pairs = [n_.split("|") for n_ in proximity.names]
    reply = driver.request("check", qs=[q[free].tolist() for q in qs], frames=[FRAME], pairs=pairs)
    if reply["joints"] != scene["joints"]:
        raise RuntimeError(f"rai joint order {reply['joints']} != ours {scene['joints']}")
    pos_err = max(float(np.linalg.norm(np.array(p[0]) - frame_position(robot, q)))
                  for q, p in zip(qs, reply["positions"]))
    ours = np.array([proximity.distances(q) for q in qs])
    theirs = np.array(reply["distances"])
    # Separated pairs must agree. Penetrating ones differ by design: rai's distance is that of
    # the shapes' cores minus their sphere-swept radius, so it saturates at -radius once a
    # capsule's segment reaches the box, and a box-box penetration reads 0.
    apart = ours > 0
    dist_err = float(np.max(np.abs(theirs - ours)[apart]))
    ok = pos_err < 1e-6 and dist_err < 1e-6
    if not ok:
        raise RuntimeError(f"rai scene disagrees with Pinocchio: {FRAME} {pos_err:.2e} m, "
                           f"separated pairs' distances {dist_err:.2e} m")
    inside = ~apart
    return {"configurations": len(qs), "palm_center_max_error_m": pos_err,
            "separated_pairs_checked": int(apart.sum()), "distance_max_error_m": dist_err,
            "penetrating_pairs": int(inside.sum()),
            "penetrating_max_difference_m": float(np.max(np.abs(theirs - ours)[inside]))
            if inside.any() else 0.0, "ok": ok}


# --- the planners ------------------------------------------------------------------------

def full_trajectory(robot: Robot, path_free: FloatArray) -> FloatArray:
    """KOMO's path (T, free dofs) -> (T + 1, nv) with knot 0 = home and the hand at home."""
    free = free_dofs(robot)
    X = np.tile(robot.home, (len(path_free) + 1, 1))
    X[1:, free] = path_free
    return X


def plan_ours(robot: Robot, T: int, obstacles: ProximityModel, formulation: str) -> dict[str, Any]:
    t0 = time.perf_counter()
    problem = uagrasp_problem(robot, T, obstacles, formulation)
    solver = GaussNewton()
    evaluate, count = problem.evaluate, [0]

    def counted(X: FloatArray) -> Any:  # the evaluations, for the time breakdown
        count[0] += 1
        return evaluate(X)

    problem.evaluate = counted  # type: ignore[method-assign]
    t1, c1 = time.perf_counter(), time.process_time()
    res = solver.solve(problem)
    t2, c2 = time.perf_counter(), time.process_time()
    return {"trajectory": res.trajectory, "setup_s": t1 - t0, "solve_s": t2 - t1,
            "solve_cpu_s": c2 - c1,
            "info": {"status": str(getattr(res.status, "value", res.status)),
                     "iterations": res.n_iterations,
                     "rejected": sum(not lg.accepted for lg in res.iterations), "cost": res.cost,
                     "evaluations": count[0], "solve_ms": 1e3 * (t2 - t1),
                     "violation": float(getattr(res, "violation", 0.0)),
                     "qp_ms": 1e3 * sum(lg.qp_time for lg in res.iterations),
                     "eval_ms": 1e3 * sum(lg.eval_time for lg in res.iterations),
                     "qp_statuses": sorted({str(lg.qp_status) for lg in res.iterations})}}


def komo_request(robot: Robot, T: int, pairs: list[list[str]]) -> dict[str, Any]:
    return {"T": T, "frame": FRAME, "target": list(TARGET), "margin": MARGIN, "pairs": pairs,
            "home": robot.home[free_dofs(robot)].tolist(), "scales": KOMO_SCALES}


def verify_komo(robot: Robot, driver: KomoDriver, T: int, pairs: list[list[str]],
                path: FloatArray) -> dict[str, Any]:
    """KOMO's start is home exactly, its sos cost at ``path`` (T + 1, nv) is sum dq^2, its
    bounds are our joint limits; raises if not."""
    free = free_dofs(robot)
    reply = driver.request("verify", **komo_request(robot, T, pairs), path=path[1:, free].tolist())
    checks = {"start_max_deviation_rad": reply["start_max_deviation"],
              "control_cost": reply["sos"], "sum_dq2": reply["sum_dq2"],
              "bounds_are_limits": bool(np.allclose(reply["bounds_lower"], robot.lower[free])
                                        and np.allclose(reply["bounds_upper"], robot.upper[free]))}
    if (checks["start_max_deviation_rad"] > 0 or not checks["bounds_are_limits"]
            or abs(reply["sos"] - reply["sum_dq2"]) > 1e-9 * max(1.0, reply["sum_dq2"])):
        raise RuntimeError(f"KOMO's problem is not the common one: {checks}")
    return checks


def plan_komo(robot: Robot, driver: KomoDriver, T: int, pairs: list[list[str]],
              options: dict[str, Any] | None = None) -> dict[str, Any]:
    free = free_dofs(robot)
    reply = driver.request("solve", **komo_request(robot, T, pairs), options=options or {})
    path = np.asarray(reply["path"], dtype=float)
    if path.shape != (T, len(free)):
        raise RuntimeError(f"KOMO returned a path of shape {path.shape}, expected {(T, len(free))}")
    return {"trajectory": full_trajectory(robot, path), "setup_s": reply["setup_s"],
            "solve_s": reply["solve_s"], "solve_cpu_s": reply["solve_cpu_s"], "info": reply["ret"]}


# --- the run -----------------------------------------------------------------------------

def quality_dict(q: Quality) -> dict[str, Any]:
    return dict(q.__dict__)


def compare(ours: dict[str, Any], komo: dict[str, Any]) -> dict[str, Any]:
    """The issue's targets for one of our formulations against KOMO at one T."""
    qo, qk = ours["quality"], komo["quality"]
    ratio = ours["plan_ms"] / komo["plan_ms"]
    checks = {
        "plan_time_ratio": ratio,
        "plan_cpu_ratio": ours["plan_cpu_ms"] / komo["plan_cpu_ms"],
        "time": ratio <= TARGETS["time_ratio_max"],
        "reach_error": qo["reach_error"] <= qk["reach_error"],
        "clearance_knots": qo["clearance_knots"] >= qk["clearance_knots"],
        "clearance_between": qo["clearance_between"] >= qk["clearance_between"],
        "limits": qo["limit_violation"] <= qk["limit_violation"],
        "sum_dq2": qo["sum_dq2"] <= TARGETS["sum_dq2_ratio_max"] * qk["sum_dq2"],
        "sum_dq2_ratio": qo["sum_dq2"] / qk["sum_dq2"],
    }
    checks["all"] = all(v for k, v in checks.items() if isinstance(v, bool))
    return checks


def summarise(runs: list[dict[str, Any]], quality: Quality) -> dict[str, Any]:
    solve = [1e3 * r["solve_s"] for r in runs]
    cpu = [1e3 * r["solve_cpu_s"] for r in runs]
    setup = [1e3 * r["setup_s"] for r in runs]
    first = runs[0]["trajectory"]
    spread = max(float(np.max(np.abs(r["trajectory"] - first))) for r in runs)
    steps = np.linalg.norm(np.diff(runs[-1]["trajectory"], axis=0), axis=1)
    return {"plan_ms": median(solve), "plan_ms_min": min(solve), "plan_ms_max": max(solve),
            "plan_cpu_ms": median(cpu), "setup_ms": median(setup), "repeats": len(runs),
            "info": runs[-1]["info"],
            "repeat_spread_rad": spread, "quality": quality_dict(quality),
            # A plan stuck near its first damped step moves only its last knots.
            "idle_segments": int(np.sum(steps < 1e-3)),
            "step_norms_rad": steps.round(6).tolist()}


def provenance(komo_hello: dict[str, Any], komo_version: str) -> dict[str, Any]:
    versions = {}
    for pkg in ("numpy", "scipy", "pin", "coal", "proxsuite", "qpsolvers"):
        try:
            versions[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            versions[pkg] = None
    versions["robotic (KOMO venv)"] = komo_version
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True,
                            text=True, cwd=HERE, check=False).stdout.strip()
    return {"date": datetime.now(timezone.utc).isoformat(timespec="seconds"), "commit": commit,
            "python": platform.python_version(), "machine": platform.machine(),
            "cpus": os.cpu_count(), "load_average": list(os.getloadavg()),
            "OPENBLAS_NUM_THREADS": os.environ.get("OPENBLAS_NUM_THREADS"),
            "komo_compiled": komo_hello.get("compiled"), "versions": versions}


def mm(x: float) -> str:
    return f"{1e3 * x:.2f} mm"


def table(results: dict[str, Any]) -> str:
    head = ("| T | planner | plan ms (CPU) | reach err | clearance at knots | between knots "
            "(bound) | limits | sum dq^2 |")
    lines = [head, "|" + "---|" * 8]
    for per in results.values():
        for planner, r in per["planners"].items():
            q = r["quality"]
            lines.append(f"| {per['T']} | {planner} | "
                         f"{r['plan_ms']:.0f} ({r['plan_cpu_ms']:.0f}) | "
                         f"{1e3 * q['reach_error']:.3f} mm | "
                         f"{mm(q['clearance_knots'])} | {mm(q['clearance_between'])} "
                         f"({mm(q['clearance_bound'])}) | {q['limit_violation']:.1e} | "
                         f"{q['sum_dq2']:.4f} |")
    return "\n".join(lines)


def breakdown(per: dict[str, Any]) -> list[str]:
    """Where each planner's time goes (the last timed plan's log): evaluations (kinematics,
    distances, residuals and Jacobians of every term at every knot), QP solves and the rest
    (assembly, relaxation, merit bookkeeping); KOMO's evaluations from its solver's count."""
    komo = per["planners"]["KOMO"]
    k_evals = int(komo["info"].get("evals", 0) or 0)
    lines = []
    for name, r in per["planners"].items():
        info = r["info"]
        if not name.startswith("uagrasp") or "eval_ms" not in info:
            continue
        evals = int(info.get("evaluations", 0) or 0)
        # The same plan's own time (the log is the last timed plan's), not the median.
        plan, ev, qp = info.get("solve_ms", r["plan_ms"]), info["eval_ms"], info["qp_ms"]
        each = f", {ev / evals:.2f} ms each" if evals else ""
        lines.append(f"T={per['T']} {name}: {plan:.0f} ms, {info['iterations']} iterations, "
                     f"{evals} evaluations {ev:.0f} ms{each}; QPs {qp:.0f} ms; the rest "
                     f"{max(plan - ev - qp, 0.0):.0f} ms; its evaluations alone are "
                     f"{ev / komo['plan_ms']:.2f} x KOMO's whole plan")
    if k_evals:
        lines.append(f"T={per['T']} KOMO: {k_evals} evaluations in {komo['plan_ms']:.0f} ms "
                     f"({komo['plan_ms'] / k_evals:.2f} ms per evaluation with its Newton step)")
    return lines


def main(argv: list[str] | None = None) -> dict[str, Any]:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--repeats", type=int, default=7,
                        help="timed plans per planner and T (>= 3)")
    parser.add_argument("--quick", action="store_true",
                        help="T = 20 only, 2 repeats, no tight KOMO run")
    parser.add_argument("--formulations", default="auto",
                        help="comma list of ours: penalty, constrained, constrained-swept "
                             "(auto: every one this taskspace supports)")
    parser.add_argument("--komo-scale", type=float, default=KOMO_SCALES["reach"],
                        help="scale of KOMO's eq and ineq objectives (10, its tutorials' value, "
                             "was its fastest here; 1 is slower and closer to the optimum)")
    parser.add_argument("--out", type=Path, default=OUT)
    args = parser.parse_args(argv)
    if not (np.isfinite(args.komo_scale) and args.komo_scale > 0):
        parser.error("--komo-scale must be a positive number")
    KOMO_SCALES.update(reach=args.komo_scale, collision=args.komo_scale)
    knots = (20,) if args.quick else KNOTS
    repeats = 2 if args.quick else max(args.repeats, 3)
    available = {"penalty": True, "constrained": constrained_available(),
                 "constrained-swept": swept_available()}
    formulations = ([f for f in FORMULATIONS if available[f]] if args.formulations == "auto"
                    else args.formulations.split(","))

    t_start = time.perf_counter()
    python = ensure_komo_venv()
    probe = "import importlib.metadata as m; print(m.version('robotic'))"
    komo_version = subprocess.run([str(python), "-c", probe], capture_output=True, text=True,
                                  check=True).stdout.strip()
    robot = Robot()
    table_obj = default_table()
    q_goal = nearest_ik(robot)
    box, box_info = place_box(robot, table_obj, q_goal)
    obstacles = ProximityModel(robot, [table_obj, box])
    scene = rai_scene(robot, [table_obj, box])
    pairs = [[b, o.name] for o in (table_obj, box) for b in scene["bodies"]]
    if [f"{a}|{b}" for a, b in pairs] != list(obstacles.names):
        raise RuntimeError("KOMO's pairs and ours differ")
    print(f"[bench_komo] box at {np.round(box_info['center'], 4).tolist()}, blocking depth "
          f"{mm(box_info['blocking_depth_m'])}", file=sys.stderr, flush=True)

    driver = KomoDriver(python)
    results: dict[str, Any] = {}
    try:
        driver.request("scene", scene=scene)
        scene_check = check_scene(robot, driver, scene, obstacles, q_goal, np.random.default_rng(0))
        straight = {}
        for T in knots:
            X = np.linspace(robot.home, q_goal, T + 1)
            straight[T] = evaluate_trajectory(robot, obstacles, X)
            komo_checks = verify_komo(robot, driver, T, pairs, X)
            planners: dict[str, Any] = {
                f"uagrasp {f}": (lambda T=T, f=f: plan_ours(robot, T, obstacles, f))
                for f in formulations}
            planners["KOMO"] = lambda T=T: plan_komo(robot, driver, T, pairs)
            runs: dict[str, list[dict[str, Any]]] = {k: [] for k in planners}
            for plan in planners.values():
                plan()  # warm-up
            names = list(planners)
            for r in range(repeats):
                for k in (names if r % 2 == 0 else names[::-1]):
                    runs[k].append(planners[k]())
            per = {k: summarise(v, evaluate_trajectory(robot, obstacles, v[-1]["trajectory"]))
                   for k, v in runs.items()}
            if not args.quick:
                tight = plan_komo(robot, driver, T, pairs, KOMO_TIGHT)
                per["KOMO tight (reference)"] = summarise(
                    [tight], evaluate_trajectory(robot, obstacles, tight["trajectory"]))
            results[f"T={T}"] = {
                "T": T, "planners": per,
                "straight_path": quality_dict(straight[T]), "komo_checks": komo_checks,
                "targets": {f: compare(per[f"uagrasp {f}"], per["KOMO"]) for f in formulations},
            }
            print(f"[bench_komo] T={T} done at {time.perf_counter() - t_start:.0f} s",
                  file=sys.stderr, flush=True)
    finally:
        left = driver.close()

    for per in results.values():
        per["breakdown"] = breakdown(per)
    report = {
        "benchmark": "bench_komo",
        "problem": {"robot": robot.name, "frozen": [robot.dof_names[k] for k in robot.hand_dofs],
                    "frame": FRAME, "target": list(TARGET), "margin_m": MARGIN,
                    "obstacles": ["table", "box"], "box": box_info, "cost": "sum |q_t+1 - q_t|^2",
                    "knots": list(knots), "pairs": len(pairs)},
        "settings": {"uagrasp_precision": PRECISION, "uagrasp_frozen_metric": FROZEN_METRIC,
                     "komo_scales": KOMO_SCALES, "komo_control_scale": "1/sqrt(T)",
                     "komo_solver": ("NLP_Solver defaults (augmented Lagrangian, "
                                     "stopTolerance 1e-2)"),
                     "komo_tight": KOMO_TIGHT, "substeps": SUBSTEPS, "repeats": repeats,
                     "formulations": formulations},
        "notes": [("plan_ms: medians over repeats after one warm-up; planners alternate within "
                   "a repeat, the order flips each repeat; KOMO timed inside its process around "
                   "NLP_Solver.solve; setup_ms: building the problem (ours) / KOMO + objectives"),
                  ("clearance_between: min over 49 interior samples per segment; "
                   "clearance_bound: certified lower bound over the continuous path (Quality)"),
                  ("targets: plan time <= 0.5 x KOMO's, reach error <= KOMO's, clearances >= "
                   "KOMO's, limit violation <= KOMO's, sum dq^2 <= 1.1 x KOMO's")],
        "komo": {"process_start_ms": 1e3 * driver.start_s,
                 "import_ms": 1e3 * driver.hello["import_s"],
                 "venv": str(KOMO_VENV), "left_in_working_dir": left},
        "scene_check": scene_check, "results": results,
        "total_seconds": time.perf_counter() - t_start,
        "provenance": provenance(driver.hello, komo_version),
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(report, indent=2, default=float) + "\n")
    print(table(results))
    for case, per in results.items():
        for f, c in per["targets"].items():
            flags = ", ".join(f"{k} {'yes' if v else 'NO'}"
                              for k, v in c.items() if isinstance(v, bool))
            print(f"{case} uagrasp {f} vs KOMO: time ratio {c['plan_time_ratio']:.2f} "
                  f"(CPU {c['plan_cpu_ratio']:.2f}), "
                  f"sum dq^2 ratio {c['sum_dq2_ratio']:.2f}; {flags}")
    for per in results.values():
        for line in per["breakdown"]:
            print(line)
    print(f"KOMO process start {1e3 * driver.start_s:.0f} ms "
          f"(import {1e3 * driver.hello['import_s']:.0f} ms); "
          f"box blocking depth {mm(box_info['blocking_depth_m'])}; wrote {args.out}")
    return report


if __name__ == "__main__":
    main()
