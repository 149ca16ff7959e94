"""Settings tables and config files: one parser for every TOML table the project reads.

Experiment settings (``experiments.settings``), the planner's ``GraspSettings`` and robot files
(``robot.presets``, ``HandSpec``) all read their tables through these functions, so that a file
that is not UTF-8 or not TOML, an unknown key and a value of the wrong type get the same
checks and the same kind of message everywhere, naming the file, the table and the key.
"""

from __future__ import annotations

import dataclasses
import math
import sys
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeVar

from uagrasp.errors import ConfigError, InputError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

if TYPE_CHECKING:
    from _typeshed import DataclassInstance

T = TypeVar("T", bound="DataclassInstance")


def read_toml(path: str | Path, what: str = "config file",
              error: type[InputError] = ConfigError) -> dict[str, Any]:
    """The TOML table of a file; ``error`` naming "<what> <path>" for a missing or unreadable
    file, text that is not UTF-8 (TOML is UTF-8 by definition) or invalid TOML."""
    path = Path(path)
    if not path.is_file():
        raise error(f"{what} not found: {path}")
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise error(f"{what} {path}: cannot read it ({exc.strerror or exc})") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise error(f"{what} {path}: not UTF-8 text (byte 0x{raw[exc.start]:02x} at "
                    f"offset {exc.start}); save it as UTF-8") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise error(f"{what} {path}: invalid TOML: {exc}") from None


def check_keys(data: Mapping[str, Any], known: Iterable[str], where: str,
               error: type[InputError] = ConfigError, qualify: bool = False) -> None:
    """``error`` naming ``where``, the unknown keys and the known ones, when ``data`` has a key
    that is not in ``known``; ``qualify`` names the unknown ones as ``<where>.<key>`` (the
    spelling of ``--set``)."""
    known = set(known)
    unknown = sorted(set(data) - known)
    if unknown:
        shown = [f"{where}.{k}" for k in unknown] if qualify else unknown
        raise error(f"{where}: unknown key(s) {shown}; known keys: {sorted(known)}")


def coerce(where: str, default: Any, value: Any, allow_empty: bool = False) -> Any:
    """``value`` as the type of ``default``: bool ("true"/"false"/"1"/"0" as text), int
    (exact; no silent truncation of 10.7, no booleans posing as numbers), float (finite),
    a tuple of numbers (as many as the default, no NaN) or of non-empty strings ("[a, b]" as
    text; empty only with ``allow_empty``), else str. ConfigError naming ``where``
    otherwise."""
    try:
        if isinstance(default, bool):
            return _as_bool(value)
        if isinstance(default, tuple):
            return _as_tuple(where, default, value, allow_empty)
        if isinstance(default, int):
            return _as_int(value)
        if isinstance(default, float):
            return _as_float(value)
        return str(value)
    except (TypeError, ValueError, OverflowError):
        raise ConfigError(f"{where}: bad value {value!r} "
                          f"(expected {type(default).__name__})") from None


def parse_fields(cls: type[T], data: Mapping[str, Any], where: str, base: T | None = None,
                 error: type[InputError] = ConfigError) -> T:
    """A dataclass ``cls`` from a table: ``base`` (default ``cls()``) with the keys of
    ``data`` replaced, each coerced to the type of its current value (:func:`coerce`).
    Unknown keys raise ``error`` naming ``where`` (e.g. "planner" or "settings [loop]").
    Ranges and cross-key rules are the caller's."""
    check_keys(data, (f.name for f in dataclasses.fields(cls)), where, error, qualify=True)
    base = cls() if base is None else base
    # A list whose declared default is empty may be set empty again (its "none").
    empty = {f.name for f in dataclasses.fields(cls) if f.default == ()}
    values = {k: coerce(f"{where}.{k}", getattr(base, k), v, k in empty)
              for k, v in data.items()}
    return dataclasses.replace(base, **values)


def _as_bool(value: Any) -> bool:
    if isinstance(value, str):
        if value.lower() not in ("true", "false", "1", "0"):
            raise ValueError
        return value.lower() in ("true", "1")
    return bool(value)


def _as_tuple(where: str, default: tuple[Any, ...], value: Any,
              allow_empty: bool = False) -> tuple[Any, ...]:
    if isinstance(value, str):
        value = [v.strip() for v in value.strip("[]()").split(",") if v.strip()]
    items = list(value)
    if default and isinstance(default[0], (int, float)) and not isinstance(default[0], bool):
        numbers = [float(v) for v in items]
        if len(numbers) != len(default):
            raise ConfigError(f"{where}: expected {len(default)} numbers, got {len(numbers)}")
        if any(math.isnan(v) for v in numbers):
            raise ValueError
        return tuple(numbers)
    names = [str(v).strip().strip('"').strip("'") for v in items]
    if not names and not allow_empty:
        raise ConfigError(f"{where}: must not be empty")
    return tuple(names)


def _as_int(value: Any) -> int:
    if isinstance(value, bool):
        raise TypeError("a boolean is not a number here")
    if isinstance(value, int):
        return value
    if isinstance(value, str):
        try:
            return int(value.strip())  # exact, however large (a rule bounds it)
        except ValueError:
            pass
    f = float(value)
    if not math.isfinite(f) or f != int(f):
        raise ValueError
    return int(f)


def _as_float(value: Any) -> float:
    f = float(value)
    if not math.isfinite(f):
        raise ValueError
    return f


__all__ = ["check_keys", "coerce", "parse_fields", "read_toml"]
