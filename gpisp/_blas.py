"""BLAS/LAPACK on sub-blocks of a preallocated buffer, without copies; the inverse Cholesky factor.

Why this exists: the GP keeps R = L^-1 (the inverse Cholesky factor) in the leading n x n block of
a larger Fortran-ordered buffer so that appending observations never re-allocates. scipy's f2py
wrappers (``scipy.linalg.blas.dtrmm`` ...) accept only contiguous arrays and silently copy a
strided block (5 MB at n = 800, ~0.4 ms: more than a whole append's arithmetic). Fortran BLAS
itself takes a leading dimension (``lda``), so we call scipy's own BLAS/LAPACK through the function
pointers that ``scipy.linalg.cython_blas`` / ``cython_lapack`` publish (``__pyx_capi__``, the
public Cython C-API). When those are not available we fall back to the f2py wrappers with copies
(correct, just slower); the tests run both paths.

All arrays are float64 and column-major blocks (unit stride down a column). Shapes and leading
dimensions are checked in Python before any pointer reaches BLAS: a wrong size there would be
memory corruption, not an exception. Only the lower triangle of a triangular operand is read.
"""

from __future__ import annotations

import ctypes
from collections.abc import Callable
from typing import Any

import numpy as np
from scipy.linalg import blas as _f2py_blas
from scipy.linalg import lapack as _f2py_lapack

from uagrasp.errors import SolverError
from uagrasp.types import FloatArray

_ip = ctypes.POINTER(ctypes.c_int)
_dp = ctypes.POINTER(ctypes.c_double)
_ch = ctypes.c_char_p
_vp = ctypes.c_void_p

_SIGNATURES: dict[str, list[Any]] = {  # Fortran argument lists (all by reference)
    "dtrmm": [_ch, _ch, _ch, _ch, _ip, _ip, _dp, _vp, _ip, _vp, _ip],
    "dsyrk": [_ch, _ch, _ip, _ip, _dp, _vp, _ip, _dp, _vp, _ip],
    "dpotrf": [_ch, _ip, _vp, _ip, _ip],
    "dtrtri": [_ch, _ch, _ip, _vp, _ip, _ip],
}


def _load(name: str) -> Callable[..., None] | None:  # pragma: no cover - on the installed scipy
    try:
        if name.startswith(("dpo", "dtrtri")):
            from scipy.linalg import cython_lapack as mod
        else:
            from scipy.linalg import cython_blas as mod
        capsule = mod.__pyx_capi__[name]
        get_name = ctypes.pythonapi.PyCapsule_GetName
        get_name.restype = ctypes.c_char_p
        get_name.argtypes = [ctypes.py_object]
        get_ptr = ctypes.pythonapi.PyCapsule_GetPointer
        get_ptr.restype = ctypes.c_void_p
        get_ptr.argtypes = [ctypes.py_object, ctypes.c_char_p]
        sig = get_name(capsule)
        # We marshal 32-bit ints: refuse any other interface.
        if sig is None or b"int *" not in sig or b"long" in sig:
            return None
        return ctypes.CFUNCTYPE(None, *_SIGNATURES[name])(get_ptr(capsule, sig))
    except (ImportError, AttributeError, KeyError, TypeError, ValueError, OSError):
        return None


_fn: dict[str, Any] = {name: _load(name) for name in _SIGNATURES}  # None: not available
HAVE_FAST_TRMM = _fn["dtrmm"] is not None
"""Whether the copy-free pointer path is available (informational; results are the same)."""
_use_fast = all(f is not None for f in _fn.values())


def set_fast_path(enabled: bool) -> bool:
    """Switch the copy-free path on or off (tests compare both); returns the previous setting."""
    global _use_fast
    previous = _use_fast
    _use_fast = bool(enabled) and all(f is not None for f in _fn.values())
    return previous


def _ld(arr: FloatArray) -> int:
    """Leading dimension of a column-major 2-D float64 block."""
    if not isinstance(arr, np.ndarray) or arr.dtype != np.float64 or arr.ndim != 2:
        raise TypeError("expected a 2-D float64 array")
    s0, s1 = arr.strides
    if arr.shape[0] > 1 and s0 != 8:
        raise TypeError("expected a column-major block (unit stride down columns)")
    if arr.shape[1] > 1 and (s1 % 8 != 0 or s1 // 8 < arr.shape[0]):
        raise TypeError("expected a column-major block")
    return max(1, s1 // 8 if arr.shape[1] > 1 else arr.shape[0])


def _i(v: int) -> ctypes.c_int:
    return ctypes.c_int(int(v))


def trmm_lower(
    a: FloatArray, b: FloatArray, transpose: bool, right: bool = False, use_fast: bool = True
) -> None:
    """In place, b <- op(a) @ b (or b @ op(a) when ``right``), a lower triangular.

    Args:
        a: (n, n) column-major block (may be a view into a larger buffer).
        b: (n, k) column-major block (or (k, n) when ``right``), overwritten with the product.
        transpose: op(a) = a^T when True, else a.
        right: multiply from the right.
        use_fast: allow the copy-free pointer path.
    """
    n = a.shape[0]
    if a.shape != (n, n) or b.ndim != 2 or b.shape[1 if right else 0] != n:
        raise ValueError(f"trmm: shapes {a.shape} and {b.shape} do not match")
    rows, cols = b.shape
    if n == 0 or rows == 0 or cols == 0:
        return
    lda, ldb = _ld(a), _ld(b)
    if use_fast and _use_fast:
        one = ctypes.c_double(1.0)
        _fn["dtrmm"](
            b"R" if right else b"L", b"L", b"T" if transpose else b"N", b"N",
            ctypes.byref(_i(rows)), ctypes.byref(_i(cols)), ctypes.byref(one),
            a.ctypes.data, ctypes.byref(_i(lda)), b.ctypes.data, ctypes.byref(_i(ldb)),
        )
        return
    b[...] = _f2py_blas.dtrmm(
        1.0, np.asfortranarray(a), np.asfortranarray(b), side=1 if right else 0, lower=1,
        trans_a=1 if transpose else 0, diag=0,
    )


def syrk_lower_sub(c: FloatArray, a: FloatArray, trans: bool = False) -> None:
    """In place, lower(c) <- lower(c) - a a^T (or - a^T a when ``trans``), column-major blocks.

    c is (m, m); a is (m, k), or (k, m) when ``trans``.
    """
    m, k = a.shape[::-1] if trans else a.shape
    if c.shape != (m, m):
        raise ValueError(f"syrk: shapes {c.shape} and {a.shape} do not match")
    if m == 0 or k == 0:
        return
    ldc, lda = _ld(c), _ld(a)
    if _use_fast:
        minus, one = ctypes.c_double(-1.0), ctypes.c_double(1.0)
        _fn["dsyrk"](
            b"L", b"T" if trans else b"N", ctypes.byref(_i(m)), ctypes.byref(_i(k)),
            ctypes.byref(minus), a.ctypes.data, ctypes.byref(_i(lda)), ctypes.byref(one),
            c.ctypes.data, ctypes.byref(_i(ldc)),
        )
        return
    c[...] = _f2py_blas.dsyrk(-1.0, np.asfortranarray(a), beta=1.0, c=np.asfortranarray(c),
                              trans=1 if trans else 0, lower=1)


_LEAF = 96
"""Below this size the recursion hands the block to LAPACK's potrf + trtri."""


def _leaf(a: FloatArray, offset: int) -> None:
    n = a.shape[0]
    if _use_fast:
        info = ctypes.c_int(0)
        _fn["dpotrf"](b"L", ctypes.byref(_i(n)), a.ctypes.data, ctypes.byref(_i(_ld(a))),
                      ctypes.byref(info))
        if info.value == 0:
            _fn["dtrtri"](b"L", b"N", ctypes.byref(_i(n)), a.ctypes.data,
                          ctypes.byref(_i(_ld(a))), ctypes.byref(info))
            if info.value != 0:  # pragma: no cover - potrf succeeded: L is non-singular
                raise SolverError(f"triangular inverse failed at row {offset + info.value}",
                                  status=int(info.value))
            return
        code = int(info.value)
    else:
        c, code = _f2py_lapack.dpotrf(np.asfortranarray(a), lower=1, clean=0)
        if code == 0:
            r, code2 = _f2py_lapack.dtrtri(c, lower=1)
            if code2 != 0:  # pragma: no cover
                raise SolverError(f"triangular inverse failed at row {offset + code2}",
                                  status=int(code2))
            a[...] = r
            return
    raise SolverError(
        f"Cholesky factorisation failed: the covariance is not positive definite at "
        f"observation {offset + code - 1} (increase the noise std)", status=code)


def chol_inv_lower(a: FloatArray, offset: int = 0) -> None:
    """In place, lower(a) <- L^-1 where L L^T = a (symmetric positive definite; lower read).

    Recursive 2 x 2 blocking so that nearly all of the 2 n^3 / 3 flops are large BLAS-3 calls:
    R11 = L11^-1; L21 = A21 R11^T; S = A22 - L21 L21^T; R22 = chol_inv(S);
    R21 = -R22 L21 R11. LAPACK's potrf + trtri run ~2x slower than this at n ~ 800 here.
    The strictly upper triangle of ``a`` is left as it was (never read by the trmm here).

    Raises:
        SolverError: ``a`` is not numerically positive definite (``offset`` locates the row).
    """
    n = a.shape[0]
    if a.shape != (n, n):
        raise ValueError(f"chol_inv: expected a square block, got {a.shape}")
    if n == 0:
        return
    if n <= _LEAF:
        _leaf(a, offset)
        return
    h = n // 2
    a11, a21, a22 = a[:h, :h], a[h:, :h], a[h:, h:]
    chol_inv_lower(a11, offset)
    append_rows(a11, a21, a22, offset + h)


def append_rows(
    r11: FloatArray, a21: FloatArray, a22: FloatArray, offset: int = 0,
    z1: FloatArray | None = None,
) -> FloatArray | None:
    """Extend a known R11 = L11^-1 by new rows, in place: a21 <- R21, lower(a22) <- R22.

    On entry a21 holds G21 (m, n) and a22 holds G22 (m, m, lower read): the covariances of the
    new observations with the old ones and among themselves (noise included). Returns
    L21 @ z1 when ``z1`` (n,) is given (the GP needs it for z2 = R22 (r2 - L21 z1)).
    """
    trmm_lower(r11, a21, transpose=True, right=True)  # L21 = G21 R11^T
    t = None if z1 is None else a21 @ z1
    syrk_lower_sub(a22, a21)  # S = G22 - L21 L21^T
    chol_inv_lower(a22, offset)  # R22 = chol(S)^-1
    trmm_lower(r11, a21, transpose=False, right=True)  # L21 R11
    trmm_lower(a22, a21, transpose=False, right=False)  # R22 L21 R11
    np.negative(a21, out=a21)
    return t


def append_rows_via_upper(
    r11: FloatArray, a12: FloatArray, a21: FloatArray, a22: FloatArray, offset: int = 0,
    z1: FloatArray | None = None,
) -> FloatArray | None:
    """:func:`append_rows` for a few new rows (m << n), working on the transposed block.

    On entry a12 (n, m) holds G12 = G21^T, in the buffer's otherwise unused upper triangle;
    a22 holds G22. On exit a21 (m, n) holds R21 and lower(a22) holds R22; a12 is scratch.
    Left-side triangular products on the tall (n, m) block run 1.2-1.7x faster here than the
    right-side ones on the wide (m, n) block, which is what an incremental add costs.
    """
    trmm_lower(r11, a12, transpose=False)  # L21^T = R11 G12
    t = None if z1 is None else a12.T @ z1
    syrk_lower_sub(a22, a12, trans=True)  # S = G22 - L21 L21^T
    chol_inv_lower(a22, offset)
    trmm_lower(r11, a12, transpose=True)  # (L21 R11)^T
    trmm_lower(a22, a12, transpose=True, right=True)  # (R22 L21 R11)^T
    np.negative(a12.T, out=a21)
    return t
