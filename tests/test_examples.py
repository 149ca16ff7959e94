"""Every script in examples/ runs as it is, in its quick mode, and does what its docs say.

Each example's ``main(quick=True, ...)`` is called in this process (the scripts' own folder on
sys.path, as when run from the command line) and its results are checked; one script is also
run as a subprocess with ``--quick``, as a reader would run it.
"""

from __future__ import annotations

import importlib.util
import subprocess
import sys
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
CHECKED = {"task_variable", "constraints", "controller", "robot_toml", "recording", "dask_sweep",
           "grasp_holds", "on_your_robot"}


def _load(name: str) -> ModuleType:
    if str(EXAMPLES) not in sys.path:
        sys.path.insert(0, str(EXAMPLES))  # as `python examples/x.py` puts its folder first
    spec = importlib.util.spec_from_file_location(name, EXAMPLES / f"{name}.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module  # dataclasses resolve their annotations through it
    spec.loader.exec_module(module)
    return module


def test_every_example_is_checked_here() -> None:
    found = {p.stem for p in EXAMPLES.glob("*.py")}
    assert found == CHECKED, f"examples without a test, or tests of missing ones: {found ^ CHECKED}"


def test_task_variable_example_reaches_its_target() -> None:
    from uagrasp.robot import Kinematics

    example = _load("task_variable")
    robot, plan = example.main(quick=True)
    state = Kinematics(robot).state(plan.trajectory[-1])
    reached = state.positions[state.index("palm_center")]
    assert plan.status == "converged"
    assert np.linalg.norm(reached - np.array(example.TARGET)) < 5e-3
    assert np.all(plan.trajectory >= robot.lower - 1e-9)
    assert np.all(plan.trajectory <= robot.upper + 1e-9)


def test_constraints_example_holds_its_constraints() -> None:
    """The reach equality and the height and clearance inequalities hold at every knot of the
    plan, and the frozen hand never moved."""
    from uagrasp.robot import Kinematics

    example = _load("constraints")
    robot, obstacles, plan = example.main(quick=True)
    assert plan.converged and plan.meets_constraints is True
    kin = Kinematics(robot)
    for q in plan.trajectory[1:]:
        state = kin.state(q)
        assert state.positions[state.index("palm_center"), 2] >= example.MIN_HEIGHT - 1e-6
        assert obstacles.distances(q).min() >= example.CLEARANCE - 1e-6
    reached = kin.state(plan.trajectory[-1]).positions[kin.frame_names.index("palm_center")]
    assert np.linalg.norm(reached - np.array(example.GOAL)) < 1e-5
    hand = [i for i, name in enumerate(robot.dof_names) if name.startswith("sdh_")]
    np.testing.assert_array_equal(plan.trajectory[:, hand],
                                  np.tile(robot.home[hand], (len(plan.trajectory), 1)))


def test_controller_example_runs_without_touching_the_loop() -> None:
    from uagrasp.experiments.loop import controller_names

    episode = _load("controller").main(quick=True)
    assert episode.controller == "fingers" and len(episode.records) == 2
    assert all(np.isfinite(r.v_star) for r in episode.records)  # it set variance targets
    assert "fingers" in controller_names()


def test_grasp_holds_example_lift_tests_every_grasp() -> None:
    """Every grasp's record carries its outcome, and its trace the lift test that gave it: a
    grasp that held kept the object within the bounds, one that did not, outside them."""
    episode = _load("grasp_holds").main(quick=True)
    assert len(episode.records) == 3
    for r, trace in zip(episode.records, episode.traces):
        assert r.lifted in (0, 1) and r.force_closure in (0, 1) and r.ferrari_canny >= 0
        lift = trace.outcome.lift
        assert bool(r.lifted) == lift.lifted
        inside = lift.displacement <= 0.02 and lift.rotation <= 15 and lift.clearance >= 0.01
        assert inside == lift.lifted


def test_robot_toml_example_runs_the_robot_of_its_file(tmp_path: Path) -> None:
    robot, episode = _load("robot_toml").main(quick=True, out=tmp_path)
    assert (tmp_path / "my_panda.toml").is_file()
    assert robot.nq == 9 and robot.hand.fingertips == ("left_tip", "right_tip")
    assert len(episode.records) == 1
    assert np.all(np.isfinite([r.eps for r in episode.records]))


def test_on_your_robot_example_plans_checks_and_times_a_grasp(tmp_path: Path) -> None:
    """The tutorial's plan is safe, starts at the stated home, its trajectory (every joint)
    keeps the limits, and the worked check stops at the table."""
    import json

    from uagrasp.robot.timing import actuated_joints, joint_limits

    planner, plan, path = _load("on_your_robot").main(quick=True, out=tmp_path)
    assert plan.safe and plan.meets_constraints is True
    np.testing.assert_array_equal(plan.knots[0], planner.start_posture("top_down"))
    data = json.loads(path.read_text())
    assert data["joint_names"] == [j[0] for j in actuated_joints(planner.robot)]
    times = np.array([p["time_from_start"] for p in data["points"]])
    assert np.all(np.diff(times) > 0)
    lim = joint_limits(planner.robot)
    assert np.all(np.abs([p["velocities"] for p in data["points"]]) <= lim.joint_velocity + 1e-9)
    assert (tmp_path / "plan.csv").is_file()


@pytest.mark.slow
def test_recording_example_writes_a_page_and_two_pictures(tmp_path: Path) -> None:
    from uagrasp.experiments.recording import read_recording

    paths = _load("recording").main(quick=True, out=tmp_path)
    assert set(paths) == {"html", "fig3", "still"}
    for kind in ("fig3", "still"):
        assert paths[kind].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", kind
    contents = read_recording(paths["html"])
    assert len(contents.timeline["grasps"]) == 2


@pytest.mark.slow
def test_dask_sweep_example_runs_on_dask_and_reports(tmp_path: Path) -> None:
    pytest.importorskip("distributed")
    result = _load("dask_sweep").main(quick=True, out=tmp_path)
    assert result.ok and result.finished == 4 and result.executor.startswith("dask")
    rows = (tmp_path / "results.csv").read_text().splitlines()
    assert len(rows) == 1 + 4  # header + 2 samples x 2 controllers x 1 grasp
    assert (tmp_path / "summary.md").is_file()


def test_an_example_runs_from_the_command_line(tmp_path: Path) -> None:
    done = subprocess.run([sys.executable, str(EXAMPLES / "constraints.py"), "--quick"],
                          capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert "converged, meets its constraints True" in done.stdout
