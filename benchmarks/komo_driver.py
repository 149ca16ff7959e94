"""KOMO's side of benchmarks/bench_komo.py: runs in KOMO's own venv (PyPI ``robotic``), never
in ours.

Started by bench_komo.py as a subprocess in a temporary working directory (importing robotic
writes ``z.log.global`` into the working directory). Talks line-delimited JSON: one request per
line on stdin, one reply per line on the file descriptor that was stdout when it started; rai's
own C++ prints are sent to stderr, so that they cannot corrupt the replies.

Requests ("cmd"):
    scene   {"scene": {...}}: builds the ry.Config (frames, hinge joints, capsules and boxes) from
            the description bench_komo.rai_scene() exports from our Pinocchio model.
    check   {"qs": [[...]], "frames": [...], "pairs": [[a, b], ...]}: frame positions and
            FS.distance of pairs at joint states (the kinematics and geometry cross-check).
    solve   {"T", "frame", "target", "margin", "pairs", "home", "scales", "options"}: builds
            the KOMO problem and solves it; only the solve is timed ("solve_s"), the setup is
            timed separately ("setup_s").
    verify  the same problem plus {"path"}: the solver's first iterate against home, the NLP's
            sum-of-squares part at ``path`` against its sum dq^2, the NLP's bounds.
    quit
"""

from __future__ import annotations

import json
import os
import sys
import time

_T_START = time.perf_counter()
# The replies go to the original stdout; fd 1 becomes stderr for rai's own prints.
_REPLY = os.fdopen(os.dup(1), "w", buffering=1)
os.dup2(2, 1)

import numpy as np
import robotic as ry

_IMPORT_S = time.perf_counter() - _T_START

_JOINTS = {"hingeX": ry.JT.hingeX, "hingeY": ry.JT.hingeY, "hingeZ": ry.JT.hingeZ}


def build_config(scene: dict) -> ry.Config:
    """The ry.Config of a scene: every frame is placed relative to its parent (4 x 4), joint
    frames carry a hinge about their own x, y or z axis, shapes are capsules [length, radius]
    along their local z or boxes [x, y, z]."""
    C = ry.Config()
    for f in scene["frames"]:
        frame = C.addFrame(f["name"], f.get("parent") or "")
        T = np.asarray(f["pose"], dtype=float)
        if f.get("parent"):
            frame.setRelativePosition(T[:3, 3]).setRelativeRotationMatrix(T[:3, :3])
        else:
            frame.setPosition(T[:3, 3]).setRotationMatrix(T[:3, :3])
        if f.get("joint"):
            frame.setJoint(_JOINTS[f["joint"]], np.asarray(f["limits"], dtype=float))
        shape = f.get("shape")
        if shape == "capsule":
            frame.setShape(ry.ST.capsule, [f["length"], f["radius"]])
        elif shape == "box":
            frame.setShape(ry.ST.box, list(f["size"]))
        elif shape is not None:
            raise ValueError(f"frame {f['name']}: unknown shape {shape!r}")
    return C


def check(C: ry.Config, req: dict) -> dict:
    positions, distances = [], []
    for q in req["qs"]:
        C.setJointState(np.asarray(q, dtype=float))
        positions.append([C.getFrame(f).getPosition().tolist() for f in req["frames"]])
        # FS.distance is the negative distance (rai's pairCollision_negScalar).
        distances.append([-float(C.eval(ry.FS.distance, list(p))[0][0]) for p in req["pairs"]])
    return {"positions": positions, "distances": distances, "joints": list(C.getJointNames())}


def build_komo(C: ry.Config, req: dict) -> tuple[ry.KOMO, np.ndarray]:
    """KOMO on the common problem: T slices after the fixed start (the config's joint state),
    order-1 control cost scaled to sum |q_t+1 - q_t|^2, reach as eq at the last slice, every
    (body, obstacle) pair's distance >= margin as ineq at every slice, joint limits as the NLP's
    bounds (KOMO adds them itself), every slice initialised at home. Returns KOMO and x0."""
    T = int(req["T"])
    home = np.asarray(req["home"], dtype=float)
    scales = req.get("scales", {})
    C.setJointState(home)
    komo = ry.KOMO(C, 1.0, T, 1, False)
    # The control objective's features are (q_t - q_t-1) / tau times sqrt(tau) (its time
    # integral) with tau = 1 / T: scale^2 T sum |dq|^2, so scale = 1 / sqrt(T) gives sum |dq|^2.
    komo.addControlObjective([], 1, 1.0 / np.sqrt(T))
    reach = float(scales.get("reach", 1e1))
    komo.addObjective([1.0], ry.FS.position, [req["frame"]], ry.OT.eq, [reach], req["target"])
    collision = float(scales.get("collision", 1e1))
    for a, b in req["pairs"]:
        # FS.distance is -d: ineq scale (-d - (-margin)) <= 0 is d >= margin.
        komo.addObjective([], ry.FS.distance, [a, b], ry.OT.ineq, [collision],
                          [-float(req["margin"])])
    komo.initWithConstant(home)
    return komo, np.tile(home, T)


def make_solver(komo: ry.KOMO, x0: np.ndarray, options: dict) -> ry.NLP_Solver:
    solver = ry.NLP_Solver(komo.nlp(), verbose=0)
    if options:
        solver.setOptions(**options)
    # The solver's own default start adds noise (KOMO's run_prepare(.01)): start exactly at x0.
    solver.setInitialization(x0)
    return solver


def solve(C: ry.Config, req: dict) -> dict:
    t0 = time.perf_counter()
    komo, x0 = build_komo(C, req)
    solver = make_solver(komo, x0, dict(req.get("options", {})))
    setup_s = time.perf_counter() - t0
    t1, c1 = time.perf_counter(), time.process_time()
    ret = solver.solve(0)
    solve_s, solve_cpu_s = time.perf_counter() - t1, time.process_time() - c1
    path = np.asarray(komo.getPath(), dtype=float)
    try:
        info = {k: (v if isinstance(v, (int, float, bool, str)) else str(v))
                for k, v in ret.dict().items() if k != "x"}
    except Exception as exc:
        info = {"error": repr(exc)}
    return {"path": path.tolist(), "setup_s": setup_s, "solve_s": solve_s,
            "solve_cpu_s": solve_cpu_s, "ret": info}


def verify(C: ry.Config, req: dict) -> dict:
    """What the benchmark relies on: the solver starts at x0 (its traced first iterate), the
    NLP's sos part at a given path equals that path's sum dq^2, and the NLP's bounds are the
    joint limits."""
    komo, x0 = build_komo(C, req)
    solver = make_solver(komo, x0, {})
    solver.setTracing(True, False, False, False)
    solver.solve(0)
    first = np.asarray(solver.getTrace_x(), dtype=float)[0]
    nlp = komo.nlp()
    path = np.asarray(req["path"], dtype=float)
    phi, _ = nlp.evaluate(path.ravel())
    sos = float(sum(p * p for p, ty in zip(np.asarray(phi), nlp.getTypes()) if ty == ry.OT.sos))
    full = np.vstack([np.asarray(req["home"], dtype=float), path])
    bounds = np.asarray(nlp.getBounds(), dtype=float)
    return {"start_max_deviation": float(np.max(np.abs(first - x0))),
            "sos": sos, "sum_dq2": float(np.sum(np.diff(full, axis=0) ** 2)),
            "bounds_lower": bounds[0, :full.shape[1]].tolist(),
            "bounds_upper": bounds[1, :full.shape[1]].tolist()}


def main() -> None:
    C = None
    _REPLY.write(json.dumps({"ready": True, "import_s": _IMPORT_S,
                             "robotic": getattr(ry, "__version__", None),
                             "compiled": ry.compiled() if hasattr(ry, "compiled") else None})
                 + "\n")
    for line in sys.stdin:
        if not line.strip():
            continue
        req = json.loads(line)
        try:
            cmd = req["cmd"]
            if cmd == "quit":
                _REPLY.write(json.dumps({"ok": True}) + "\n")
                break
            if cmd == "scene":
                C = build_config(req["scene"])
                reply = {"ok": True, "frames": len(C.getFrameNames()),
                         "joints": list(C.getJointNames())}
            elif cmd == "check":
                reply = {"ok": True, **check(C, req)}
            elif cmd == "solve":
                reply = {"ok": True, **solve(C, req)}
            elif cmd == "verify":
                reply = {"ok": True, **verify(C, req)}
            else:
                reply = {"ok": False, "error": f"unknown cmd {cmd!r}"}
        except Exception as exc:
            reply = {"ok": False, "error": f"{type(exc).__name__}: {exc}"}
        _REPLY.write(json.dumps(reply) + "\n")


if __name__ == "__main__":
    main()
