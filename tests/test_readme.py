"""The README's worked example (a user-defined task variable) must run and reach its target."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

README = Path(__file__).resolve().parents[1] / "README.md"


def _run_example(marker: str) -> dict:
    """Run the README's first Python block that contains ``marker``; returns its names."""
    blocks = re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.DOTALL)
    examples = [b for b in blocks if marker in b]
    assert examples, f"README.md has no example with {marker!r}"
    namespace: dict = {}
    exec(compile(examples[0], "README.md", "exec"), namespace)
    return namespace


def test_readme_task_variable_example_runs_and_converges() -> None:
    namespace = _run_example("GaussNewton().solve")
    plan, robot = namespace["plan"], namespace["robot"]
    from uagrasp.robot import Kinematics

    state = Kinematics(robot).state(plan.trajectory[-1])
    reached = state.positions[state.index("palm_center")]
    assert np.linalg.norm(reached - np.array([0.05, -0.6, 0.8])) < 5e-3
    assert (np.all(plan.trajectory >= robot.lower - 1e-9)
            and np.all(plan.trajectory <= robot.upper + 1e-9))


def test_readme_constrained_example_holds_its_constraints() -> None:
    """The constrained continuation: the reach equality and the height and clearance
    inequalities hold at the plan, and the frozen hand never moved."""
    blocks = re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.DOTALL)
    examples = [b for b in blocks if "GaussNewton().solve" in b]
    assert len(examples) >= 2, "README.md has no constrained example"
    namespace: dict = {}
    for block in examples[:2]:
        exec(compile(block, "README.md", "exec"), namespace)
    plan, robot, obstacles = namespace["plan"], namespace["robot"], namespace["obstacles"]
    from uagrasp.robot import Kinematics

    assert plan.status == "converged" and plan.feasible
    kin = Kinematics(robot)
    for q in plan.trajectory[1:]:
        state = kin.state(q)
        assert state.positions[state.index("palm_center"), 2] >= 0.76 - 1e-6
        assert obstacles.distances(q).min() >= 0.03 - 1e-6
    reached = kin.state(plan.trajectory[-1]).positions[kin.frame_names.index("palm_center")]
    assert np.linalg.norm(reached - np.array([0.2, -0.7, 0.85])) < 1e-5
    np.testing.assert_array_equal(plan.trajectory[:, 7:], np.tile(robot.home[7:], (21, 1)))


def test_readme_controller_example_runs_without_touching_the_loop() -> None:
    episode = _run_example("register_controller")["episode"]
    assert episode.controller == "fingers" and len(episode.records) == 2
    assert all(np.isfinite(r.v_star) for r in episode.records)  # it set variance targets

    from uagrasp.experiments.loop import controller_names

    assert "fingers" in controller_names()


def test_readme_starts_with_the_two_make_commands() -> None:
    text = README.read_text()
    first_block = text.split("```sh\n", 1)[1].split("```", 1)[0]
    assert first_block.splitlines()[0].startswith("make demo")
    assert first_block.splitlines()[1].startswith("make test")


def test_readme_links_and_pictures_exist() -> None:
    """Every relative link or picture in README.md points at a file in the repository."""
    targets = re.findall(r"\]\(([^)#\s]+)\)", README.read_text())
    local = [t for t in targets if "://" not in t]
    assert local, "README.md links nothing local"
    missing = [t for t in local if not (README.parent / t).exists()]
    assert not missing, missing


def test_readme_top_level_api_imports() -> None:
    """The README's ``from uagrasp import ...`` line works, lazily (no subpackage on import)."""
    import subprocess
    import sys

    blocks = re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.DOTALL)
    line = next(b for b in blocks if b.startswith("from uagrasp import Robot"))
    code = ("import sys, uagrasp; assert 'uagrasp.robot' not in sys.modules; "
            "assert 'pinocchio' not in sys.modules\n" + line +
            "print(Robot, GPISP, TrajectoryProblem, GaussNewton, grasp_problem, run_episode)")
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120)
