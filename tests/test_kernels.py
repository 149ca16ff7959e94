"""The kernel switch (uagrasp.kernels) and numba's on-disk cache across processes."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from uagrasp import kernels
from uagrasp.errors import InputError

needs_numba = pytest.mark.skipif(not kernels.HAVE_NUMBA, reason="numba is not installed")


def test_the_switch_names_its_choices_and_restores() -> None:
    previous = kernels.set_kernels("numpy")
    try:
        assert kernels.kernels() == "numpy" and not kernels.compiled()
        with pytest.raises(InputError, match="compiled.*numpy.*'fast'"):
            kernels.set_kernels("fast")
        assert kernels.kernels() == "numpy"
    finally:
        kernels.set_kernels(previous)


def test_a_bad_environment_value_is_refused_naming_the_variable() -> None:
    env = {**os.environ, "UAGRASP_KERNELS": "gpu"}
    out = subprocess.run([sys.executable, "-c", "import uagrasp.kernels"], env=env,
                         capture_output=True, text=True, check=False)
    assert out.returncode != 0 and "UAGRASP_KERNELS" in out.stderr and "'gpu'" in out.stderr


@needs_numba
def test_a_new_process_loads_the_kernels_from_the_cache() -> None:
    """Once one process has warmed up (compiled, or loaded), a later one compiles nothing: the
    cache is on disk (what sweep workers and every later plan rely on)."""
    kernels.warm_up()
    code = ("import json; from uagrasp import kernels; kernels.warm_up(); "
            "print(json.dumps(kernels.cache_report()))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout
    report = json.loads(out.strip().splitlines()[-1])
    assert report["kernels"] >= 6 and report["loaded"] >= 1
    assert report["compiled"] == 0, report


@needs_numba
def test_doctor_line_says_where_the_kernels_came_from() -> None:
    ok, name, text = kernels.doctor_line()
    assert ok is True and name == "kernels"
    assert kernels.kernels() in text and "first use" in text
    assert "cache" in text
