"""Triangular BLAS-3 products on sub-blocks of a preallocated buffer, without copies.

Why this exists: the GP keeps L^-1 (the inverse Cholesky factor) in the leading n x n block of a
larger Fortran-ordered buffer so that appending observations never re-allocates. scipy's f2py
wrappers (``scipy.linalg.blas.dtrmm``) accept only contiguous arrays and silently copy a strided
block (5 MB at n = 800, ~0.4 ms: more than the whole append's arithmetic). The Fortran BLAS itself
takes a leading dimension (``lda``), so we call scipy's own BLAS through the function pointers that
``scipy.linalg.cython_blas`` publishes (``__pyx_capi__``, the public Cython C-API). When those are
not available we fall back to the f2py wrappers with a copy (correct, just slower).

All arrays here are float64. Shapes and leading dimensions are checked in Python before any pointer
is handed to BLAS: a wrong size here would be memory corruption, not an exception.
"""

from __future__ import annotations

import ctypes

import numpy as np
from scipy.linalg import blas as _f2py_blas

from uagrasp.types import FloatArray

_c_int_p = ctypes.POINTER(ctypes.c_int)
_c_double_p = ctypes.POINTER(ctypes.c_double)


def _load_trmm():  # pragma: no cover - exercised implicitly; fallback tested separately
    try:
        from scipy.linalg import cython_blas

        capsule = cython_blas.__pyx_capi__["dtrmm"]
        get_name = ctypes.pythonapi.PyCapsule_GetName
        get_name.restype = ctypes.c_char_p
        get_name.argtypes = [ctypes.py_object]
        get_ptr = ctypes.pythonapi.PyCapsule_GetPointer
        get_ptr.restype = ctypes.c_void_p
        get_ptr.argtypes = [ctypes.py_object, ctypes.c_char_p]
        name = get_name(capsule)
        # The signature must be the 32-bit-int Fortran interface we marshal for.
        if name is None or b"int *" not in name or b"long" in name:
            return None
        ptr = get_ptr(capsule, name)
        proto = ctypes.CFUNCTYPE(
            None,
            ctypes.c_char_p, ctypes.c_char_p, ctypes.c_char_p, ctypes.c_char_p,  # side uplo ta diag
            _c_int_p, _c_int_p,  # m, n
            _c_double_p,  # alpha
            ctypes.c_void_p, _c_int_p,  # a, lda
            ctypes.c_void_p, _c_int_p,  # b, ldb
        )
        return proto(ptr)
    except Exception:
        return None


_dtrmm = _load_trmm()
HAVE_FAST_TRMM = _dtrmm is not None


def _fortran_block_ld(arr: FloatArray) -> int:
    """Leading dimension of a Fortran-ordered 2-D float64 view (unit stride down columns)."""
    if arr.dtype != np.float64 or arr.ndim != 2:
        raise TypeError("expected a 2-D float64 array")
    s0, s1 = arr.strides
    if s0 != 8 or s1 % 8 != 0 or s1 // 8 < max(arr.shape[0], 1):
        raise TypeError("expected a column-major block (unit stride along rows)")
    return s1 // 8


def trmm_lower(
    a: FloatArray, b: FloatArray, transpose: bool, right: bool = False, use_fast: bool = True
) -> None:
    """In place, b <- op(a) @ b (or b @ op(a) when ``right``) with a lower triangular.

    Only the lower triangle of ``a`` is read.

    Args:
        a: (n, n) column-major block (may be a view into a larger buffer).
        b: (n, k) column-major block (or (k, n) when ``right``), overwritten with the product.
        transpose: op(a) = a^T when True, else a.
        right: multiply from the right.
        use_fast: allow the copy-free pointer path (tests switch it off to check the fallback).
    """
    n = a.shape[0]
    if a.shape != (n, n) or b.ndim != 2 or b.shape[1 if right else 0] != n:
        raise ValueError(f"trmm: shapes {a.shape} and {b.shape} do not match")
    rows, cols = b.shape
    if n == 0 or rows == 0 or cols == 0:
        return
    lda = _fortran_block_ld(a)
    ldb = _fortran_block_ld(b)
    if use_fast and _dtrmm is not None:
        m_ = ctypes.c_int(rows)
        n_ = ctypes.c_int(cols)
        lda_ = ctypes.c_int(lda)
        ldb_ = ctypes.c_int(ldb)
        alpha = ctypes.c_double(1.0)
        _dtrmm(
            b"R" if right else b"L", b"L", b"T" if transpose else b"N", b"N",
            ctypes.byref(m_), ctypes.byref(n_), ctypes.byref(alpha),
            a.ctypes.data, ctypes.byref(lda_), b.ctypes.data, ctypes.byref(ldb_),
        )
        return
    out = _f2py_blas.dtrmm(
        1.0, np.asfortranarray(a), np.asfortranarray(b), side=1 if right else 0, lower=1,
        trans_a=1 if transpose else 0, diag=0,
    )
    b[...] = out
