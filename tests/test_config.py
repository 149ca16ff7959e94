"""The one parser of settings tables and config files (uagrasp.config), and its users."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import pytest

from uagrasp.config import check_keys, coerce, parse_fields, read_toml
from uagrasp.errors import ConfigError, InputError


@dataclass(frozen=True)
class _Table:
    count: int = 3
    scale: float = 1.0
    on: bool = False
    span: tuple[float, float] = (0.0, 1.0)
    names: tuple[str, ...] = ("a",)
    label: str = "x"


def test_values_take_the_type_of_their_default() -> None:
    t = parse_fields(_Table, {"count": "7", "scale": 2, "on": "true", "span": "[1, 2]",
                              "names": ["b", "c"], "label": 5}, "table")
    assert t == _Table(7, 2.0, True, (1.0, 2.0), ("b", "c"), "5")
    assert parse_fields(_Table, {"count": 4.0}, "table", base=_Table(scale=3.0)) == \
        _Table(count=4, scale=3.0)


@pytest.mark.parametrize(("key", "value"), [
    ("count", 10.7),      # no silent truncation
    ("count", True),      # no boolean posing as a number
    ("scale", "inf"),
    ("on", "maybe"),
    ("span", [1.0]),      # as many numbers as the default
    ("span", [1.0, float("nan")]),
    ("names", []),
])
def test_bad_values_are_named(key: str, value: object) -> None:
    with pytest.raises(ConfigError, match=rf"^table\.{key}: bad value"):
        parse_fields(_Table, {key: value}, "table")


def test_unknown_keys_name_the_known_ones() -> None:
    with pytest.raises(ConfigError, match=r"^table: unknown key\(s\) \['table.cuont'\]; "
                                          r"known keys: \['count', 'label'"):
        parse_fields(_Table, {"cuont": 1}, "table")
    with pytest.raises(InputError, match=r"hand config: unknown key\(s\) \['z'\]") as info:
        check_keys({"z": 1}, {"a"}, "hand config", InputError)
    assert not isinstance(info.value, ConfigError)
    assert coerce("x.y", 1, "12345678901234567890") == 12345678901234567890  # exact


def test_files_that_are_not_toml_or_not_utf8(tmp_path: Path) -> None:
    bad = tmp_path / "latin1.toml"
    bad.write_bytes(b'name = "caf\xe9"\n')
    with pytest.raises(ConfigError, match=r"config file .*latin1.toml: not UTF-8 text "
                                          r"\(byte 0xe9 at offset 11\)"):
        read_toml(bad)
    broken = tmp_path / "broken.toml"
    broken.write_text("name = \n")
    with pytest.raises(InputError, match="robot file .*broken.toml: invalid TOML"):
        read_toml(broken, "robot file", InputError)
    with pytest.raises(ConfigError, match="config file not found: .*missing.toml"):
        read_toml(tmp_path / "missing.toml")
    good = tmp_path / "good.toml"
    good.write_text('[loop]\ngrasps = 3\n', encoding="utf-8")
    assert read_toml(good) == {"loop": {"grasps": 3}}


def test_the_settings_and_robot_files_use_it(tmp_path: Path) -> None:
    from uagrasp.experiments.settings import load_settings
    from uagrasp.robot.presets import load_preset_file

    with pytest.raises(ConfigError, match=r"^loop: unknown key\(s\) \['loop.grasp'\]"):
        load_settings(None, ["loop.grasp=3"])
    with pytest.raises(ConfigError, match=r"^loop\.grasps: bad value '3.5'"):
        load_settings(None, ["loop.grasps=3.5"])
    robot = tmp_path / "robot.toml"
    robot.write_bytes(b'name = "r\xff"\n')
    with pytest.raises(InputError, match="robot file .*robot.toml: not UTF-8"):
        load_preset_file(robot)
