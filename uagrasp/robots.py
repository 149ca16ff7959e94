"""The robot presets: ``uagrasp.robots.load_robot("panda")`` (see :mod:`uagrasp.robot.presets`)."""

from uagrasp.robot.presets import *  # noqa: F403 - the registry, re-exported
from uagrasp.robot.presets import __all__  # noqa: F401
