"""gpisp: the Gaussian-process implicit surface potential (GPISP) of the paper.

A GP over R^3 (world frame, metres) conditioned on contacts (surface point + outward normal),
its posterior mean psi (the potential), variance V and their analytic gradients for batches of
points, incremental updates, the zero-level mesh of psi, and shape metrics against a true
object (eps, omega, IoU, Chamfer). Knows nothing of ``robot``, ``taskspace`` or ``experiments``.
"""

from __future__ import annotations

from uagrasp.gpisp.meshing import zero_level_mesh
from uagrasp.gpisp.metrics import (
    ShapeMetrics,
    approximation_error,
    chamfer,
    evaluate,
    iou,
    sample_surface,
    surface_variance,
    volumes,
)
from uagrasp.gpisp.model import (
    DEFAULT_GRADIENT_NOISE_STD,
    DEFAULT_LENGTH_SCALE,
    DEFAULT_SIGNAL_STD,
    DEFAULT_VALUE_NOISE_STD,
    GPISP,
    MeanGradient,
    Observations,
    Query,
    tangential,
)

__all__ = [
    "DEFAULT_GRADIENT_NOISE_STD",
    "DEFAULT_LENGTH_SCALE",
    "DEFAULT_SIGNAL_STD",
    "DEFAULT_VALUE_NOISE_STD",
    "GPISP",
    "MeanGradient",
    "Observations",
    "Query",
    "ShapeMetrics",
    "approximation_error",
    "chamfer",
    "evaluate",
    "iou",
    "sample_surface",
    "surface_variance",
    "tangential",
    "volumes",
    "zero_level_mesh",
]
