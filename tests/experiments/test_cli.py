"""Every ``uagrasp`` command through experiments.cli.main, on the real loop (tiny settings).

Bad input must exit with status 2 and a message naming the input, before any run starts.
"""

from __future__ import annotations

import importlib
import json
import sys
from pathlib import Path

import pytest
import trimesh
from experiment_helpers import CONTROLLERS, SAMPLES, TINY, measurements, tiny_cli

from uagrasp.experiments.cli import build_parser, main, resolve_settings
from uagrasp.experiments.store import ExperimentStore, RunKey


def _has_recording() -> bool:
    try:
        rec = importlib.import_module("uagrasp.experiments.recording")
    except ImportError:
        return False
    return callable(getattr(rec, "record_episode", None)) and \
        callable(getattr(rec, "fig3_picture", None))


@pytest.fixture(scope="module")
def meshes(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("meshes")
    box = trimesh.creation.box((0.06, 0.05, 0.07))
    box.export(d / "closed_box.stl")
    open_box = trimesh.Trimesh(box.vertices, box.faces[:-2], process=False)  # one side missing
    open_box.export(d / "open_box.stl")
    return {"closed": d / "closed_box.stl", "open": d / "open_box.stl"}


def test_experiment_in_process_and_report(reference_dir: Path, tmp_path: Path,
                                          capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "exp"
    code = main(["experiment", "--samples", str(SAMPLES), "--controllers", ",".join(CONTROLLERS),
                 "--workers", "0", "--seed", "0", "--out", str(out), "--no-progress",
                 *tiny_cli()])
    stdout = capsys.readouterr().out
    assert code == 0, stdout
    assert measurements(out / "results.csv") == measurements(reference_dir / "results.csv")
    for name in ("config.toml", "manifest.json", "summary.md", "paired_tests.csv",
                 "figures/fig4.png", "figures/fig4.svg", "figures/fig4a_eps.csv"):
        assert (out / name).is_file(), name
    assert "Headline checks" in stdout and "summary:" in stdout
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["command"][:2] == ["uagrasp", "experiment"]
    assert "--set" in manifest["command"] and TINY[0] in manifest["command"]

    (out / "summary.md").unlink()
    assert main(["report", str(out)]) == 0
    text = (out / "summary.md").read_text()
    assert "## Headline checks" in text and "explore vs naive" in text
    assert "figure:" in capsys.readouterr().out


def test_experiment_on_a_local_dask_cluster(reference_dir: Path, tmp_path: Path,
                                            capsys: pytest.CaptureFixture[str]) -> None:
    pytest.importorskip("distributed")
    out = tmp_path / "dask"
    code = main(["experiment", "--samples", str(SAMPLES), "--scheduler", "local", "--workers",
                 "2", "--controllers", ",".join(CONTROLLERS), "--out", str(out), "--no-progress",
                 "--no-report", *tiny_cli()])
    stdout = capsys.readouterr().out
    assert code == 0, stdout
    assert "dask (2 workers)" in stdout
    assert json.loads((out / "manifest.json").read_text())["executor"].startswith("dask")
    assert measurements(out / "results.csv") == measurements(reference_dir / "results.csv")


def test_dask_missing_is_a_clear_error(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                       capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.setitem(sys.modules, "distributed", None)  # import distributed -> ImportError
    code = main(["experiment", "--samples", "1", "--scheduler", "local", "--out",
                 str(tmp_path / "x"), "--no-progress", *tiny_cli()])
    assert code == 2
    assert "uagrasp[dask]" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()


def test_run_prints_the_sweeps_numbers(reference_dir: Path, tmp_path: Path,
                                       capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "run"
    assert main(["run", "--controller", "explore", "--sample", "1", "--out", str(out),
                 *tiny_cli()]) == 0
    lines = capsys.readouterr().out.splitlines()
    rows = [ln.split() for ln in lines if ln.strip()[:1].isdigit()]
    reference = ExperimentStore(reference_dir).read_run(RunKey(1, "explore"))
    assert reference is not None
    assert [int(r[0]) for r in rows] == [r["grasp"] for r in reference["records"]]
    for printed, rec in zip(rows, reference["records"]):
        assert float(printed[1]) == round(rec["eps"], 4)
        assert float(printed[2]) == round(rec["omega"], 5)
    record = ExperimentStore(out).read_run(RunKey(1, "explore"))
    assert record is not None

    def untimed(rows: list[dict]) -> list[dict]:
        return [{k: v for k, v in r.items() if not k.startswith("t_")} for r in rows]

    assert untimed(record["records"]) == untimed(reference["records"])


def test_demo_without_recording(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "demo"
    assert main(["demo", "--out", str(out), "--no-record", "--no-progress", *tiny_cli()]) == 0
    for c in CONTROLLERS:
        assert (out / "runs" / f"0_{c}.json").is_file()
    assert (out / "figures" / "fig4.png").is_file() and (out / "summary.md").is_file()
    assert not (out / "recordings").exists()
    stdout = capsys.readouterr().out
    assert "demo: samples 0..3 (4 pairs)" in stdout and "profile best" in stdout
    for c in CONTROLLERS:  # all four pairs: the first in this process, the others on a pool
        assert all((out / "runs" / f"{s}_{c}.json").is_file() for s in range(4))
        assert f"  {c:10s} eps " in stdout and "(mean of 4 samples)" in stdout
    assert (out / "figures" / "demo_and_full_run.png").read_bytes()[:4] == b"\x89PNG"


@pytest.mark.skipif(not _has_recording(), reason="experiments.recording has not landed yet")
def test_demo_with_recording(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "demo"
    assert main(["demo", "--out", str(out), "--no-progress", *tiny_cli()]) == 0
    for c in CONTROLLERS:
        html = (out / "recordings" / f"0_{c}.html").read_text()
        assert "<html" in html.lower()
        assert (out / "figures" / f"fig3_0_{c}.png").read_bytes()[:4] == b"\x89PNG"
    stdout = capsys.readouterr().out
    assert "recording:" in stdout and "picture:" in stdout


@pytest.mark.skipif(not _has_recording(), reason="experiments.recording has not landed yet")
def test_experiment_record_flag(tmp_path: Path) -> None:
    out = tmp_path / "rec"
    assert main(["experiment", "--samples", "1", "--controllers", "naive", "--workers", "0",
                 "--record", "--out", str(out), "--no-progress", "--no-report",
                 *tiny_cli()]) == 0
    assert "<html" in (out / "recordings" / "0_naive.html").read_text().lower()


def test_demo_defaults_to_six_grasps_unless_set() -> None:
    parser = build_parser()
    assert resolve_settings(parser.parse_args(["demo"]), 6).loop.grasps == 6
    assert resolve_settings(parser.parse_args(["demo", "--set", "loop.grasps=3"]), 6) \
        .loop.grasps == 3
    assert resolve_settings(parser.parse_args(["demo", "--grasps", "4"]), 6).loop.grasps == 4
    args = parser.parse_args(["experiment", "--object", "small", "--object", "big"])
    settings = resolve_settings(args)
    assert settings.scene.objects == ("small", "big") and settings.loop.grasps == 20
    assert args.samples == 200 and args.controllers == ["naive", "naive-bias", "explore"]


def test_objects(meshes: dict[str, Path], capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["objects"]) == 0
    out = capsys.readouterr().out
    for kind, ext in (("small", "0.060 x 0.060 x 0.080"), ("long", "0.250 x 0.050 x 0.060"),
                      ("big", "0.160 x 0.140 x 0.120")):
        line = next(ln for ln in out.splitlines() if ln.strip().startswith(kind))
        assert ext in line
    assert main(["objects", "--object", str(meshes["closed"])]) == 0
    assert "OK" in capsys.readouterr().out
    assert main(["objects", "--object", str(meshes["open"])]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and str(meshes["open"]) in err and "closed" in err


def test_doctor(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["doctor"]) == 0
    out = capsys.readouterr().out
    for what in ("numpy", "pin", "coal", "proxsuite", "import uagrasp.experiments.loop", "URDF",
                 "chromium", "all required checks passed"):
        assert what in out, what


@pytest.mark.parametrize("args,named", [
    (["--object", "teapot"], "unknown object 'teapot'"),
    (["--object", "OPEN"], "OPEN"),
    (["--set", "loop.no_such_key=1"], "loop.no_such_key"),
    (["--set", "loop.grasps=many"], "loop.grasps"),
    (["--set", "nosection.key=1"], "nosection"),
    (["--config", "BADCONFIG"], "loop.speed"),
    (["--config", "/no/such/config.toml"], "/no/such/config.toml"),
    (["--controllers", "naive,bogus"], "bogus"),
    (["--scheduler", "nonsense"], "nonsense"),
])
def test_bad_input_exits_2_naming_it(args: list[str], named: str, meshes: dict[str, Path],
                                     tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad_config = tmp_path / "bad.toml"
    bad_config.write_text("[loop]\nspeed = 3\n")
    args = [str(meshes["open"]) if a == "OPEN" else str(bad_config) if a == "BADCONFIG" else a
            for a in args]
    named = str(meshes["open"]) if named == "OPEN" else named
    out = tmp_path / "out"
    code = main(["experiment", "--samples", "1", "--workers", "0", "--out", str(out),
                 "--no-progress", *tiny_cli(), *args])
    err = capsys.readouterr().err
    assert code == 2
    assert err.startswith("error: ") and named in err and "Traceback" not in err
    assert not (out / "runs").exists(), "validated before any run"


def test_unwritable_output_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    out = blocker / "results"
    assert main(["experiment", "--samples", "1", "--workers", "0", "--out", str(out),
                 "--no-progress", *tiny_cli()]) == 2
    err = capsys.readouterr().err
    assert f"output directory {out} is not writable" in err


def test_argument_errors_exit_2(capsys: pytest.CaptureFixture[str]) -> None:
    for args, named in ((["experiment", "--samples", "0"], "--samples"),
                        (["experiment", "--grasps", "0"], "--grasps"),
                        (["experiment", "--workers", "-1"], "--workers"),
                        (["no-such-command"], "no-such-command")):
        with pytest.raises(SystemExit) as exc:
            main(args)
        assert exc.value.code == 2
        assert named in capsys.readouterr().err


def test_report_of_a_non_experiment_exits_2(tmp_path: Path,
                                            capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["report", str(tmp_path)]) == 2
    assert f"error: {tmp_path}: no results.csv" in capsys.readouterr().err


def test_the_experiment_compares_with_the_fair_baseline_by_default() -> None:
    args = build_parser().parse_args(["experiment"])
    assert args.controllers == ["naive", "naive-bias", "explore"]


@pytest.mark.parametrize("robot", ["panda", "panda_allegro"])
def test_experiment_on_another_robot_records_it(robot: str, tmp_path: Path) -> None:
    """--robot NAME runs the whole method on that robot: recorded in config.toml and the
    manifest, the scene's workspace from the preset, every run finished."""
    out = tmp_path / robot
    assert main(["experiment", "--robot", robot, "--samples", "1", "--workers", "1",
                 "--controllers", "naive,explore", "--no-progress", "--no-report",
                 "--out", str(out), *tiny_cli(2)]) == 0
    assert f'preset = "{robot}"' in (out / "config.toml").read_text()
    assert json.loads((out / "manifest.json").read_text())["robot"] == robot
    rows = measurements(out / "results.csv")
    assert len(rows) == 2 * 2 and all(r["bodies"] for r in rows)


@pytest.mark.parametrize("text,named", [
    ('name = "x"\nurdf = "nowhere.urdf"\n[hand]\n', "URDF file not found"),
    ('name = "x"\nurdf = "example-robot-data:panda_description/urdf/panda.urdf"\n[hand]\n'
     'fingertips = ["left_tip"]\n', "unknown frame 'left_tip'.*nearest"),
    ('name = "x"\nurdf = "x.urdf"\n', "missing key 'hand'"),
])
def test_a_bad_robot_file_exits_2_naming_it(text: str, named: str, tmp_path: Path,
                                            capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "robot.toml"
    path.write_text(text)
    assert main(["run", "--robot", str(path), *tiny_cli(1)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ")
    import re

    assert re.search(named, err), err
