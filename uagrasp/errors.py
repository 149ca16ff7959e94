"""The project's exceptions: one base, so that callers can catch everything we raise."""

from __future__ import annotations

from typing import Any


class UagraspError(Exception):
    """Base of every exception uagrasp raises on purpose."""


class InputError(UagraspError, ValueError):
    """Bad input: the message names the input (a file, an argument, a config key)."""


class ConfigError(InputError):
    """An unknown settings key or a bad settings value."""


class SolverError(UagraspError):
    """A numerical solve failed; ``status`` and ``details`` say how."""

    def __init__(self, message: str, status: Any = None, details: dict[str, Any] | None = None):
        super().__init__(message)
        self.status = status
        self.details = details or {}
