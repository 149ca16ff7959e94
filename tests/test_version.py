"""The version is set in one place (uagrasp.__version__) and reported where a user looks; the
package ships its type information and its history."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import uagrasp
from uagrasp.config import read_toml

ROOT = Path(__file__).resolve().parents[1]


def test_the_version_is_set_only_in_the_package() -> None:
    project = read_toml(ROOT / "pyproject.toml")
    assert "version" not in project["project"] and "version" in project["project"]["dynamic"]
    assert project["tool"]["setuptools"]["dynamic"]["version"] == {"attr": "uagrasp.__version__"}
    major, minor, *_ = uagrasp.__version__.split(".")
    assert major.isdigit() and minor.isdigit()


def test_the_command_line_reports_the_version() -> None:
    done = subprocess.run([sys.executable, "-m", "uagrasp", "--version"], capture_output=True,
                          text=True, timeout=60, check=True)
    assert done.stdout.strip() == f"uagrasp {uagrasp.__version__}"


def test_doctor_reports_the_version_first() -> None:
    done = subprocess.run([sys.executable, "-m", "uagrasp", "doctor"], capture_output=True,
                          text=True, timeout=300)
    assert done.stdout.splitlines()[0] == f"uagrasp {uagrasp.__version__}", done.stdout


def test_the_package_is_typed_and_the_marker_ships() -> None:
    assert (Path(uagrasp.__file__).parent / "py.typed").is_file()
    data = read_toml(ROOT / "pyproject.toml")["tool"]["setuptools"]["package-data"]
    assert "py.typed" in data["uagrasp"]


def test_the_wheel_describes_itself_with_the_readme_and_the_changelog() -> None:
    """pip show / PyPI carry the history (.ci/run checks the built wheel's description)."""
    dynamic = read_toml(ROOT / "pyproject.toml")["tool"]["setuptools"]["dynamic"]
    assert dynamic["readme"]["file"] == ["README.md", "CHANGELOG.md"]


def test_the_changelog_covers_the_versions() -> None:
    text = (ROOT / "CHANGELOG.md").read_text()
    for version in ("0.1.0", uagrasp.__version__):
        assert f"## {version}" in text, version
