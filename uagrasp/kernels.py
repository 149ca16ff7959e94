"""Which path computes the planner's per-evaluation work: compiled kernels or numpy.

The numpy code is the reference: every compiled kernel (numba, ``cache=True``: compiled once
per machine, kept on disk, loaded by every later process) has a numpy twin that the tests
compare it with. One switch selects the path:

- the environment variable ``UAGRASP_KERNELS`` = ``"compiled"`` (the default) or ``"numpy"``,
  read when this module is imported (sweep workers inherit it);
- ``set_kernels("numpy" | "compiled")`` at run time (the tests flip it).

Without numba installed the compiled path falls back to numpy (``compiled()`` is False);
``warm_up()`` compiles (or loads from the cache) every kernel and reports the seconds it took,
which ``uagrasp doctor`` prints.
"""

from __future__ import annotations

import importlib
import importlib.util
import os
import time
from collections.abc import Callable
from typing import Any

from uagrasp.errors import InputError

PATHS = ("compiled", "numpy")

# numba is a dependency, imported only when a kernel module is (its import costs ~0.5 s, which
# a process that never plans need not pay); a missing install falls back to numpy.
HAVE_NUMBA = importlib.util.find_spec("numba") is not None


def _check(path: str, source: str) -> str:
    path = str(path).strip().lower()
    if path not in PATHS:
        raise InputError(f"{source} must be one of {list(PATHS)}, got {path!r}")
    return path


_path = _check(os.environ.get("UAGRASP_KERNELS", "compiled"), "UAGRASP_KERNELS")


def set_kernels(path: str) -> str:
    """Select the path ("compiled" or "numpy") for every later call; returns the previous."""
    global _path
    previous, _path = _path, _check(path, "set_kernels(path)")
    return previous


def kernels() -> str:
    """The selected path ("compiled" or "numpy"), as set."""
    return _path


def compiled() -> bool:
    """True when the compiled kernels are selected and numba is importable."""
    return _path == "compiled" and HAVE_NUMBA


def jit(function: Callable[..., Any] | None = None, *, reassociate: bool = False) -> Any:
    """numba.njit(cache=True) where numba is installed; the function itself otherwise (the
    kernels are then never called: ``compiled()`` is False). ``reassociate=True`` lets LLVM
    reorder sums (numba's fastmath flags reassoc, contract, nsz; never the ones that assume
    finite numbers), so that reductions over contacts vectorise: ~1 ulp per term."""
    if function is None:
        return lambda f: jit(f, reassociate=reassociate)
    if not HAVE_NUMBA:  # pragma: no cover
        return function
    import numba

    # error_model="numpy": a division by zero gives inf / NaN as in numpy (the reference),
    # not Python's ZeroDivisionError.
    fastmath = {"reassoc", "contract", "nsz"} if reassociate else False
    return numba.njit(cache=True, nogil=True, error_model="numpy", fastmath=fastmath)(function)


_WARMERS: list[Callable[[], None]] = []
_MODULES = ("uagrasp.robot._jit", "uagrasp.robot._gjk", "uagrasp.gpisp._jit")


def register_warm_up(function: Callable[[], None]) -> Callable[[], None]:
    """Register a function that calls a module's kernels once on tiny inputs."""
    _WARMERS.append(function)
    return function


def cache_report() -> dict[str, int]:
    """What this process's kernels came from so far: ``compiled`` (signatures numba compiled
    here, cache misses), ``loaded`` (signatures loaded from its on-disk cache) and ``kernels``
    (dispatchers in the kernel modules that are imported). A process that starts after another
    has warmed up loads every kernel: ``compiled`` stays 0 (what sweep workers rely on)."""
    out = {"kernels": 0, "loaded": 0, "compiled": 0}
    if not HAVE_NUMBA:
        return out
    import sys

    from numba.core.registry import CPUDispatcher

    for name in _MODULES:
        module = sys.modules.get(name)
        for value in vars(module).values() if module is not None else ():
            if isinstance(value, CPUDispatcher):
                stats = value.stats
                out["kernels"] += 1
                out["loaded"] += sum(stats.cache_hits.values())
                out["compiled"] += sum(stats.cache_misses.values())
    return out


def warm_up() -> float:
    """Compile (or load from numba's on-disk cache) every kernel; seconds taken (0 without
    numba). Importing the kernel modules is part of it."""
    if not HAVE_NUMBA:
        return 0.0
    t0 = time.perf_counter()
    for module in _MODULES:  # importing a kernel module registers its warm-up
        importlib.import_module(module)
    for function in _WARMERS:
        function()
    return time.perf_counter() - t0


def doctor_line() -> tuple[bool | None, str, str]:
    """``uagrasp doctor``'s line: (ok, "kernels", text) with the path, the seconds their first
    use takes in this process, and whether numba compiled them now or loaded its cache."""
    if not HAVE_NUMBA:
        return None, "kernels", "numba not installed: the numpy path (slower plans)"
    try:
        seconds = warm_up()
    except Exception as exc:
        return False, "kernels", f"{type(exc).__name__}: {exc} (UAGRASP_KERNELS=numpy avoids them)"
    c = cache_report()
    how = (f"{c['compiled']} compiled now and cached on disk (later processes load them)"
           if c["compiled"] else f"{c['loaded']} loaded from numba's on-disk cache")
    return True, "kernels", f"{kernels()} (UAGRASP_KERNELS); first use {seconds:.1f} s: {how}"


__all__ = ["HAVE_NUMBA", "PATHS", "cache_report", "compiled", "doctor_line", "jit", "kernels",
           "register_warm_up", "set_kernels", "warm_up"]
