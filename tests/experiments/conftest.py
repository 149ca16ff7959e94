"""Fixtures of the experiment tests: one reference sweep of the tiny setting.

The reference sweep (2 samples x naive, explore x 2 grasps, in this process) is the
"uninterrupted run" that the determinism, resume, process-pool and Dask tests must reproduce.
"""

from __future__ import annotations

from pathlib import Path

import pytest
from experiment_helpers import CONTROLLERS, SAMPLES, tiny_settings


@pytest.fixture(scope="session")
def reference_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """An uninterrupted in-process sweep of the tiny setting."""
    from uagrasp.experiments.runner import run_sweep

    out = tmp_path_factory.mktemp("reference")
    result = run_sweep(tiny_settings(), out, samples=SAMPLES, controllers=CONTROLLERS, seed=0,
                       workers=0, progress=False)
    assert result.ok and result.finished == SAMPLES * len(CONTROLLERS)
    return out
