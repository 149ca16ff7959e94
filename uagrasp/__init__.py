"""uagrasp: uncertainty aware grasping and tactile exploration (Dragiev, Toussaint, Gienger).

One import namespace. The subpackages are ``uagrasp.robot`` (URDF -> Pinocchio + coal, the
simulated world), ``uagrasp.gpisp`` (the Gaussian-process implicit surface potential),
``uagrasp.taskspace`` (task variables, trajectory problems, Gauss-Newton over a stacked QP) and
``uagrasp.experiments`` (Algorithm 1, the paired experiment, reports, recordings, the CLI).

The main API is importable from here; each name loads its subpackage on first use, so that
``import uagrasp`` stays cheap (the CLI's ``--help`` does not pay for Pinocchio)::

    from uagrasp import Robot, GPISP, TrajectoryProblem, GaussNewton, grasp_problem, run_episode
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from uagrasp.errors import ConfigError, InputError, SolverError, UagraspError

__version__ = "0.2.0"

# name -> the module that defines it, imported lazily by __getattr__
_LAZY = {
    "Robot": "uagrasp.robot",
    "HandSpec": "uagrasp.robot",
    "World": "uagrasp.robot",
    "Workspace": "uagrasp.robot",
    "Planner": "uagrasp.experiments.planner",
    "GPISP": "uagrasp.gpisp",
    "TaskVariable": "uagrasp.taskspace",
    "TrajectoryProblem": "uagrasp.taskspace",
    "GaussNewton": "uagrasp.taskspace",
    "grasp_problem": "uagrasp.taskspace",
    "run_episode": "uagrasp.experiments.loop",
    "Settings": "uagrasp.experiments.settings",
}

if TYPE_CHECKING:  # for type checkers and IDEs; at run time these load lazily
    from uagrasp.experiments.loop import run_episode
    from uagrasp.experiments.planner import Planner
    from uagrasp.experiments.settings import Settings
    from uagrasp.gpisp import GPISP
    from uagrasp.robot import HandSpec, Robot, Workspace, World
    from uagrasp.taskspace import GaussNewton, TaskVariable, TrajectoryProblem, grasp_problem

__all__ = [
    "GPISP",
    "ConfigError",
    "GaussNewton",
    "HandSpec",
    "InputError",
    "Planner",
    "Robot",
    "Settings",
    "SolverError",
    "TaskVariable",
    "TrajectoryProblem",
    "UagraspError",
    "Workspace",
    "World",
    "__version__",
    "grasp_problem",
    "run_episode",
]
assert set(_LAZY) <= set(__all__)


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'uagrasp' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value  # later lookups skip __getattr__
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))
