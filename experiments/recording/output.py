"""Output files of recordings and pictures: checked before any work, written atomically."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

from uagrasp.errors import InputError
from uagrasp.experiments.store import atomic_write_bytes


def check_output_path(path: str | os.PathLike[str], what: str = "output") -> Path:
    """The output file ``path`` as a Path, after checking it can be written.

    Creates missing parent folders. Cheap: call it before a run whose result goes there.

    Raises:
        InputError: naming the path, when it is a folder, or its folder cannot be created or
            written (tested by creating and removing a temporary file there).
    """
    p = Path(path)
    if str(path) == "" or p.name in ("", ".", ".."):
        raise InputError(f"{what} path {str(path)!r}: not a file name")
    if p.is_dir():
        raise InputError(f"{what} path {p}: is a folder, not a file")
    try:
        p.parent.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=p.parent, prefix=f".{p.name}.", suffix=".check"):
            pass
    except OSError as exc:
        raise InputError(f"{what} path {p}: cannot write there ({exc.strerror or exc})") from None
    if p.exists() and not os.access(p, os.W_OK):
        raise InputError(f"{what} path {p}: the file exists and is not writable")
    return p


def write_atomically(path: Path, data: bytes) -> Path:
    """Write ``data`` to ``path`` so that readers see the old file or the whole new one
    (experiments.store.atomic_write_bytes: the one atomic write of the project)."""
    return atomic_write_bytes(path, data)
