"""Sensing with the tactile pads only (issue 33): settings, the loop's observations, the report.

The episodes are real ones (the SDH, profile "best", the naive controller, 2 grasps; about a
third of a second each): what experiments.sensing made of their contacts is checked against
the contacts themselves (Episode.traces), the belief's GP and the records.
"""

from __future__ import annotations

import csv
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from uagrasp.errors import ConfigError, InputError
from uagrasp.experiments.belief import make_belief
from uagrasp.experiments.controllers import controller
from uagrasp.experiments.loop import Episode, GraspLoop, run_episode
from uagrasp.experiments.rollout import Touched
from uagrasp.experiments.scenes import sample_scene
from uagrasp.experiments.sensing import Observed, Sensing
from uagrasp.experiments.sensing_report import sensing_md, sensing_rows
from uagrasp.experiments.settings import (
    Settings,
    build_settings,
    load_settings,
    profile_settings,
)
from uagrasp.robot.homes import robot_at_home
from uagrasp.robot.model import SDH_PADS, Robot
from uagrasp.robot.presets import load_robot
from uagrasp.robot.sim import Motion
from uagrasp.robot.tactile import robot_pads, swept_points

SDH_PAD_NAMES = {p[0] for p in SDH_PADS}
FAST_METRICS = {"resolution": 16, "surface_samples": 100}  # the loop does not read them
SAMPLES = (0, 2)  # with seed 0: sample 0's contacts mostly miss the pads, sample 2's hit them


@pytest.fixture(scope="module")
def robot() -> Robot:
    return load_robot("schunk_sdh")


def sensing_settings(grasps: int = 2, loop: dict[str, Any] | None = None,
                     **sensing: Any) -> Settings:
    return build_settings({"loop": {"grasps": grasps, **(loop or {})},
                           "metrics": FAST_METRICS, "sensing": sensing},
                          profile_settings("best"))


def scene_of(settings: Settings, robot: Robot, sample: int) -> Any:
    return sample_scene(settings.scene, sample, 0,
                        robot=robot_at_home(robot, settings.loop.home))


_EPISODES: dict[tuple[Any, ...], Episode] = {}


def episode(robot: Robot, sample: int, model: tuple[str, ...] = ("body",),
            unsensed: str = "stop") -> Episode:
    """One real 2-grasp episode of naive (cached: several tests read the same one)."""
    key = (sample, model, unsensed)
    if key not in _EPISODES:
        s = sensing_settings(model=list(model), unsensed=unsensed)
        _EPISODES[key] = run_episode(s, scene_of(s, robot, sample), "naive", seed=0,
                                     robot=robot, keep_traces=True)
    return _EPISODES[key]


def touched_of(settings: Settings, robot: Robot, sample: int) -> tuple[GraspLoop, Touched]:
    """A real grasp's Touched: the loop's first plan played and closed."""
    scene = scene_of(settings, robot, sample)
    run = GraspLoop(settings, scene, controller("naive", settings), 0,
                    robot_at_home(robot, settings.loop.home))
    touched = run.close(run.play(run.plan(1)))
    return run, touched


# --- settings ----------------------------------------------------------------------------------
def test_sensing_settings_from_overrides() -> None:
    assert load_settings().sensing.model == ("body",)
    assert load_settings(None, ["sensing.model=pads"]).sensing.model == ("pads",)
    assert load_settings(None, ["sensing.model=[pads]"]).sensing.model == ("pads",)
    links = load_settings(None, ["sensing.model=[sdh_palm, sdh_f1_distal_link]"]).sensing
    assert links.model == ("sdh_palm", "sdh_f1_distal_link")
    s = load_settings(None, ["sensing.unsensed=wrench+free", "sensing.taxel_pitch=0.005",
                             "sensing.free_per_grasp=3"]).sensing
    assert (s.unsensed, s.taxel_pitch, s.free_per_grasp) == ("wrench+free", 0.005, 3)
    assert build_settings({"sensing": {"model": ["pads"]}}).sensing.model == ("pads",)


@pytest.mark.parametrize("override, key", [
    ("sensing.model=[pads, body]", "sensing.model"),
    ("sensing.model=[body, sdh_palm]", "sensing.model"),
    ("sensing.model=[]", "sensing.model"),
    ("sensing.unsensed=x", "sensing.unsensed"),
    ("sensing.unsensed=free+wrench", "sensing.unsensed"),
    ("sensing.taxel_pitch=-0.001", "sensing.taxel_pitch"),
    ("sensing.taxel_pitch=0", "sensing.taxel_pitch"),
    ("sensing.pad_angle=95", "sensing.pad_angle"),
    ("sensing.pad_point_noise_std=-1e-3", "sensing.pad_point_noise_std"),
    ("sensing.free_per_grasp=-1", "sensing.free_per_grasp"),
    ("sensing.free_spacing=0", "sensing.free_spacing"),
    ("sensing.wrench_force=0", "sensing.wrench_force"),
])
def test_bad_sensing_values_name_their_key(override: str, key: str) -> None:
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        load_settings(None, [override])


def test_bad_sensing_values_in_a_table_name_their_key() -> None:
    with pytest.raises(ConfigError, match=r"sensing\.model"):
        build_settings({"sensing": {"model": ["pads", "body"]}})
    with pytest.raises(ConfigError, match=r"sensing\.unsensed"):
        build_settings({"sensing": {"unsensed": "x"}})
    with pytest.raises(ConfigError, match=r"sensing\.taxel_pitch"):
        build_settings({"sensing": {"taxel_pitch": -0.001}})
    with pytest.raises(ConfigError, match=r"sensing\.modle"):
        build_settings({"sensing": {"modle": ["pads"]}})


def test_the_pads_profile_is_best_on_the_pads() -> None:
    pads, best = profile_settings("pads"), profile_settings("best")
    assert pads.sensing.model == ("pads",) and pads.sensing.unsensed == "wrench"
    assert best.sensing.model == ("body",) and profile_settings("paper").sensing.model == (
        "body",)
    a, b = pads.to_dict(), best.to_dict()
    assert {k: v for k, v in a.items() if k != "sensing"} == {
        k: v for k, v in b.items() if k != "sensing"}


def test_sensing_refuses_a_link_the_robot_lacks(robot: Robot) -> None:
    s = load_settings(None, ["sensing.model=[sdh_palm, sdh_plam]"])
    with pytest.raises(InputError, match="'sdh_plam'"):
        Sensing(s, robot)


# --- the loop's observations -------------------------------------------------------------------
def _object_contacts(ep: Episode) -> list[int]:
    return [sum(c.observation for c in t.contacts) for t in ep.traces]


def test_under_body_every_object_contact_is_sensed(robot: Robot) -> None:
    total = 0
    for sample in SAMPLES:
        ep = episode(robot, sample)
        for r, n in zip(ep.records, _object_contacts(ep)):
            assert r.sensed_contacts == n and r.unsensed_contacts == 0
            assert r.n_observations == n
            assert r.pads_touched is None and r.localised_contacts is None
            assert r.free_points is None
            row = r.row()
            assert "pads_touched" not in row and "localised_contacts" not in row
            total += n
    assert total > 0


@pytest.mark.parametrize("unsensed", ["stop", "wrench", "free", "wrench+free"])
def test_under_pads_contacts_split_into_sensed_and_unsensed(robot: Robot,
                                                            unsensed: str) -> None:
    per_grasp = sensing_settings().sensing.free_per_grasp
    body_of_joint: dict[int, set[str]] = {}
    for b in robot.bodies:
        body_of_joint.setdefault(b.joint_id, set()).add(b.name)
    pad_bodies = {p.name: body_of_joint[p.joint_id] for p in robot_pads(robot)}
    sensed = missed = localised = 0
    for sample in SAMPLES:
        ep = episode(robot, sample, ("pads",), unsensed)
        for r, trace, n in zip(ep.records, ep.traces, _object_contacts(ep)):
            assert r.sensed_contacts + r.unsensed_contacts == n
            pads = [p for p in (r.pads_touched or "").split(";") if p]
            assert r.pads_touched is not None
            assert set(pads) <= SDH_PAD_NAMES and len(pads) == r.sensed_contacts
            touching = {c.body for c in trace.contacts if c.observation}
            assert all(pad_bodies[p] & touching for p in pads)  # its phalanx touched
            if "wrench" in unsensed:
                assert 0 <= r.localised_contacts <= r.unsensed_contacts
                assert r.n_observations == r.sensed_contacts + r.localised_contacts
                localised += r.localised_contacts
            else:
                assert r.localised_contacts is None
                assert r.n_observations == r.sensed_contacts
            if "free" in unsensed:
                assert 0 <= r.free_points <= per_grasp
            else:
                assert r.free_points is None
            sensed += r.sensed_contacts
            missed += r.unsensed_contacts
    assert sensed > 0 and missed > 0  # both kinds happened
    if "wrench" in unsensed:
        assert localised > 0


def test_body_replays_the_papers_update(robot: Robot) -> None:
    """Under "body" the observations are the contacts' own sensed points and normals with the
    belief's default noise, drawing nothing: the loop before issue 33 (its contact sensor
    noisy here, so that the sensed points are not the true ones)."""
    settings = sensing_settings(loop={"point_noise_std": 0.002, "normal_noise_std": 0.05})
    run, touched = touched_of(settings, robot, 0)
    contacts = touched.observations
    assert contacts
    assert all(not np.array_equal(c.point, c.true_point) for c in contacts)
    rng = np.random.default_rng(11)
    state = rng.bit_generator.state
    seen = run.sensing.observe(touched, run.gp, rng)
    assert rng.bit_generator.state == state
    np.testing.assert_array_equal(seen.points, np.array([c.point for c in contacts]))
    np.testing.assert_array_equal(seen.normals, np.array([c.normal for c in contacts]))
    assert seen.value_noise_std is None and seen.gradient_noise_std is None
    assert (seen.sensed, seen.unsensed, seen.localised) == (len(contacts), 0, 0)
    assert seen.sensors == [c.body for c in contacts]
    assert len(seen.free_points) == 0 and len(seen.free_values) == 0
    # added to a GP it is the paper's gp.add(points, normals)
    a, b = run.gp.copy(), run.gp.copy()
    seen.add_to(a)
    b.add(np.array([c.point for c in contacts]), np.array([c.normal for c in contacts]))
    oa, ob = a.observations, b.observations
    for field in ("points", "normals", "value_noise_std", "gradient_noise_std", "values"):
        np.testing.assert_array_equal(getattr(oa, field), getattr(ob, field))
    # and the loop's update adds exactly those
    n_before = len(run.belief.touches)
    run.update(touched)
    np.testing.assert_array_equal(run.belief.touches[n_before:], seen.points)
    obs = run.gp.observations
    for c in contacts:
        k = int(np.flatnonzero(np.all(obs.points == c.point, axis=1))[0])
        assert obs.value_noise_std[k] == run.gp.value_noise_std
        np.testing.assert_allclose(obs.normals[k], c.normal, atol=1e-12)


def test_pads_observe_noisy_readings_with_the_pads_noise(robot: Robot) -> None:
    settings = sensing_settings(model=["pads"], unsensed="wrench")
    run, touched = touched_of(settings, robot, 2)
    exact = run.sensing.observe(touched, run.gp, None)
    again = run.sensing.observe(touched, run.gp, None)
    np.testing.assert_array_equal(exact.points, again.points)  # None: exact, as imagined
    assert exact.sensed > 0
    a = run.sensing.observe(touched, run.gp, np.random.default_rng(4))
    b = run.sensing.observe(touched, run.gp, np.random.default_rng(4))
    np.testing.assert_array_equal(a.points, b.points)
    assert a.sensed == exact.sensed and a.sensors == exact.sensors
    assert not np.array_equal(a.points[: a.sensed], exact.points[: exact.sensed])
    n = a.sensed
    s = settings.sensing
    np.testing.assert_array_equal(a.value_noise_std[:n], run.gp.value_noise_std)
    np.testing.assert_array_equal(a.gradient_noise_std[:n], run.gp.gradient_noise_std)
    np.testing.assert_array_equal(a.value_noise_std[n:], s.wrench_value_noise_std)
    np.testing.assert_array_equal(a.gradient_noise_std[n:], s.wrench_gradient_noise_std)
    assert len(a.points) == a.sensed + a.localised
    assert run.sensing.columns(a) == {"sensed_contacts": a.sensed,
                                      "unsensed_contacts": a.unsensed,
                                      "pads_touched": ";".join(sorted(a.sensors)),
                                      "localised_contacts": a.localised}


def test_the_records_columns_per_model(robot: Robot) -> None:
    seen = Observed(np.zeros((3, 3)), np.zeros((3, 3)), sensed=3, unsensed=2,
                    sensors=["thumb_tip", "f1_tip", "f1_tip"], localised=1,
                    free_points=np.zeros((4, 3)), free_values=np.ones(4))
    body = Sensing(sensing_settings(), robot)
    assert body.columns(seen) == {"sensed_contacts": 3, "unsensed_contacts": 2}
    pads = Sensing(sensing_settings(model=["pads"], unsensed="wrench+free"), robot)
    assert pads.columns(seen) == {"sensed_contacts": 3, "unsensed_contacts": 2,
                                  "pads_touched": "f1_tip;f1_tip;thumb_tip",  # one a contact
                                  "localised_contacts": 1, "free_points": 4}
    stop = Sensing(sensing_settings(model=["pads"]), robot)
    assert set(stop.columns(seen)) == {"sensed_contacts", "unsensed_contacts", "pads_touched"}


def test_free_space_goes_into_the_gp_but_not_into_the_touches(robot: Robot) -> None:
    """The loop's steps by hand (run_episode's order) under pads + "free": the swept points
    are value-only rows of the GP, never touches; the records say as many."""
    settings = sensing_settings(model=["pads"], unsensed="free")
    sample = 2
    run = GraspLoop(settings, scene_of(settings, robot, sample),
                    controller("naive", settings), 0, robot_at_home(robot, settings.loop.home))
    recorded = episode(robot, sample, ("pads",), "free").records
    free_total = 0
    for g in (1, 2):
        touched = run.close(run.play(run.plan(g)))
        n_obs = len(run.gp.observations.points)
        touches = run.belief.touches.copy()
        seen, _, _ = run.update(touched)
        m = len(seen.free_points)
        assert m <= settings.sensing.free_per_grasp
        assert m == recorded[g - 1].free_points  # the same run as run_episode's
        obs = run.gp.observations
        new = slice(n_obs, None)
        assert int(np.sum(~obs.surface[new])) == m
        if m:
            assert not obs.surface[-m:].any() and obs.surface[n_obs:-m].all()
            np.testing.assert_array_equal(obs.points[-m:], seen.free_points)
            np.testing.assert_array_equal(obs.values[-m:], seen.free_values)
            np.testing.assert_allclose(obs.value_noise_std[-m:],
                                       settings.sensing.free_value_noise_std)
            assert np.all(seen.free_values > 0)
        np.testing.assert_array_equal(run.belief.touches, np.vstack([touches, seen.points]))
        free_total += m
        run.backw(touched)
    assert free_total > 0
    ep = episode(robot, sample, ("pads",), "free")
    assert int(np.sum(~ep.belief.observations.surface)) == sum(r.free_points
                                                                for r in ep.records)


# --- _free_space ---------------------------------------------------------------------------------
def _sweep(robot: Robot) -> Touched:
    """A hand-made grasp: the arm moving at home while the fingers flex, then closing."""
    home = robot_at_home(robot, "top_down").home
    mid = home.copy()
    mid[robot.joint_dof("j7")] += 0.3
    for finger in robot.finger_dofs:
        mid[list(finger)] = 0.3
    closed = mid.copy()
    for finger in robot.finger_dofs:
        closed[list(finger)] = 0.7
    path = np.array([home, mid])
    closing = np.array([mid, closed])
    return Touched(Motion(path, mid, (), 1.0, 0), [], closing, False, 0.0)


@pytest.mark.parametrize("per_grasp, spacing, margin", [(8, 0.02, 0.05), (3, 0.02, 0.05),
                                                        (100, 0.01, 0.2), (100, 0.03, 0.0),
                                                        (0, 0.02, 0.05)])
def test_free_space_picks_spaced_contradicted_points(robot: Robot, per_grasp: int,
                                                     spacing: float, margin: float) -> None:
    settings = sensing_settings(model=["pads"], unsensed="free", free_per_grasp=per_grasp,
                                free_spacing=spacing, free_margin=margin)
    sensing = Sensing(settings, robot)
    touched = _sweep(robot)
    points, depth = swept_points(robot, np.vstack([touched.motion.path, touched.closing]),
                                 spacing)
    # a belief whose surface runs through the sweep: a contact at a swept point, facing up
    gp = make_belief(settings)
    anchor = points[len(points) // 2]
    gp.add(anchor[None], np.array([[0.0, 0.0, 1.0]]))
    psi = gp.query_mean(points)
    excess = psi - depth
    near = excess < margin
    assert near.any() and not near.all()  # the case selects
    chosen, values = sensing._free_space(touched, gp)
    assert chosen.shape == (len(values), 3)
    assert len(chosen) <= per_grasp
    if per_grasp == 0:
        assert len(chosen) == 0
        return
    assert len(chosen) > 0
    index = [int(np.flatnonzero(np.all(points == x, axis=1))[0]) for x in chosen]
    assert all(near[i] for i in index)  # psi < depth + free_margin there
    gaps = np.linalg.norm(chosen[:, None] - chosen[None], axis=-1)
    assert np.all(gaps[~np.eye(len(chosen), dtype=bool)] >= spacing)
    np.testing.assert_allclose(values, np.maximum(gp.query_mean(chosen), depth[index]),
                               atol=1e-12)
    # the most contradicted first
    assert excess[index[0]] == excess.min()
    assert np.all(np.diff(excess[index]) >= 0)
    if len(chosen) < per_grasp:  # not capped: every near point is within spacing of one
        d = np.linalg.norm(points[near][:, None] - chosen[None], axis=-1).min(axis=1)
        assert np.all(d < spacing + 1e-12)
    if margin == 0.0:  # only where the belief breaks the sweep: f = the depth
        np.testing.assert_allclose(values, depth[index], atol=1e-12)


def test_free_space_is_empty_far_from_the_belief(robot: Robot) -> None:
    settings = sensing_settings(model=["pads"], unsensed="free")
    gp = make_belief(settings)
    gp.add(np.array([[5.0, 5.0, 5.0]]), np.array([[0.0, 0.0, 1.0]]))  # psi ~ prior (1) here
    chosen, values = Sensing(settings, robot)._free_space(_sweep(robot), gp)
    assert chosen.shape == (0, 3) and values.shape == (0,)


def test_observed_adds_free_points_as_values(robot: Robot) -> None:
    settings = sensing_settings()
    gp = make_belief(settings)
    seen = Observed(np.array([[0.0, 0.0, 0.1]]), np.array([[0.0, 0.0, 1.0]]),
                    free_points=np.array([[0.0, 0.0, 0.2], [0.05, 0.0, 0.2]]),
                    free_values=np.array([0.1, 0.12]), free_noise_std=0.03)
    seen.add_to(gp)
    obs = gp.observations
    assert obs.surface.tolist() == [True, False, False]
    np.testing.assert_allclose(obs.values, [0.0, 0.1, 0.12])
    np.testing.assert_allclose(obs.value_noise_std[1:], 0.03)


# --- the report ----------------------------------------------------------------------------------
def _write(path: Path, rows: list[dict[str, Any]]) -> Path:
    fields = list(dict.fromkeys(k for r in rows for k in r))
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=fields)
        w.writeheader()
        w.writerows(rows)
    return path


ROWS = [
    {"sample": 0, "controller": "naive", "grasp": 1, "eps": 0.1, "sensed_contacts": 2,
     "unsensed_contacts": 1, "pads_touched": "f1_tip;thumb_tip", "localised_contacts": 1,
     "free_points": 3},
    {"sample": 0, "controller": "naive", "grasp": 2, "eps": 0.1, "sensed_contacts": 1,
     "unsensed_contacts": 2, "pads_touched": "f1_tip", "localised_contacts": 2,
     "free_points": 5},
    {"sample": 0, "controller": "explore", "grasp": 1, "eps": 0.1, "sensed_contacts": 0,
     "unsensed_contacts": 3, "pads_touched": "", "localised_contacts": 2, "free_points": 0},
    {"sample": 0, "controller": "explore", "grasp": 2, "eps": 0.1, "sensed_contacts": 3,
     "unsensed_contacts": 0, "pads_touched": "f1_proximal_pad;f2_tip;thumb_tip",
     "localised_contacts": 0, "free_points": 6},
]


def test_sensing_md_says_where_the_pads_touched(tmp_path: Path) -> None:
    path = _write(tmp_path / "results.csv", ROWS)
    rows = {r["controller"]: r for r in sensing_rows(path)}
    assert (rows["naive"]["grasps"], rows["naive"]["sensed"], rows["naive"]["unsensed"],
            rows["naive"]["localised"], rows["naive"]["free"]) == (2, 3, 3, 3, 8)
    assert dict(rows["naive"]["pads"]) == {"f1_tip": 2, "thumb_tip": 1}
    assert dict(rows["explore"]["pads"]) == {"f1_proximal_pad": 1, "f2_tip": 1, "thumb_tip": 1}
    lines = sensing_md(path)
    assert lines[0] == "## Where the pads touched"
    assert "| explore | 2 | 1.50 (50%) | 1.50 | 2 of 3 | 3.00 |" in lines
    assert "| naive | 2 | 1.50 (50%) | 1.50 | 3 of 3 | 4.00 |" in lines
    assert "| controller | f1_proximal_pad | f1_tip | f2_tip | thumb_tip |" in lines
    assert "| explore | 33% | 0% | 33% | 33% |" in lines
    assert "| naive | 0% | 67% | 0% | 33% |" in lines
    assert lines.index("| explore | 33% | 0% | 33% | 33% |") > lines.index(
        "| naive | 2 | 1.50 (50%) | 1.50 | 3 of 3 | 4.00 |")  # the pads' table comes second


def test_sensing_md_without_wrench_or_free_columns(tmp_path: Path) -> None:
    rows = [{k: v for k, v in r.items() if k not in ("localised_contacts", "free_points")}
            for r in ROWS if r["controller"] == "naive"]
    lines = sensing_md(_write(tmp_path / "results.csv", rows))
    assert "| naive | 2 | 1.50 (50%) | 1.50 | - | - |" in lines


def test_sensing_md_is_empty_without_the_columns(tmp_path: Path) -> None:
    rows = [{k: v for k, v in r.items() if k not in ("pads_touched",)} for r in ROWS]
    assert sensing_md(_write(tmp_path / "results.csv", rows)) == []
    plain = [{"sample": 0, "controller": "naive", "grasp": 1, "eps": 0.1}]
    assert sensing_md(_write(tmp_path / "plain.csv", plain)) == []
    assert sensing_md(tmp_path / "missing.csv") == []
    assert sensing_rows(tmp_path / "missing.csv") == []


def test_sensing_md_of_real_records(robot: Robot, tmp_path: Path) -> None:
    """The records' own columns (GraspRecord.row) make the section; "body" runs make none."""
    rows = [{"sample": s, "controller": "naive", **r.row()}
            for s in SAMPLES for r in episode(robot, s, ("pads",), "wrench").records]
    (row,) = sensing_rows(_write(tmp_path / "results.csv", rows))
    records = [r for s in SAMPLES for r in episode(robot, s, ("pads",), "wrench").records]
    assert row["grasps"] == len(records)
    assert row["sensed"] == sum(r.sensed_contacts for r in records)
    assert row["localised"] == sum(r.localised_contacts for r in records)
    assert row["free"] is None
    assert sum(row["pads"].values()) == row["sensed"] and set(row["pads"]) <= SDH_PAD_NAMES
    body = [{"sample": s, "controller": "naive", **r.row()}
            for s in SAMPLES for r in episode(robot, s).records]
    assert sensing_md(_write(tmp_path / "body.csv", body)) == []


def test_free_space_under_body_adds_values_and_replays_the_contacts(robot: Robot) -> None:
    """sensing.unsensed "free" under "body": every contact as the paper's update, and the
    swept free space too (the sweep does not depend on where the robot senses)."""
    s = sensing_settings(unsensed="free")
    run, touched = touched_of(s, robot, 0)
    seen = run.sensing.observe(touched, run.gp, None)
    contacts = touched.observations
    np.testing.assert_array_equal(seen.points, np.array([c.point for c in contacts]).reshape(-1, 3))
    assert seen.value_noise_std is None and len(seen.free_points) <= s.sensing.free_per_grasp
    assert set(run.sensing.columns(seen)) == {"sensed_contacts", "unsensed_contacts",
                                              "free_points"}


@pytest.mark.parametrize("model, unsensed", [(("body",), "stop"), (("pads",), "wrench"),
                                             (("pads",), "wrench+free")])
def test_recordings_rebuild_the_belief_of_every_sensing_model(robot: Robot, model: tuple,
                                                              unsensed: str) -> None:
    """The recordings' belief, rebuilt from the traces' observations (support feet of
    profile best's table support, localised and free-space rows among them), ends at the
    run's final belief; a record that miscounts its contacts is refused."""
    import dataclasses

    from uagrasp.errors import InputError
    from uagrasp.experiments.recording.beliefs import belief_meshes

    ep = episode(robot, 1, model, unsensed)
    rebuilt = list(_beliefs(ep))[-1]
    x = ep.belief.observations.points
    np.testing.assert_allclose(rebuilt.query_mean(x), ep.belief.query_mean(x), atol=1e-9)
    assert len(belief_meshes(ep, resolution=12, max_faces=None)) == len(ep.traces)
    bad = dataclasses.replace(ep, records=[
        dataclasses.replace(r, sensed_contacts=r.sensed_contacts + 1) for r in ep.records])
    with pytest.raises(InputError, match="surface observations"):
        belief_meshes(bad, resolution=12, max_faces=None)


def _beliefs(ep: Episode) -> Any:
    from uagrasp.experiments.recording import beliefs

    return beliefs._per_grasp_beliefs(ep)
