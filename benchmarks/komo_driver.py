"""KOMO's side of benchmarks/bench_komo.py: runs in KOMO's own venv (PyPI ``robotic``), never in ours.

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

import numpy as np  # noqa: E402
import robotic as ry  # noqa: E402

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


def solve(C: ry.Config, req: dict) -> dict:
    """KOMO on the common problem: T slices after the fixed start (the config's joint state),
    order-1 control cost scaled to sum |q_t+1 - q_t|^2, reach as eq at the last slice, every
    (body, obstacle) pair's distance >= margin as ineq at every slice, joint limits as the NLP's
    bounds (KOMO adds them itself), every slice initialised at home."""
    t0 = time.perf_counter()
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
        komo.addObjective([], ry.FS.distance, [a, b], ry.OT.ineq, [collision], [-float(req["margin"])])
    if req.get("joint_limits_feature"):
        komo.addObjective([], ry.FS.jointLimits, [], ry.OT.ineq)
    komo.initWithConstant(home)
    solver = ry.NLP_Solver(komo.nlp(), verbose=0)
    options = dict(req.get("options", {}))
    if options:
        solver.setOptions(**options)
    # The solver's own default start adds noise (KOMO's run_prepare(.01)): start exactly at home.
    x0 = np.tile(home, T)
    solver.setInitialization(x0)
    setup_s = time.perf_counter() - t0
    t1 = time.perf_counter()
    ret = solver.solve(0)
    solve_s = time.perf_counter() - t1
    path = np.asarray(komo.getPath(), dtype=float)
    info = {}
    try:
        info = {k: (v if isinstance(v, (int, float, bool, str)) else str(v))
                for k, v in ret.dict().items() if k != "x"}
    except Exception as exc:  # noqa: BLE001 - the report is informational only
        info = {"error": repr(exc)}
    return {"path": path.tolist(), "setup_s": setup_s, "solve_s": solve_s, "ret": info,
            "start_was_home": bool(np.allclose(x0, np.tile(home, T)))}


def main() -> None:
    C = None
    _REPLY.write(json.dumps({"ready": True, "import_s": _IMPORT_S,
                             "robotic": getattr(ry, "__version__", None),
                             "compiled": ry.compiled() if hasattr(ry, "compiled") else None}) + "\n")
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
            else:
                reply = {"ok": False, "error": f"unknown cmd {cmd!r}"}
        except Exception as exc:  # noqa: BLE001 - reported to the parent, which raises
            reply = {"ok": False, "error": f"{type(exc).__name__}: {exc}"}
        _REPLY.write(json.dumps(reply) + "\n")


if __name__ == "__main__":
    main()
