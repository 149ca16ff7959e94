"""A GPISP on disk: hyperparameters and contacts in one .npz file (no pickle); loading refits
from the contacts, which reproduces the posterior to round-off."""

from __future__ import annotations

import os
from typing import TYPE_CHECKING

import numpy as np

from uagrasp.errors import InputError

if TYPE_CHECKING:
    from uagrasp.gpisp.model import GPISP

FILE_FORMAT = 1
"""The format_version written into every file; others are refused."""


def save(gp: GPISP, path: str | os.PathLike[str]) -> None:
    """Write ``gp``'s hyperparameters and contacts to ``path`` (exactly that path) as .npz."""
    obs = gp.observations
    with open(path, "wb") as fh:
        np.savez(
            fh,
            format_version=np.int64(FILE_FORMAT),
            hyper=np.array([gp.length_scale, gp.signal_std, gp.prior_mean,
                            gp.value_noise_std, gp.gradient_noise_std]),
            points=obs.points,
            normals=obs.normals,
            value_noise_std=obs.value_noise_std,
            gradient_noise_std=obs.gradient_noise_std,
            values=obs.values,
        )


def load(path: str | os.PathLike[str], cls: type[GPISP] | None = None) -> GPISP:
    """The model written by :func:`save` to ``path``, as a ``cls`` (default GPISP).

    Raises:
        InputError: the file is missing, not an .npz from :func:`save`, or malformed.
    """
    if cls is None:
        from uagrasp.gpisp.model import GPISP

        cls = GPISP
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
    except (OSError, ValueError) as exc:
        raise InputError(f"{os.fspath(path)}: cannot read a GPISP .npz file ({exc})") from exc
    need = {"format_version", "hyper", "points", "normals", "value_noise_std",
            "gradient_noise_std"}
    missing = need - set(arrays)
    if missing:
        raise InputError(f"{os.fspath(path)}: not a GPISP file (missing {sorted(missing)})")
    if int(arrays["format_version"]) != FILE_FORMAT:
        raise InputError(
            f"{os.fspath(path)}: unsupported GPISP file format {int(arrays['format_version'])}"
        )
    hyper = arrays["hyper"]
    if hyper.shape != (5,):
        raise InputError(f"{os.fspath(path)}: malformed hyperparameters {hyper.shape}")
    gp = cls(*[float(h) for h in hyper])
    # "values" came with the value-only observations: a file without it holds contacts only.
    values = arrays.get("values", np.zeros(arrays["points"].shape[:1]))
    if arrays["points"].shape[0]:
        from uagrasp.gpisp.data import Observations

        gp.extend(Observations(arrays["points"], arrays["normals"], arrays["value_noise_std"],
                               arrays["gradient_noise_std"], values))
    return gp
