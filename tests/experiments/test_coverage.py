"""Issue 23's diagnosis and studies: coverage on analytic shapes, the table support of the
belief, the oracle, the profiles, and the report's tables on results with known answers."""

from __future__ import annotations

import csv
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from uagrasp.errors import ConfigError
from uagrasp.experiments.coverage import COVER_RADIUS, SurfaceProbe
from uagrasp.experiments.diagnosis import coverage_rows
from uagrasp.experiments.report import oracle_gap_rows
from uagrasp.experiments.results import load_results
from uagrasp.experiments.settings import Settings, load_settings, profile_names, profile_settings
from uagrasp.experiments.store import RECORD_FIELDS, TIMING_FIELDS
from uagrasp.robot.world import Box, WorldObject, pose

# The big box of the paper experiment, standing on the table at z = 0.69, 0.66 m in front of
# the robot's base (which is at the world origin).
SIZE = np.array([0.16, 0.14, 0.12])
BOX = WorldObject("big", Box(tuple(SIZE)), pose((0.0, -0.66, 0.69 + SIZE[2] / 2)))


@pytest.fixture(scope="module")
def probe() -> SurfaceProbe:
    return SurfaceProbe.of(BOX, base_xy=(0.0, 0.0), seed=3)


def test_height_fraction_and_faces(probe: SurfaceProbe) -> None:
    pts = np.array([[0.0, -0.66, 0.69], [0.0, -0.66, 0.75], [0.08, -0.66, 0.81]])
    assert np.allclose(probe.height_fraction(pts), [0.0, 0.5, 1.0])
    # The base is at +y of the box: a normal toward +y faces the robot ("near"), -y is "far";
    # the robot looks along -y, so its right hand is world -x.
    normals = np.array([[0, 0, 1], [0, 0, -1], [0, 1, 0], [0, -1, 0], [1, 0, 0], [-1, 0, 0],
                        [0.6, 0.8, 0.0]])
    assert probe.faces(normals) == ["top", "bottom", "near", "far", "left", "right", "near"]


def test_coverage_is_the_covered_share_of_the_exposed_surface(probe: SurfaceProbe) -> None:
    """One touch in the middle of the top face covers a disc of radius 3 cm; the exposed area
    is the top and the four walls (the bottom stands on the table)."""
    assert probe.coverage(np.zeros((0, 3))) == 0.0
    exposed = SIZE[0] * SIZE[1] + 2 * (SIZE[0] + SIZE[1]) * SIZE[2]
    expect = math.pi * COVER_RADIUS ** 2 / exposed
    got = probe.coverage(np.array([[0.0, -0.66, 0.81]]))
    # binomial sampling error of 2000 samples is ~0.004 at this share
    assert abs(got - expect) < 0.015 and got > 0
    # no sample is on the bottom face, and a touch on the table under the box covers none of
    # the walls' upper parts: the whole surface is covered only by touches everywhere
    assert np.all(probe.exposed[:, 2] > 0.69 - 1e-9)
    assert probe.coverage(probe.exposed[::5]) == 1.0


def test_record_fields(probe: SurfaceProbe) -> None:
    pts = np.array([[0.0, -0.73, 0.70], [0.0, -0.66, 0.81]])
    nrm = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, 1.0]])
    rec = probe.record(pts, nrm, pts)
    assert rec["low_contacts"] == 1 and rec["far_contacts"] == 1
    assert rec["faces"] == "far;top" and rec["heights"] == "0.083;1.000"
    assert 0 < rec["coverage"] < 0.2


def test_table_support_carries_a_wall_down_to_the_table() -> None:
    """With belief.table_support a touch high on a wall gives a support observation at the
    wall's foot, 1 cm above the table, with the touch's horizontal normal: just inside the
    wall near the table the belief then reads inside (psi < 0), without it outside. A touch on
    the top face adds none, and neither does a second touch within 2 cm of the first's foot."""
    from uagrasp.experiments.belief import SUPPORT_FOOT, Belief
    from uagrasp.experiments.scenes import sample_scene

    plain = load_settings(None, ["scene.objects=['big']"])
    scene = sample_scene(plain.scene, 0)
    table = float(scene.table.bounds()[1, 2])
    n = np.array([[0.6, 0.8, 0.0]])  # a wall's outward normal
    touch = np.array([[0.0, -0.6, table + 0.10]])
    inside = touch - 0.02 * n
    inside[0, 2] = table + 0.02
    psi = {}
    for support in (False, True):
        s = replace(plain, belief=replace(plain.belief, table_support=support))
        run = Belief(s, table, scene.initial_point, scene.initial_normal)
        n0, k0 = len(run.gp.observations.points), len(run.support)
        run.add(touch, n)
        obs = run.gp.observations
        if support:
            assert len(run.support) == k0 + 1 and len(obs.points) == n0 + 2
            np.testing.assert_allclose(run.support[-1], [0.0, -0.6, table + SUPPORT_FOOT])
            np.testing.assert_allclose(np.asarray(obs.normals)[-1], n[0])
            k = len(run.support)
            run.add(touch + [0.005, 0.0, -0.03], n)  # its foot is 5 mm away
            run.add(touch + [0.05, 0.0, 0.0], np.array([[0.0, 0.0, 1.0]]))  # the top
            assert len(run.support) == k
        else:
            assert len(obs.points) == n0 + 1 and not run.support
        psi[support] = float(run.gp.query(inside).mean[0])
    assert psi[False] > 0 > psi[True]


def test_the_oracle_is_no_worse_than_the_plain_plan() -> None:
    """At the first grasp the oracle's candidates include the plain plan, which is naive's:
    its eps can only be lower or equal (eps is a volume measure, the same computation)."""
    from uagrasp.experiments.loop import run_episode
    from uagrasp.experiments.scenes import sample_scene

    s = load_settings(None, ["loop.grasps=1", "scene.objects=['big']"])
    scene = sample_scene(s.scene, 2)
    naive = run_episode(s, scene, "naive", seed=0)
    oracle = run_episode(s, scene, "oracle", seed=0)
    assert oracle.records[0].candidates == 4
    assert oracle.records[0].eps <= naive.records[0].eps + 1e-9
    # the trial plays left nothing behind: one initial observation plus this grasp's
    assert oracle.belief is not None
    assert len(oracle.belief.observations.points) == 1 + oracle.records[0].n_observations


def test_removed_settings_are_refused_by_name(tmp_path: Path) -> None:
    for key in ("loop.candidates=2", "scene.lift=0.05", "planner.self_swept=1",
                "loop.approaches=['top', 'front']", "planner.tips_height_precision=300"):
        with pytest.raises(ConfigError, match=f"{key.split('=')[0]}: removed"):
            load_settings(None, [key])
    # An experiment's config.toml written before a removal holds the removed keys at the value
    # that did nothing: it still reads, as the runs it describes; any other value is refused.
    old = tmp_path / "config.toml"
    old.write_text('[loop]\ngrasps = 3\napproaches = ["top"]\ngrasp_height = [0.15, 0.6]\n'
                   "[planner]\ntips_height_precision = 0.0\n[scene]\nlift = 0.0\n")
    assert load_settings(old).loop.grasps == 3
    old.write_text('[loop]\napproaches = ["top", "front"]\n')
    with pytest.raises(ConfigError, match="loop.approaches: removed"):
        load_settings(old)


def test_profiles() -> None:
    assert profile_names()[0] == "paper" and "best" in profile_names()
    assert profile_settings("paper") == Settings()
    best = profile_settings("best")
    assert best != Settings() and best.belief.table_support
    with pytest.raises(ConfigError, match="'fastest'"):
        profile_settings("fastest")


def test_profile_on_the_command_line(tmp_path: Path) -> None:
    from uagrasp.experiments.cli import main

    out = tmp_path / "run"
    code = main(["run", "--profile", "best", "--object", "small", "--controller", "naive",
                 "--grasps", "1", "--out", str(out)])
    assert code == 0
    assert "table_support = true" in (out / "config.toml").read_text()
    assert main(["run", "--profile", "nope", "--grasps", "1", "--out", str(tmp_path / "x")]) == 2


def _write(path: Path, eps: dict[str, list[float]]) -> None:
    """results.csv of 3 samples x the given controllers x 2 grasps, eps per controller."""
    columns = ["sample", "object", "controller", *RECORD_FIELDS, *TIMING_FIELDS]
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=columns)
        w.writeheader()
        for s in range(3):
            for c, values in eps.items():
                for g in (1, 2):
                    row = {k: 0 for k in columns}
                    row.update(sample=s, object="big", controller=c, grasp=g,
                               eps=values[s] + (0.1 if g == 1 else 0.0), omega=0.01,
                               bodies="", plan_status="converged", faces="top;far" if g == 2
                               else "", heights="", n_observations=2 if g == 2 else 0,
                               low_contacts=1 if g == 2 else 0, coverage=0.1 * g)
                    w.writerow(row)


def test_oracle_gap_and_coverage_tables(tmp_path: Path) -> None:
    path = tmp_path / "results.csv"
    _write(path, {"naive-bias": [0.6, 0.6, 0.6], "explore": [0.5, 0.5, 0.5],
                  "oracle": [0.2, 0.2, 0.2]})
    rows = {r["controller"]: r for r in oracle_gap_rows(load_results(path), grasps=(2,))}
    assert rows["naive-bias"]["gap closed @2"] == pytest.approx(0.0)
    assert rows["explore"]["gap closed @2"] == pytest.approx(0.25)
    assert rows["oracle"]["gap closed @2"] == pytest.approx(1.0)
    cover = {r["controller"]: r for r in coverage_rows(path, grasps=(1, 2))}
    assert cover["explore"]["lower half"] == pytest.approx(0.5)
    assert cover["explore"]["top"] == cover["explore"]["far"] == pytest.approx(0.5)
    assert cover["explore"]["coverage @1"] == pytest.approx(0.1)
    assert cover["explore"]["coverage @2"] == pytest.approx(0.2)
    assert oracle_gap_rows(load_results(path).__class__(**{
        **load_results(path).__dict__, "controllers": ["naive-bias", "explore"]})) == []
