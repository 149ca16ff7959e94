"""The Gaussian-process implicit surface potential (GPISP) of the paper (III-A, IV-A, IV-B).

f ~ GP(mu0, k) over R^3 (world frame, metres) with constant prior mean mu0 (default 1: "outside /
unknown") and the squared-exponential kernel k(a, b) = sp^2 exp(-|a - b|^2 / (2 l^2)). A contact
at x_s with outward unit normal n_s is one value observation f(x_s) = 0 plus one gradient
observation grad f(x_s) = n_s, each with its own Gaussian noise: G = K + Sigma_n (a free-space
point, :meth:`GPISP.add_values`, observes a value f(x) = v alone). psi, the posterior mean, is
the potential the planner reads (< 0 inside the belief, 0 on its surface); V is the posterior
variance (eq. 1) and grad V its analytic gradient (eq. 2 without the kinematics' Jacobian).

Numerics (docs/gpisp.md): cond(G) is 1e9..1e11 and V near contacts ~1e-8..1e-6, so no explicit
G^-1 is formed. R = L^-1 (L the Cholesky factor of G) is kept: as accurate as triangular solves,
it makes every query two triangular matrix products (trmm), twice as fast here. R fills a
geometrically growing Fortran buffer: adds append rows without copying R; large batches are
stored planar (see _append_block).
"""

from __future__ import annotations

import os
from typing import Any, cast

import numpy as np

from uagrasp import kernels
from uagrasp.checks import as_finite_array
from uagrasp.errors import InputError
from uagrasp.gpisp import kernel
from uagrasp.gpisp._blas import append_rows, append_rows_via_upper, chol_inv_lower, trmm_lower
from uagrasp.gpisp.data import (
    MeanGradient,
    MeanGradientHessian,
    Observations,
    Query,
    _noise,
    _positive,
    check_contacts,
    check_values,
    tangential,  # noqa: F401 - importable from here, as before
)
from uagrasp.types import FloatArray, IntArray

DEFAULT_LENGTH_SCALE = 0.1
"""Kernel length scale sigma_w in metres (see :class:`GPISP` for why)."""
DEFAULT_SIGNAL_STD = 1.0
"""Prior standard deviation sigma_p of f (the scale of the prior mean; V_max = 1)."""
DEFAULT_VALUE_NOISE_STD = 1e-2
"""Noise std of a value observation f(x_s) = 0 (f ~ metres near the surface, so ~1 cm of slack).
Smaller values (1e-3, 5e-3) let the long object's posterior ring into spurious lobes."""
DEFAULT_GRADIENT_NOISE_STD = 1.5
"""Noise std of each component of a gradient observation grad f(x_s) = n_s: the normals are soft
(15 % of the prior gradient std sigma_p / sigma_w = 10 per metre). See :class:`GPISP`."""

NOISE_FLOOR_REL = 1e-5
"""Every observation's noise std is at least this fraction of its prior std (sp for values,
sp / l for gradient components), so that duplicate contacts given with zero noise keep G
positive definite (min eigenvalue >= (1e-5)^2 of the prior variance)."""

_QUERY_CHUNK_BYTES = 1 << 25  # upper bound on one query chunk's (M, 4N) work matrix (32 MB)
_PASS_BLOCK_ELEMS = 1 << 16  # elements of a row block of the query's passes (512 KB: in L2)

COMPILED_QUERY_WORK = 1_000_000  # M (4N)^2 up to which kernel.small_posterior beats BLAS

VALUE_ONLY_GRADIENT_NOISE_REL = 1e3
"""A value-only observation's gradient noise std, in prior gradient stds (sp / l): its
gradient observation then carries (1e-3)^2 of a prior gradient's information."""

PLANAR_MIN_BATCH = 16
"""Batches of at least this many contacts are stored planar (see GPISP._append_block)."""


class GPISP:
    """Gaussian-process implicit surface potential conditioned on surface contacts.

    Args:
        length_scale: sigma_w, metres. Default 0.1 m, for objects of ~5-20 cm: interior points
            read as inside (psi < 0) only within about sigma_w of a contact, and longer scales
            over-smooth small objects and raise cond(G) (docs/gpisp.md, "Defaults").
        signal_std: sigma_p, prior std of f. Default 1, the scale of the prior mean: a priori
            the surface (f = 0) is one standard deviation away, and V_max = sigma_p^2 = 1.
        prior_mean: mu0, the constant prior mean (the paper's 1: "nothing there").
        value_noise_std: default noise std of value observations (default 0.01).
        gradient_noise_std: default noise std per gradient component (default 1.5).

    The noise defaults are large on purpose: unit normals (a slope of 1 per metre) clash with
    the prior's natural slope (mu0 / sigma_w = 10 per metre), and enforced tightly they make
    the posterior ring into spurious inside-lobes; soft normals remove them (docs/gpisp.md,
    "Defaults"; tests/gpisp/test_gpisp_defaults.py). Sensor-specific precision goes in per
    observation through :meth:`add`.

    A noise floor (1e-5 prior std, ``NOISE_FLOOR_REL``) keeps coincident contacts regular.
    """

    def __init__(
        self,
        length_scale: float = DEFAULT_LENGTH_SCALE,
        signal_std: float = DEFAULT_SIGNAL_STD,
        prior_mean: float = 1.0,
        value_noise_std: float = DEFAULT_VALUE_NOISE_STD,
        gradient_noise_std: float = DEFAULT_GRADIENT_NOISE_STD,
    ) -> None:
        self._l = _positive(length_scale, "length_scale")
        self._sp = _positive(signal_std, "signal_std")
        mu0 = as_finite_array(prior_mean, "prior_mean")
        if mu0.ndim != 0:
            raise InputError(f"prior_mean: expected a scalar, got shape {mu0.shape}")
        self._mu0 = float(mu0)
        self._vnoise_default = float(_noise(value_noise_std, "value_noise_std"))
        self._gnoise_default = float(_noise(gradient_noise_std, "gradient_noise_std"))
        self._n_points = 0
        self._origin = np.zeros(3)
        # Per-point storage, growable (rows beyond _n_points are unused).
        self._pts = np.empty((0, 3))  # world frame, as given
        self._pc = np.empty((0, 3))  # centred on _origin: keeps GEMM distance expansions exact
        self._nrm = np.empty((0, 3))
        self._vn = np.empty(0)
        self._gn = np.empty(0)
        self._val = np.empty(0)  # the observed f: 0 at a contact (add_values: any)
        # Observation space: R = L^-1 (lower, column-major), z = R (y - m), alpha = G^-1 (y - m)
        self._R = np.zeros((0, 0), order="F")
        self._z = np.empty(0)
        self._alpha = np.empty(0)
        self._coef = np.empty((0, 16))  # kernel.mean_gradient_coefficients of alpha
        # Runs [p0, p1, planar] of consecutive contacts, from 4 p0 in R's observation order:
        # interleaved (4 (p - p0) + c) or planar (c (p1 - p0) + p - p0).
        self._runs: list[list[Any]] = []
        # Query GEMM coefficients, one column per observation (in R's order): see _fill_query_coef.
        self._S = np.zeros((5, 0))
        self._Y = np.empty((0, kernel.CONTRACTION_COLUMNS))  # contraction_coefficients(pc)
        self._scratch: list[FloatArray] = []  # query work space, reused (see _query)

    # ------------------------------------------------------------------ properties
    @property
    def length_scale(self) -> float:
        """Kernel length scale sigma_w (metres)."""
        return self._l

    @property
    def signal_std(self) -> float:
        """Prior standard deviation sigma_p of f."""
        return self._sp

    @property
    def prior_mean(self) -> float:
        """Constant prior mean mu0."""
        return self._mu0

    @property
    def value_noise_std(self) -> float:
        """Default noise std of value observations."""
        return self._vnoise_default

    @property
    def gradient_noise_std(self) -> float:
        """Default noise std of each gradient component."""
        return self._gnoise_default

    @property
    def max_variance(self) -> float:
        """V_max = sigma_p^2: the prior variance, the supremum of V (the explore target)."""
        return self._sp * self._sp

    @property
    def n_contacts(self) -> int:
        """Number N of observed points conditioned on (contacts and value-only ones)."""
        return self._n_points

    def __len__(self) -> int:
        return self._n_points

    @property
    def observations(self) -> Observations:
        """Copies of the contacts held (points, normals, per-observation noise)."""
        n = self._n_points
        return Observations(self._pts[:n].copy(), self._nrm[:n].copy(), self._vn[:n].copy(),
                            self._gn[:n].copy(), self._val[:n].copy())

    def __repr__(self) -> str:
        return (f"GPISP(length_scale={self._l!r}, signal_std={self._sp!r}, prior_mean="
                f"{self._mu0!r}, value_noise_std={self._vnoise_default!r}, gradient_noise_std="
                f"{self._gnoise_default!r}; {self._n_points} contacts)")

    # ------------------------------------------------------------------ conditioning
    def add(
        self,
        points: FloatArray,
        normals: FloatArray,
        value_noise_std: float | FloatArray | None = None,
        gradient_noise_std: float | FloatArray | None = None,
    ) -> None:
        """Condition on contacts: f(p) = 0 and grad f(p) = n at each point (world frame, metres).

        Updates the posterior incrementally (block-append of L^-1; equal to a refit up to
        round-off).

        Args:
            points: (k, 3) contact points.
            normals: (k, 3) outward normals; normalised here. A zero (|n| < 1e-12) or
                non-finite normal raises InputError.
            value_noise_std: None (the model's default), a scalar, or (k,) per contact.
            gradient_noise_std: None, a scalar, or (k,): std of each gradient component.

        Raises:
            InputError: bad shapes, non-finite values, zero normals, negative noise.
            SolverError: the factorisation failed (should not happen thanks to the noise floor).
        """
        vn = self._vnoise_default if value_noise_std is None else value_noise_std
        gn = self._gnoise_default if gradient_noise_std is None else gradient_noise_std
        pts, nrm, vn, gn = check_contacts(points, normals, vn, gn)
        self._add_rows(pts, nrm, vn, gn, np.zeros(len(pts)))

    def extend(self, obs: Observations) -> None:
        """Add held observations (``GPISP.observations``, or rows of it) as they were, in
        their order: contacts and value-only rows (gpisp.storage.load, recordings)."""
        surface = np.asarray(obs.surface)[:, None]
        pts, nrm, vn, gn = check_contacts(obs.points, np.where(surface, obs.normals, 1.0),
                                          obs.value_noise_std, obs.gradient_noise_std)
        self._add_rows(pts, np.where(surface, nrm, 0.0), vn, gn,
                       as_finite_array(obs.values, "values", (len(pts),)))

    def add_values(self, points: FloatArray, values: float | FloatArray,
                   value_noise_std: float | FloatArray | None = None) -> None:
        """Condition on value-only observations f(p) = v (scalar or (k,), psi units ~ m) at
        (k, 3) points (world frame, m), e.g. swept free space seen outside (v > 0);
        value_noise_std: None (the default), a scalar or (k,). InputError for bad input.

        Each is stored as a contact with an uninformative gradient observation, grad f = 0
        with noise VALUE_ONLY_GRADIENT_NOISE_REL prior gradient stds (1e-6 of its information):
        value-only to that precision (tests/gpisp/test_gpisp_values.py), same queries."""
        pts = as_finite_array(points, "points", (None, 3))
        k = pts.shape[0]
        vals = check_values(values, k)
        vn = self._vnoise_default if value_noise_std is None else value_noise_std
        vn = np.broadcast_to(_noise(vn, "value_noise_std", k), (k,)).astype(np.float64)
        gn = np.full(k, VALUE_ONLY_GRADIENT_NOISE_REL * self._sp / self._l)
        self._add_rows(pts, np.zeros((k, 3)), vn, gn, vals)

    def _add_rows(self, pts: FloatArray, nrm: FloatArray, vn: FloatArray, gn: FloatArray,
                  vals: FloatArray) -> None:
        """Append k checked observations: points, unit (or zero) normals, noise stds, values."""
        k = pts.shape[0]
        if k == 0:
            return
        if self._n_points == 0:
            # Any fixed origin works (stationary kernel); near the data keeps expansions exact.
            self._origin = pts.mean(axis=0)

        n0 = self._n_points
        self._grow_points(n0 + k)
        self._pts[n0 : n0 + k] = pts
        self._pc[n0 : n0 + k] = pts - self._origin
        self._nrm[n0 : n0 + k] = nrm
        self._vn[n0 : n0 + k] = vn
        self._gn[n0 : n0 + k] = gn
        self._val[n0 : n0 + k] = vals
        self._grow_obs(4 * (n0 + k))
        self._append_block(n0, n0 + k)
        N = self._n_points
        self._coef = kernel.mean_gradient_coefficients(
            self._pc[:N], self._per_point(self._alpha[: 4 * N]), self._l
        )
        self._Y = kernel.contraction_coefficients(self._pc[:N])

    def _grow_points(self, needed: int) -> None:
        cap = self._pts.shape[0]
        if needed <= cap:
            return
        new = max(needed, int(1.5 * cap), 16)
        n = self._n_points
        for name, shape in (("_pts", (new, 3)), ("_pc", (new, 3)), ("_nrm", (new, 3)),
                            ("_vn", (new,)), ("_gn", (new,)), ("_val", (new,))):
            old = getattr(self, name)
            arr = np.empty(shape)
            arr[:n] = old[:n]
            setattr(self, name, arr)

    def _grow_obs(self, needed: int) -> None:
        cap = self._R.shape[0]
        if needed <= cap:
            return
        # Geometric growth (x1.25 at least, plus a fixed margin): amortised O(n) copy per row,
        # small next to the O(n^2) per row of the append itself, at a bounded memory overhead.
        new = max(needed + max(256, needed // 4), int(1.25 * cap))
        n = 4 * self._n_points  # rows factored so far
        R = np.zeros((new, new), order="F")  # calloc: untouched pages cost nothing
        R[:n, :n] = self._R[:n, :n]
        self._R = R
        for name in ("_z", "_alpha"):
            arr = np.zeros(new)
            arr[:n] = getattr(self, name)[:n]
            setattr(self, name, arr)
        S = np.zeros((5, new))
        S[:, :n] = self._S[:, :n]
        self._S = S

    # ------------------------------------------------------------------ observation order
    def _run_views(self, arr: FloatArray, p0: int, p1: int, planar: bool) -> FloatArray:
        """The observations of points p0..p1 (one run) of ``arr`` (..., 4N) as (..., k, 4)."""
        block = arr[..., 4 * p0 : 4 * p1]
        k = p1 - p0
        if planar:
            return block.reshape(*block.shape[:-1], 4, k).swapaxes(-1, -2)
        return block.reshape(*block.shape[:-1], k, 4)

    def _obs_index(self) -> IntArray:
        """(N, 4) int64: the position in R's order of each contact's [f, dx, dy, dz]."""
        if getattr(self, "_obs_cache", (None,))[0] != self._n_points:
            idx = self._per_point(np.arange(4 * self._n_points, dtype=float)).astype(np.int64)
            self._obs_cache = (self._n_points, np.ascontiguousarray(idx))
        return self._obs_cache[1]

    def _per_point(self, vec: FloatArray) -> FloatArray:
        """A (4N,) vector in R's observation order as (N, 4) [f, dx, dy, dz] per point."""
        if len(self._runs) == 1 and not self._runs[0][2]:
            return vec.reshape(-1, 4)
        out = np.empty((self._n_points, 4))
        for p0, p1, planar in self._runs:
            out[p0:p1] = self._run_views(vec, p0, p1, planar)
        return out

    def _fill_query_coef(self, p0: int, p1: int, planar: bool) -> None:
        """S's columns for the observations of points p0..p1 (kernel.fill_query_coefficients)."""
        kernel.fill_query_coefficients(self._run_views(self._S, p0, p1, planar), self._pc[p0:p1],
                                       self._l, self._sp)

    def _append_block(self, p0: int, p1: int) -> None:
        """Extend R = L^-1, z and alpha by the observations of points p0..p1 (p0 = current N).

        With G = [[G11, G12], [G21, G22]] and R11 = L11^-1 known (see _blas.append_rows):
        L21 = G21 R11^T, S = G22 - L21 L21^T = L22 L22^T, R22 = L22^-1, R21 = -R22 L21 R11,
        z2 = R22 (r2 - L21 z1), alpha1 += R21^T z2, alpha2 = R22^T z2.
        Everything happens in place in the buffer: no n x n copy. A fit is the same with n = 0.

        Observation order: a batch of at least PLANAR_MIN_BATCH contacts is stored planar
        ([f of all, dx of all, dy of all, dz of all]); smaller ones interleaved, merged with
        a preceding interleaved run. Any order within a batch is a valid factorisation order;
        planar lets a query build k* and weight G^-1 k* on contiguous planes (numpy's strided
        passes over the interleaved layout cost ~3x more per element here).
        """
        n = 4 * p0
        k = p1 - p0
        m = 4 * k
        planar = k >= PLANAR_MIN_BATCH
        pc_new = self._pc[p0:p1]
        floor_v = (NOISE_FLOOR_REL * self._sp) ** 2
        floor_g = (NOISE_FLOOR_REL * self._sp / self._l) ** 2
        noise = np.empty((k, 4))
        noise[:, 0] = np.maximum(self._vn[p0:p1] ** 2, floor_v)
        noise[:, 1:] = np.maximum(self._gn[p0:p1] ** 2, floor_g)[:, None]
        resid = np.empty((k, 4))  # y - m: value v - mu0 (v = 0 at a contact), gradient n - 0
        resid[:, 0] = self._val[p0:p1] - self._mu0
        resid[:, 1:] = self._nrm[p0:p1]
        if planar:
            noise, resid = noise.T, resid.T
        r2 = resid.reshape(m)

        a22 = self._R[n : n + m, n : n + m]
        # Written straight into the buffer; only its lower triangle is read (= the upper
        # triangle of the transposed view, which is the contiguous direction to write).
        kernel.obs_cov(pc_new, pc_new, self._l, self._sp, out=a22.T, upper_only=True,
                       a_planar=planar, b_planar=planar)
        a22[np.diag_indices(m)] += noise.reshape(m)
        if n > 0:
            a21 = self._R[n : n + m, :n]
            if 2 * m <= n:  # an incremental add: the faster left-side products
                a12 = self._R[:n, n : n + m]  # the upper triangle is free scratch space
                for q0, q1, pl in self._runs:
                    kernel.obs_cov(self._pc[q0:q1], pc_new, self._l, self._sp,
                                   out=a12[4 * q0 : 4 * q1], a_planar=pl, b_planar=planar)
                t = append_rows_via_upper(self._R[:n, :n], a12, a21, a22, offset=n,
                                          z1=self._z[:n])
            else:
                for q0, q1, pl in self._runs:
                    kernel.obs_cov(pc_new, self._pc[q0:q1], self._l, self._sp,
                                   out=a21[:, 4 * q0 : 4 * q1], a_planar=planar, b_planar=pl)
                t = append_rows(self._R[:n, :n], a21, a22, offset=n, z1=self._z[:n])
            assert t is not None  # z1 given: the forward-substituted rows
            r2 = r2 - t
        else:
            chol_inv_lower(a22)
        # Fresh (m, 1) columns: np.asfortranarray of a column view would alias the input.
        z2 = np.array(r2, dtype=np.float64).reshape(m, 1)
        trmm_lower(a22, z2, transpose=False)  # z2 = R22 (r2 - L21 z1)
        a2 = z2.copy()
        trmm_lower(a22, a2, transpose=True)  # alpha2 = R22^T z2
        if n > 0:
            self._alpha[:n] += self._R[n : n + m, :n].T @ z2[:, 0]  # R21^T z2
        self._z[n : n + m] = z2[:, 0]
        self._alpha[n : n + m] = a2[:, 0]
        # Only now that the factorisation succeeded: record the new observations' order.
        if not planar and self._runs and not self._runs[-1][2]:
            self._runs[-1][1] = p1
        else:
            self._runs.append([p0, p1, planar])
        self._fill_query_coef(p0, p1, planar)
        self._n_points = p1

    # ------------------------------------------------------------------ queries
    def _points(self, points: FloatArray) -> FloatArray:
        return as_finite_array(points, "points", (None, 3)) - self._origin

    def _chunks(self, M: int) -> list[slice]:
        per = max(64, _QUERY_CHUNK_BYTES // (8 * 4 * max(self._n_points, 1)))
        return [slice(i, min(i + per, M)) for i in range(0, M, per)] or [slice(0, 0)]

    def query_mean(self, points: FloatArray) -> FloatArray:
        """Posterior mean psi at (M, 3) points (world frame, metres); returns (M,)."""
        x = self._points(points)
        N = self._n_points
        out = np.full(x.shape[0], self._mu0)
        if N == 0:
            return out
        pc = self._pc[:N]
        C = self._coef[:, :4]
        inv_l2 = 1.0 / (self._l * self._l)
        for sl in self._chunks(x.shape[0]):
            e = kernel.sq_exp(x[sl], pc, self._l, self._sp)
            P = e @ C
            out[sl] += P[:, 0] + inv_l2 * np.einsum("mj,mj->m", x[sl], P[:, 1:4])
        return out

    def query_mean_grid(self, xs: FloatArray, ys: FloatArray, zs: FloatArray) -> FloatArray:
        """psi on the regular grid xs x ys x zs (1-D node coordinates, world frame, metres).

        Returns (len(xs), len(ys), len(zs)), equal to :meth:`query_mean` at the nodes. The
        kernel factorises over axes, exp(-|x - s|^2 / 2l^2) = prod_d exp(-(x_d - s_d)^2 / 2l^2),
        so only (nx + ny + nz) N exponentials are needed and the rest is one GEMM per x-slab:
        ~20x faster than evaluating the nodes as points (the meshing hot path).
        """
        axes = [as_finite_array(a, name, (None,))
                for a, name in ((xs, "xs"), (ys, "ys"), (zs, "zs"))]
        nx, ny, nz = (a.shape[0] for a in axes)
        N = self._n_points
        out = np.full((nx, ny, nz), self._mu0)
        if N == 0 or out.size == 0:
            return out
        c = [axes[d] - self._origin[d] for d in range(3)]  # centred, like the stored contacts
        out += kernel.mean_grid(c, self._pc[:N], self._coef, self._l, self._sp)
        return out

    def query_mean_gradient(self, points: FloatArray) -> MeanGradient:
        """psi (M,) and grad psi (M, 3) at (M, 3) points: one GEMM, no variance (hot path)."""
        mean, grad, _ = self._mean_reads(points, hessian=False)
        return MeanGradient(mean, grad)

    def query_mean_hessian(self, points: FloatArray) -> MeanGradientHessian:
        """psi (M,), grad psi (M, 3) and the analytic Hessian of psi (M, 3, 3), 1/m, at (M, 3)
        points (world frame, metres); kernel.mean_gradient_hessian_from has the formulas."""
        mean, grad, hess = self._mean_reads(points, hessian=True)
        return MeanGradientHessian(mean, grad, cast(FloatArray, hess))  # asked for: not None

    def _mean_reads(self, points: FloatArray, hessian: bool
                    ) -> tuple[FloatArray, FloatArray, FloatArray | None]:
        x = self._points(points)
        return kernel.mean_reads(x, self._pc[:self._n_points], self._coef, self._l, self._sp,
                                 self._mu0, hessian, self._chunks(x.shape[0]))

    def query(self, points: FloatArray, *, clip_variance: bool = True) -> Query:
        """The full posterior at (M, 3) points in one batched call (world frame, metres).

        Args:
            points: (M, 3) query points.
            clip_variance: clip V to [0, sp^2]. Near contacts V ~ 1e-8 and round-off can
                produce values of order -1e-15; pass False to see the raw values.

        Returns:
            :class:`Query` with mean (M,), gradient (M, 3), variance (M,) and
            variance_gradient (M, 3). With no contacts: the prior (mu0, 0, sp^2, 0).
        """
        return self._query(points, with_gradient=True, clip=clip_variance)

    def query_variance(self, points: FloatArray, *, clip_variance: bool = True) -> FloatArray:
        """V (M,) only at (M, 3) points: half the cost of :meth:`query` (one triangular product)."""
        return self._query(points, with_gradient=False, clip=clip_variance).variance

    def _query(self, points: FloatArray, with_gradient: bool, clip: bool) -> Query:
        x = self._points(points)
        M, N = x.shape[0], self._n_points
        sp2 = self._sp * self._sp
        mean: FloatArray = np.full(M, self._mu0, dtype=float)
        grad = np.zeros((M, 3))
        var = np.full(M, sp2)
        vgrad = np.zeros((M, 3))
        if N == 0:
            return Query(mean, grad, var, vgrad)
        if M * 16 * N * N <= COMPILED_QUERY_WORK and with_gradient and kernels.compiled():
            mean += kernel.small_posterior(x, self._pc[:N], self._coef, self._R[:4 * N, :4 * N],
                                           self._obs_index(), self._l, self._sp, grad, var, vgrad)
            return Query(mean, grad, np.clip(var, 0.0, sp2) if clip else var, vgrad)
        chunks = self._chunks(M)
        rows = chunks[0].stop - chunks[0].start
        prows = min(rows, max(16, _PASS_BLOCK_ELEMS // (4 * N)))  # as kernel.row_blocks
        size = 4 * N * rows + N * rows + 4 * prows * N
        # Work space is kept between queries: a fresh 6 MB array costs ~1.5 ms of page faults
        # per query here. Taken from a pool (list.pop is atomic), so concurrent queries on one
        # model each get their own.
        try:
            flat = self._scratch.pop()
        except IndexError:
            flat = np.empty(0)
        if flat.size < size:
            flat = np.empty(size)
        work = flat[: 4 * N * rows].reshape(rows, 4 * N)  # k*, L^-1 k*, G^-1 k*
        E = flat[4 * N * rows : 5 * N * rows].reshape(rows, N)
        planes = flat[5 * N * rows : size].reshape(4, prows, N) if with_gradient else None
        for sl in chunks:
            m = sl.stop - sl.start
            self._query_chunk(x[sl], work[:m], E[:m], planes, mean[sl], grad[sl], var[sl],
                              vgrad[sl])
        self._scratch.append(flat)
        if clip:
            np.clip(var, 0.0, sp2, out=var)
        return Query(mean, grad, var, vgrad)

    def _query_chunk(self, x: FloatArray, K: FloatArray, E: FloatArray,
                     planes: FloatArray | None, mean: FloatArray, grad: FloatArray,
                     var: FloatArray, vgrad: FloatArray) -> None:
        """The posterior at the m points x (m, 3) (centred) into the given (m, ...) outputs.

        K (m, 4N) is work space (C order: K.T is the column-major (4N, m) block trmm wants),
        E (m, N) and planes (4, rows, N) too (rows: a pass block; None: V only). In R's order,
        one GEMM [x, 1, -|x|^2/2l^2] @ S gives the log-kernel argument of every value
        observation and (x_j - xs_j) / l^2 of every gradient one; exp of the first, times E
        for the others, is k*. E serves psi and grad psi (one more GEMM); V = sp^2 -
        |L^-1 k*|^2; grad V contracts G^-1 k* weighted by E (kernel.contract_dk_moments)."""
        m, N = x.shape[0], self._n_points
        n = 4 * N
        inv2l2 = 0.5 / (self._l * self._l)
        S = self._S[:, :n]
        # The elementwise passes run on row blocks small enough to stay in L2 between passes;
        # the products below use the whole chunk (trmm loses ~5-10 % below ~300 columns).
        blocks = kernel.row_blocks(m, n, _PASS_BLOCK_ELEMS)
        xh = np.empty((m, 5))
        xh[:, :3] = x
        xh[:, 3] = 1.0
        xh[:, 4] = -inv2l2 * np.einsum("ij,ij->i", x, x)
        for b in blocks:
            Kb, Eb = K[b], E[b]
            np.matmul(xh[b], S, out=Kb)
            for p0, p1, planar in self._runs:
                v = self._run_views(Kb, p0, p1, planar)  # (rows, k, 4)
                ev, er = v[:, :, 0], Eb[:, p0:p1]
                # E goes through its own array: numpy copies an operand that shares a buffer
                # with a different output view (K's planes), which costs ~3x here. No cap at
                # sp^2 (unlike kernel.sq_exp): the argument's round-off, ~1e-15 at a contact,
                # moves E, V and grad V by ~1e-15 relatively, and np.minimum here cost as
                # much as the exp.
                np.exp(ev, out=er)
                ev[...] = er
                for j in range(1, 4):
                    np.multiply(v[:, :, j], er, out=v[:, :, j])
        if planes is not None:
            dpsi, g = kernel.mean_gradient_from(x, E, self._coef, self._l)
            mean += dpsi
            grad[...] = g
        R = self._R[:n, :n]
        A = K.T  # (n, m) column-major view of the C-ordered (m, n) k*
        trmm_lower(R, A, transpose=False)  # A = L^-1 k*
        var -= np.einsum("mi,mi->m", K, K)
        if planes is None:
            return
        trmm_lower(R, A, transpose=True)  # A = L^-T L^-1 k* = G^-1 k*
        T0 = np.empty((m, 4))
        Tg = np.empty((3, m, kernel.CONTRACTION_COLUMNS))
        for b in blocks:
            Kb, Eb, Pb = K[b], E[b], planes[:, : b.stop - b.start]
            for p0, p1, planar in self._runs:
                v = self._run_views(Kb, p0, p1, planar)
                for c in range(4):
                    np.multiply(v[:, :, c], Eb[:, p0:p1], out=Pb[c, :, p0:p1])
            kernel.contraction_moments(Pb, self._Y, T0[b], Tg[:, b])
        g = kernel.contract_dk_from_moments(x, T0, Tg, self._l)
        np.multiply(g, -2.0, out=vgrad)

    # ------------------------------------------------------------------ copy, save, load
    def copy(self) -> GPISP:
        """An independent deep copy (same capacity, so adds on the copy do not re-allocate)."""
        new = GPISP.__new__(GPISP)
        new.__dict__.update(self.__dict__)
        for name in ("_origin", "_pts", "_pc", "_nrm", "_vn", "_gn", "_val", "_z", "_alpha",
                     "_coef", "_S", "_Y"):
            setattr(new, name, getattr(self, name).copy())
        new._runs = [list(run) for run in self._runs]
        new._scratch = []
        new._R = self._R.copy(order="F")
        return new

    def save(self, path: str | os.PathLike[str]) -> None:
        """Write hyperparameters and contacts to ``path`` as .npz (gpisp.storage.save)."""
        from uagrasp.gpisp.storage import save

        save(self, path)

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> GPISP:
        """Read a model written by :meth:`save`, refitted from its contacts (InputError for a
        missing or malformed file; gpisp.storage.load)."""
        from uagrasp.gpisp.storage import load

        return load(path, cls)
