"""The tangential projection of paper IV-B, written once for gpisp and taskspace."""

from __future__ import annotations

import numpy as np
import pytest

from uagrasp.errors import InputError
from uagrasp.geometry import tangential


def test_the_projection_is_orthogonal_to_n_and_keeps_the_rest() -> None:
    rng = np.random.default_rng(3)
    v, n = rng.normal(size=(2, 5, 4, 3))  # any leading shape
    vt = tangential(v, n)
    assert vt.shape == v.shape
    np.testing.assert_allclose(np.sum(vt * n, axis=-1), 0.0, atol=1e-12)
    np.testing.assert_allclose(tangential(vt, n), vt, atol=1e-12)  # a projection
    # where n vanishes there is no surface direction: v comes back unchanged
    n[0, 0] = 0.0
    np.testing.assert_array_equal(tangential(v, n)[0, 0], v[0, 0])


def test_the_checked_form_of_gpisp_is_the_same() -> None:
    from uagrasp.gpisp import tangential as checked

    rng = np.random.default_rng(4)
    v, n = rng.normal(size=(2, 6, 3))
    np.testing.assert_array_equal(checked(v, n), tangential(v, n))
    with pytest.raises(InputError, match="tangential: v and n"):
        checked(v, n[:, :2])
