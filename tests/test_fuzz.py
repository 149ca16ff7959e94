"""Property-based tests (hypothesis): settings, meshes and GP inputs either give a valid result or
raise our InputError / ConfigError naming the input, never any other exception.

A fixed, small example count per property keeps them within the CI budget, and derandomize
makes every run try the same examples (no flaky CI).
"""

from __future__ import annotations

import math
import string
from pathlib import Path

import numpy as np
import pytest
import trimesh

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from uagrasp.errors import ConfigError, InputError
from uagrasp.experiments.settings import (
    Settings,
    build_settings,
    load_settings,
    validate_settings,
)

FUZZ = settings(max_examples=60, deadline=None, derandomize=True,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])

KEYS = [f"{s}.{k}" for s, values in Settings().to_dict().items() for k in values]

scalars = st.one_of(
    st.booleans(), st.integers(min_value=-10**25, max_value=10**25),
    st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=12),
)
values = st.one_of(scalars, st.lists(scalars, max_size=4),
                   st.dictionaries(st.text(max_size=4), scalars, max_size=2))


def _named(exc: Exception, names: list[str]) -> bool:
    return any(n in str(exc) for n in names)


# --- settings -----------------------------------------------------------------------------
@FUZZ
@given(key=st.one_of(st.sampled_from(KEYS), st.text(max_size=20)),
       value=st.one_of(st.text(max_size=20), scalars.map(str)))
@example(key="loop.grasps", value="inf")
@example(key="loop.grasps", value="1e400")
@example(key="scene.x_range", value="[nan, 1]")
def test_set_overrides(key: str, value: str) -> None:
    try:
        s = load_settings(None, [f"{key}={value}"])
    except ConfigError as exc:
        assert _named(exc, [key.strip(), key.split(".")[0].strip(), "--set"]), str(exc)
    else:
        assert validate_settings(s) == s


@FUZZ
@given(data=st.dictionaries(
    st.one_of(st.sampled_from(["scene", "belief", "loop", "metrics", "planner"]),
              st.text(max_size=6)),
    st.one_of(st.dictionaries(st.one_of(st.sampled_from([k.split(".")[1] for k in KEYS]),
                                        st.text(max_size=6)), values, max_size=3), scalars),
    max_size=3))
def test_settings_mappings(data: dict) -> None:
    try:
        s = build_settings(data)
    except ConfigError as exc:
        assert _named(exc, [str(k) for k in data] + ["settings"]), str(exc)
    else:
        assert validate_settings(s) == s


@FUZZ
@given(text=st.one_of(st.text(max_size=80),
                      st.builds(lambda k, v: f"[{k.split('.')[0]}]\n{k.split('.')[1]} = {v}\n",
                                st.sampled_from(KEYS),
                                st.one_of(st.text(alphabet=string.printable, max_size=12),
                                          scalars.map(repr)))),
       raw=st.binary(max_size=8))
def test_toml_files(tmp_path_factory: pytest.TempPathFactory, text: str, raw: bytes) -> None:
    path = Path(tmp_path_factory.mktemp("toml")) / "c.toml"
    path.write_bytes(text.encode("utf-8", "surrogatepass") + raw)
    try:
        s = load_settings(path)
    except ConfigError as exc:
        assert str(path) in str(exc) or "." in str(exc).split(":")[0], str(exc)
    else:
        assert validate_settings(s) == s


# --- meshes -------------------------------------------------------------------------------
coords = st.floats(min_value=-1.0, max_value=1.0, allow_nan=False)
special = st.sampled_from([math.nan, math.inf, 0.0, 1e-9])


@st.composite
def soups(draw: st.DrawFn) -> trimesh.Trimesh:
    kind = draw(st.sampled_from(["soup", "sphere", "inverted", "nan", "degenerate", "open"]))
    if kind == "soup":
        n = draw(st.integers(3, 12))
        v = np.array(draw(st.lists(st.tuples(coords, coords, coords), min_size=n, max_size=n)))
        f = np.array(draw(st.lists(st.tuples(*[st.integers(0, n - 1)] * 3), min_size=1,
                                   max_size=16)))
        return trimesh.Trimesh(v, f, process=False)
    m = trimesh.creation.icosphere(subdivisions=1, radius=draw(st.floats(0.02, 0.1)))
    v, f = np.array(m.vertices), np.array(m.faces)
    if kind == "inverted":
        f = f[:, ::-1]
    elif kind == "nan":
        v[draw(st.integers(0, len(v) - 1))] = draw(special)
    elif kind == "degenerate":
        extra = draw(st.lists(st.integers(0, len(v) - 1), min_size=1, max_size=4))
        f = np.vstack([f, [[i, i, (i + 1) % len(v)] for i in extra]])
    elif kind == "open":
        f = f[draw(st.integers(1, len(f) - 1)):]
    return trimesh.Trimesh(v, f, process=False)


@FUZZ
@given(mesh=soups(), repair=st.booleans())
def test_meshes(mesh: trimesh.Trimesh, repair: bool) -> None:
    from uagrasp.experiments.scenes import check_object_size
    from uagrasp.robot.world import MeshShape, repair_mesh

    try:
        if repair:
            mesh, _ = repair_mesh(mesh, "fuzz.stl")
        shape = MeshShape(mesh, "fuzz.stl")
        check_object_size(shape, "fuzz.stl")
    except InputError as exc:
        assert "fuzz.stl" in str(exc), str(exc)
    else:
        assert shape.volume > 0 and np.all(np.isfinite(shape.mesh().vertices))
        assert shape.mesh().is_watertight


# --- GP inputs ----------------------------------------------------------------------------
vectors = st.tuples(*[st.one_of(st.floats(-0.2, 0.2), special)] * 3)


@st.composite
def contacts(draw: st.DrawFn) -> tuple[np.ndarray, np.ndarray]:
    n = draw(st.integers(0, 30))
    p = np.array(draw(st.lists(vectors, min_size=n, max_size=n))).reshape(n, 3)
    nrm = np.array(draw(st.lists(vectors, min_size=n, max_size=n))).reshape(n, 3)
    if n and draw(st.booleans()):  # coincident points with opposite normals
        p = np.vstack([p, p[:1]])
        nrm = np.vstack([nrm, -nrm[:1]])
    if n and draw(st.booleans()):  # duplicates
        p, nrm = np.vstack([p, p]), np.vstack([nrm, nrm])
    return p, nrm


def _gp_case(points: np.ndarray, normals: np.ndarray) -> None:
    from uagrasp.gpisp import GPISP

    gp = GPISP()
    try:
        gp.add(points, normals)
    except InputError as exc:
        assert any(w in str(exc) for w in ("points", "normals")), str(exc)
        return
    q = gp.query(np.array([[0.0, 0.0, 0.0], [0.05, 0.0, 0.0]]))
    assert np.all(np.isfinite(q.mean)) and np.all(q.variance >= 0)


@FUZZ
@given(case=contacts())
def test_gp_inputs(case: tuple[np.ndarray, np.ndarray]) -> None:
    _gp_case(*case)


def test_gp_two_thousand_contacts_with_duplicates_and_opposite_normals() -> None:
    """N = 2,000 (the issue's largest case): 500 distinct points four times each, two of every
    four with the opposite, non-unit normal."""
    rng = np.random.default_rng(13)
    p = np.repeat(rng.normal(scale=0.05, size=(500, 3)), 4, axis=0)
    n = rng.normal(size=(2000, 3)) * rng.uniform(0.1, 5.0, size=(2000, 1))
    n[1::2] = -n[::2]
    _gp_case(p, n)
