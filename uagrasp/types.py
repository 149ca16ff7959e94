"""Array type aliases shared by all packages."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]
"""A float64 numpy array; docstrings state its shape and units."""

IntArray = npt.NDArray[np.intp]
"""An integer numpy array of indices (knots, rows, bodies); docstrings state its shape."""

BoolArray = npt.NDArray[np.bool_]
"""A boolean numpy array: a mask (the pairs near, the rows active); docstrings state its shape."""
