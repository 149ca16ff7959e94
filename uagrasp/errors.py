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


class ResourceError(UagraspError):
    """The machine, not the input, stopped a command: the disk filled, the Dask scheduler went
    away or has no workers. What had finished is kept; rerunning the same command resumes once
    the cause is mended. The message names the resource (the file, the scheduler's address)."""


class DiskFull(ResourceError):
    """No space left on the device (ENOSPC, or the quota: EDQUOT) while writing ``path``."""

    def __init__(self, message: str, path: Any = None):
        super().__init__(message)
        self.path = path


class ExecutorLost(ResourceError):
    """The executor of a sweep is gone (its Dask scheduler's connection closed) or cannot run
    anything (a scheduler without workers); ``address`` names it. The runs it had not finished
    are not recorded as failed: a rerun does them."""

    def __init__(self, message: str, address: str | None = None):
        super().__init__(message)
        self.address = address
