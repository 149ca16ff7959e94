"""The Planner: a grasp from a belief, a robot and a workspace, with no scene and no truth.

Every preset plans in a workspace of its own (its table, an obstacle beside it) from a belief of
observations on a cylinder; nothing of the experiment (scenes, the truth, the loop) is imported.
The status is honest: a penalty plan has no constraint rows to meet (None, never "feasible"),
converged only when the solver converged, and safe only as its continuous check says.
"""

from __future__ import annotations

import subprocess
import sys
import textwrap

import numpy as np
import pytest

from uagrasp.errors import InputError
from uagrasp.experiments.planner import Planned, Planner
from uagrasp.gpisp import GPISP
from uagrasp.robot.homes import home_names, home_posture, robot_at_home
from uagrasp.robot.presets import PRESETS, load_robot
from uagrasp.robot.workspace import Workspace
from uagrasp.robot.world import Box, WorldObject, pose
from uagrasp.taskspace.grasp import GraspSettings

QUICK = GraspSettings(n_knots=8, grasp_knots=3, align_knots=4, variance_knots=3)


def cylinder_belief(centre: np.ndarray, radius: float = 0.03, height: float = 0.08) -> GPISP:
    """Observations (world frame) on the side and top of an upright cylinder standing at
    ``centre`` (its base centre, (3,))."""
    a = np.linspace(0.0, 2 * np.pi, 6, endpoint=False)
    side = np.c_[radius * np.cos(a), radius * np.sin(a), np.full(6, 0.5 * height)]
    pts = np.vstack([side, [[0.0, 0.0, height]]]) + centre
    nrm = np.vstack([np.c_[np.cos(a), np.sin(a), np.zeros(6)], [[0.0, 0.0, 1.0]]])
    gp = GPISP()
    gp.add(pts, nrm)
    return gp


def preset_workspace(name: str) -> tuple[Workspace, np.ndarray]:
    """The preset's table (its top and object region) with a box obstacle on its far corner,
    and the centre of the object region on the table top."""
    preset = PRESETS[name]
    centre = np.array([np.mean(preset.x_range), np.mean(preset.y_range), preset.table_top])
    crate = WorldObject("crate", Box((0.1, 0.1, 0.1)),
                        pose((0.45, -1.0, preset.table_top + 0.05)))
    return Workspace.with_table(top=preset.table_top, obstacles=(crate,)), centre


@pytest.mark.parametrize("name", sorted(PRESETS))
def test_every_preset_plans_from_a_belief_in_its_workspace(name: str) -> None:
    robot = robot_at_home(load_robot(name), "top_down")
    workspace, centre = preset_workspace(name)
    planner = Planner(robot, workspace, QUICK, max_iterations=4)
    gp = cylinder_belief(centre)
    v_star = planner.explore_target(gp)
    assert v_star >= QUICK.variance_floor
    n = len(robot.hand.fingertips)
    planned = planner.plan(gp, [v_star] * n)
    assert isinstance(planned, Planned)
    X = planned.plan.trajectory
    assert X.shape == (QUICK.n_knots + 1, robot.nq) and np.all(np.isfinite(X))
    np.testing.assert_array_equal(X[0], planner.start)
    assert planned.v_star == v_star
    # the obstacle is one of the planner's clearance pairs, and of the check's world
    assert "crate" in {o.name for o in planner.known_world.obstacles}
    assert planned.checked and planned.safe in (True, False)
    # honest: 4 iterations do not converge this problem, and a penalty plan has no rows
    assert planned.converged is (planned.plan.status == "converged")
    assert planned.meets_constraints is None
    if planned.safe is False:
        # cut where its check stopped: at play()'s tolerance the cut path touches nothing
        cut = planned.trajectory
        assert len(cut) <= len(X) and not workspace.world(robot, None).play(cut).contacts


def test_the_constraint_form_meets_its_rows_and_says_so() -> None:
    """With the clearances as constraint rows the plan reports whether it meets them."""
    robot = load_robot("schunk_sdh")
    workspace, centre = preset_workspace("schunk_sdh")
    settings = GraspSettings(n_knots=8, grasp_knots=3, align_knots=4, variance_knots=3,
                             collision_constraints=1)
    planned = Planner(robot, workspace, settings, max_iterations=4).plan(cylinder_belief(centre))
    assert planned.plan.constrained and planned.meets_constraints in (True, False)
    assert planned.meets_constraints is (planned.plan.violation <= 1e-6)


def test_a_plan_stopped_at_its_iteration_bound_never_reads_converged() -> None:
    robot = load_robot("schunk_sdh")
    workspace, centre = preset_workspace("schunk_sdh")
    planned = Planner(robot, workspace, QUICK, max_iterations=1).plan(cylinder_belief(centre))
    assert planned.plan.status == "max_iterations" and not planned.converged


def test_the_planner_module_reaches_no_scene_and_no_truth() -> None:
    """Imported alone, the planner loads none of the experiment's modules that know the
    truth (scenes, the truth, the loop, the rollout on the true world, the coverage)."""
    code = textwrap.dedent("""
        import sys
        import uagrasp.experiments.planner
        bad = [m for m in ("uagrasp.experiments.scenes", "uagrasp.experiments.truth",
                           "uagrasp.experiments.loop", "uagrasp.experiments.rollout",
                           "uagrasp.experiments.coverage") if m in sys.modules]
        print(bad)
    """)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True)
    assert out.stdout.strip() == "[]", out.stdout + out.stderr


def test_homes_come_from_the_robot() -> None:
    """Every preset has "top_down" and "urdf"; the Schunk's top_down is its preset's posture;
    a name a robot does not have is refused naming its homes."""
    schunk = load_robot("schunk_sdh")
    assert home_names(schunk) == ["top_down", "urdf"]
    q = home_posture(schunk, "top_down")
    assert q[schunk.joint_dof("j7")] == pytest.approx(1.760)
    np.testing.assert_array_equal(home_posture(schunk, "urdf"),
                                  np.clip(np.zeros(schunk.nq), schunk.lower, schunk.upper))
    panda = load_robot("panda")
    np.testing.assert_array_equal(home_posture(panda, "top_down"), panda.home)
    with pytest.raises(InputError, match=r"no home 'sideways'.*top_down"):
        home_posture(panda, "sideways")
    moved = robot_at_home(schunk, "top_down")
    np.testing.assert_array_equal(moved.home, q)
    assert moved.model is schunk.model and moved.preset is schunk.preset
    assert robot_at_home(moved, "top_down") is moved


def test_a_workspace_names_bad_input() -> None:
    with pytest.raises(InputError, match="contact_tolerance"):
        Workspace(contact_tolerance=0.2)
    with pytest.raises(InputError, match="WorldObject"):
        Workspace(obstacles=("crate",))  # type: ignore[arg-type]
    with pytest.raises(InputError, match="top"):
        Workspace.with_table(top=float("nan"))
    ws = Workspace.with_table(top=0.8, center=(0.1, -0.7), size=(0.6, 0.4), yaw=0.3)
    assert ws.table_top == pytest.approx(0.8)
