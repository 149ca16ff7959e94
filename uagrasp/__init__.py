"""uagrasp: uncertainty aware grasping and tactile exploration.

The distribution's shared base: the project's exception hierarchy and array type aliases.
The packages proper are ``robot``, ``gpisp``, ``taskspace`` and ``experiments``.
"""

from __future__ import annotations

from uagrasp.errors import ConfigError, InputError, SolverError, UagraspError

__version__ = "0.1.0"
__all__ = ["ConfigError", "InputError", "SolverError", "UagraspError", "__version__"]
