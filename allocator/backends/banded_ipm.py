r"""Primal-dual interior-point method for block-banded ("staged") LPs.

Solves the :class:`~allocator.formulations.staged.StagedLP`

.. math::
    \min_{z}\; c^\top z \quad\text{s.t.}\quad A z + w = e,\; w \ge 0,
    \qquad z = (y_0, \dots, y_{T-1}, s),

whose rows of sample ``t`` read :math:`G_t y_t + F_t y_{t-1} + g_t s`. Its dual is
:math:`\max_\lambda -e^\top\lambda` s.t. :math:`A^\top\lambda + c = 0,\ \lambda \ge 0`.

Each Mehrotra predictor-corrector iteration solves the normal equations
:math:`A^\top D A\, \Delta z = r` with :math:`D = \Lambda W^{-1}`. Without the column of
``s`` the matrix is block-tridiagonal (blocks ``p x p``); it is factored by a block Cholesky
(compiled kernels, or LAPACK/BLAS per block for large blocks; the numpy path assembles LAPACK
banded storage, bandwidth ``2p - 1``, for ``dpbtrf``). The column of ``s`` (an arrow) is
eliminated by a Schur complement: one extra right-hand side per factorisation. The factor is
not regularised beyond rounding (``Settings.ipm_factor_reg``); it preconditions an iterative
refinement of every late Newton direction against the unreduced system (:func:`_kkt_refine`),
which keeps the dual residual near 1e-14 however long the trajectory. Cost per iteration is
:math:`O(T (r p^2 + p^3))`.

The reported ``dual_objective`` is the dual objective of a multiplier made exactly dual
feasible (to rounding) by a final weighted projection when that succeeds (``certified``);
callers with a leg structure build a valid bound from the multipliers themselves
(:func:`~allocator.formulations.staged.trajectory_dual_bound`).
"""

from __future__ import annotations

import dataclasses
import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..errors import NumericalError, SolveCancelled
from ..formulations.staged import StagedLP
from ..result import Status
from ..settings import Settings

__all__ = ["StagedSolution", "solve_staged"]

log = logging.getLogger(__name__)

_CHUNK = 2048  # samples per block of the vectorised products (bounds temporaries)


@dataclass(frozen=True)
class StagedSolution:
    """Result of :func:`solve_staged`.

    Attributes
    ----------
    y : (T, p)
        Per-sample variables (scaled units of the :class:`StagedLP`).
    s : float
        Global scalar (0 if the LP has none).
    objective : float [N]
        Primal objective times ``objective_scale``.
    dual_objective : float [N]
        Lower bound on the optimum from a dual-feasible multiplier (see ``certified``).
    iterations : int
    status : Status
        ``OPTIMAL``, ``MAX_ITER``, ``NUMERICAL_ERROR``, ``INFEASIBLE`` or ``UNBOUNDED``.
    solve_time : float [s]
    primal_residual, dual_residual, gap : float
        Final relative primal/dual residuals and relative gap.
    lam : (T, r) or None
        Row multipliers (``>= 0``) of the best iterate, projected towards dual feasibility
        (:math:`A^\top\\lambda + c \approx 0`) and clipped at zero; for a leg-structured LP
        :func:`allocator.formulations.staged.trajectory_dual_bound` turns them into a valid
        lower bound whatever their residual (weak duality by summation by parts).
    slack : (T, r) or None
        Row slacks ``w = e - A z`` of the best iterate (what a continuation from it starts
        with, see ``fix_global``).
    certified : bool
        Whether ``dual_objective`` comes from a multiplier projected to exact dual feasibility
        (to rounding; a valid lower bound). If the projection fails it is the raw LP dual
        objective of the iterate, which is only approximately a bound.
    """

    y: np.ndarray
    s: float
    objective: float
    dual_objective: float
    iterations: int
    status: Status
    solve_time: float
    primal_residual: float = np.nan
    dual_residual: float = np.nan
    gap: float = np.nan
    certified: bool = False
    lam: np.ndarray | None = None
    slack: np.ndarray | None = None

    @property
    def relative_gap(self) -> float:
        """``(objective - dual_objective) / max(|objective|, |dual_objective|)``."""
        den = max(abs(self.objective), abs(self.dual_objective), 1e-300)
        return (self.objective - self.dual_objective) / den


# ------------------------------------------------------------------------------ operator
class _NumpyFactor:
    """``factor`` of the numpy operators: banded LAPACK Cholesky of their ``normal`` blocks."""

    def factor(self, D: np.ndarray, reg: float = 1e-13) -> _Factor:
        """Regularised factor of ``A^T D A`` (see :class:`_Factor`)."""
        return _Factor(*self.normal(D), self.has_s, reg)


class _DenseOperator(_NumpyFactor):
    """Products with ``A``, ``A^T`` and ``A^T D A`` of a :class:`StagedLP` (dense blocks)."""

    kind = "numpy-dense"

    def __init__(self, slp: StagedLP):
        G, F = slp.G, slp.F  # full blocks (built from the leg structure if there is one)
        self.T, self.r, self.p = G.shape
        self.has_s = slp.has_global
        self.G = np.ascontiguousarray(G)
        self.GT = np.ascontiguousarray(G.transpose(0, 2, 1))
        # rows that ever couple to the previous sample / to s
        self.fr = np.flatnonzero(np.any(F != 0, axis=(0, 2)))
        self.F = np.ascontiguousarray(F[:, self.fr, :])
        self.GFT = np.ascontiguousarray(self.GT[:, :, self.fr])
        self.FT = np.ascontiguousarray(self.F.transpose(0, 2, 1))
        self.gr = np.flatnonzero(np.any(slp.g != 0, axis=0)) if self.has_s else np.zeros(0, int)
        self.g = np.ascontiguousarray(slp.g[:, self.gr])

    def _chunks(self):
        for a in range(0, self.T, _CHUNK):
            yield slice(a, min(a + _CHUNK, self.T))

    def apply(self, y: np.ndarray, s: float) -> np.ndarray:
        """``A z`` as ``(T, r)``."""
        out = np.matmul(self.G, y[:, :, None])[:, :, 0]
        if self.fr.size and self.T > 1:
            out[1:, self.fr] += np.matmul(self.F[1:], y[:-1, :, None])[:, :, 0]
        if self.has_s and self.gr.size:
            out[:, self.gr] += self.g * s
        return out

    def apply_t(self, lam: np.ndarray) -> tuple[np.ndarray, float]:
        """``A^T lambda`` as ``((T, p), scalar)``."""
        out = np.matmul(self.GT, lam[:, :, None])[:, :, 0]
        if self.fr.size and self.T > 1:
            out[:-1] += np.matmul(self.FT[1:], lam[1:, self.fr, None])[:, :, 0]
        s = float(np.sum(self.g * lam[:, self.gr])) if self.has_s else 0.0
        return out, s

    def normal(self, D: np.ndarray):
        """Blocks of ``A^T D A``: diagonal ``(T, p, p)``, sub-diagonal ``(T, p, p)`` (block
        ``(t, t-1)`` at index ``t``), arrow column ``(T, p)`` and corner scalar."""
        T, p = self.T, self.p
        Md = np.empty((T, p, p))
        Mo = np.zeros((T, p, p))
        for sl in self._chunks():
            Md[sl] = np.matmul(self.GT[sl] * D[sl, None, :], self.G[sl])
        if self.fr.size and T > 1:
            Dr = D[:, self.fr]
            for sl in self._chunks():
                FTD = self.FT[sl] * Dr[sl, None, :]
                lo = max(sl.start, 1)
                FF = np.matmul(FTD, self.F[sl])
                Mo[lo : sl.stop] = np.matmul(
                    self.GFT[lo : sl.stop] * Dr[lo : sl.stop, None, :], self.F[lo : sl.stop]
                )
                # F_t^T D_t F_t belongs to the block of y_(t-1)
                idx = np.arange(sl.start, sl.stop)
                keep = idx >= 1
                Md[idx[keep] - 1] += FF[keep]
        k = np.zeros((T, p))
        kappa = 0.0
        if self.has_s and self.gr.size:
            Dg = D[:, self.gr] * self.g
            k = np.matmul(self.GT[:, :, self.gr], Dg[:, :, None])[:, :, 0]
            if self.fr.size and T > 1:
                # rows in both fr and gr couple y_(t-1) with s
                common, ia, ib = np.intersect1d(self.fr, self.gr, return_indices=True)
                if common.size:
                    k[:-1] += np.matmul(self.FT[1:][:, :, ia], Dg[1:, ib, None])[:, :, 0]
            kappa = float(np.sum(Dg * self.g))
        return Md, Mo, k, kappa


class _LegOperator(_NumpyFactor):
    r"""Products with ``A``, ``A^T``, ``A^T D A`` using a :class:`LegStructure`.

    Every ``x`` part of a row is ``a_ti`` (or ``b_ti``) times a row of :math:`C_{1,t}`
    (:math:`C_{1,t-1}`), so :math:`A^\top D A` restricted to ``x`` needs only the products
    :math:`C_{1,t}^\top \operatorname{diag}(d) C_{1,t'}` with per-leg weights ``d``; the other
    columns ``q`` (``h``, ``u``) are kept dense (``nq = p - m`` of them).
    """

    kind = "numpy"

    def __init__(self, slp: StagedLP):
        legs = slp.legs
        self.T, self.r, self.p = slp.n_samples, slp.n_rows, slp.n_vars
        self.m = slp.n_null
        self.has_s = slp.has_global
        T, n, m = legs.basis.shape
        self.C1 = np.ascontiguousarray(legs.basis)
        self.C1T = np.ascontiguousarray(legs.basis.transpose(0, 2, 1))
        leg = np.asarray(legs.leg)
        self.leg = np.where(leg >= 0, leg, 0)
        self.sel = np.zeros((self.r, n))
        self.sel[np.flatnonzero(leg >= 0), leg[leg >= 0]] = 1.0
        self.a = np.where(leg >= 0, legs.a, 0.0)
        self.b = np.where(leg >= 0, legs.b, 0.0)
        self.Gq = np.ascontiguousarray(slp.Gq)
        nq = self.Gq.shape[2]
        self.GqGq = np.ascontiguousarray(
            (self.Gq[:, :, :, None] * self.Gq[:, :, None, :]).reshape(T, self.r, nq * nq)
        )
        Fq = slp.Fq
        self.has_fq = bool(np.any(Fq))
        self.Fq = np.ascontiguousarray(Fq) if self.has_fq else None
        self.g = np.ascontiguousarray(slp.g) if self.has_s else None

    def apply(self, y: np.ndarray, s: float) -> np.ndarray:
        m = self.m
        xi = _bmv(self.C1, y[:, :m])[:, self.leg]
        out = self.a * xi
        out[1:] += self.b[1:] * xi[:-1]
        out += _bmv(self.Gq, y[:, m:])
        if self.has_fq:
            out[1:] += _bmv(self.Fq[1:], y[:-1, m:])
        if self.has_s:
            out += self.g * s
        return out

    def apply_t(self, lam: np.ndarray) -> tuple[np.ndarray, float]:
        v = (self.a * lam) @ self.sel
        v[:-1] += (self.b[1:] * lam[1:]) @ self.sel
        out = np.empty((self.T, self.p))
        out[:, : self.m] = _bvm(v, self.C1)
        out[:, self.m :] = _bvm(lam, self.Gq)
        if self.has_fq:
            out[:-1, self.m :] += _bvm(lam[1:], self.Fq[1:])
        s = float(np.sum(self.g * lam)) if self.has_s else 0.0
        return out, s

    def normal(self, D: np.ndarray):
        T, p, m = self.T, self.p, self.m
        sel, a, b, Gq = self.sel, self.a, self.b, self.Gq
        aD, bD = a * D, b * D
        dd = (a * aD) @ sel
        dd[:-1] += (b * bD)[1:] @ sel
        dgf = (a * bD) @ sel
        Md = np.empty((T, p, p))
        Mo = np.zeros((T, p, p))
        Md[:, :m, :m] = np.matmul(self.C1T * dd[:, None, :], self.C1)
        Mo[1:, :m, :m] = np.matmul(self.C1T[1:] * dgf[1:, None, :], self.C1[:-1])
        # x_t with q_t:  C1_t^T [Sel^T (a D Gq)_t + Sel^T (b D Fq)_(t+1)]
        nq = p - m
        DGq = D[:, :, None] * Gq
        # P[t] = (a D Gq)_t^T Sel: (T, nq, n)
        P = _legsum(aD[:, :, None] * Gq, sel)
        Mqq = np.matmul(D[:, None, :], self.GqGq)[:, 0].reshape(T, nq, nq)
        if self.has_fq:
            Fq = self.Fq
            DFq = D[:, :, None] * Fq
            P[:-1] += _legsum(bD[1:, :, None] * Fq[1:], sel)
            Mqq[:-1] += np.matmul(DFq[1:].transpose(0, 2, 1), Fq[1:])
            # off-diagonal x_t with q_(t-1) and q_t with q_(t-1)
            Pf = _legsum(aD[1:, :, None] * Fq[1:], sel)
            Mo[1:, :m, m:] = np.matmul(self.C1T[1:], Pf.transpose(0, 2, 1))
            Mo[1:, m:, m:] = np.matmul(DGq[1:].transpose(0, 2, 1), Fq[1:])
        Mqx = np.matmul(P, self.C1)
        Md[:, m:, :m] = Mqx
        Md[:, :m, m:] = Mqx.transpose(0, 2, 1)
        Md[:, m:, m:] = Mqq
        # off-diagonal q_t with x_(t-1): (b D Gq)_t^T Sel C1_(t-1)
        Pb = _legsum(bD[1:, :, None] * Gq[1:], sel)
        Mo[1:, m:, :m] = np.matmul(Pb, self.C1[:-1])
        k = np.zeros((T, p))
        kappa = 0.0
        if self.has_s:
            Dg = D * self.g
            v = (a * Dg) @ sel
            v[:-1] += (b * Dg)[1:] @ sel
            k[:, :m] = _bvm(v, self.C1)
            k[:, m:] = _bvm(Dg, Gq)
            if self.has_fq:
                k[:-1, m:] += _bvm(Dg[1:], self.Fq[1:])
            kappa = float(np.sum(Dg * self.g))
        return Md, Mo, k, kappa


def _bmv(A: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Batched ``A[t] @ x[t]``: (T, i, j), (T, j) -> (T, i)."""
    return np.matmul(A, x[:, :, None])[:, :, 0]


def _bvm(x: np.ndarray, A: np.ndarray) -> np.ndarray:
    """Batched ``x[t] @ A[t]``: (T, i), (T, i, j) -> (T, j)."""
    return np.matmul(x[:, None, :], A)[:, 0]


def _legsum(X: np.ndarray, sel: np.ndarray) -> np.ndarray:
    """``X[t]^T sel`` for ``X`` (T, r, q), ``sel`` (r, n): one GEMM, result (T, q, n)."""
    T, r, q = X.shape
    return (X.transpose(0, 2, 1).reshape(T * q, r) @ sel).reshape(T, q, -1)


def _np_step_lengths(w, dw, lam, dl) -> tuple[float, float]:
    return _step(w, dw), _step(lam, dl)


def _np_direction_rhs(D, rc, lam, rp):
    return D * (rc / lam - rp)


def _np_direction_duals(D, Adz, q, rc, w, lam):
    dl = D * Adz - q
    return dl, (-rc - w * dl) / lam


def _np_residual_stats(Az, w, e, lam):
    rp = Az + w - e
    return rp, float(np.max(np.abs(rp))), float(np.sum(e * lam)), float(np.sum(w * lam))


def _np_affine_mu(w, dw, lam, dl, ap, ad) -> float:
    return float(np.sum((w + ap * dw) * (lam + ad * dl)))


def _np_combined_target(w, lam, dw, dl, shift):
    return w * lam + dw * dl - shift


def _np_corrector_target(w, dw, lam, dl, at, target, rc):
    v = (w + at * dw) * (lam + at * dl)
    return rc - np.maximum(np.clip(v, 0.1 * target, 10.0 * target) - v, -10.0 * target)


def _np_advance(v, dv, a, floor=1e-300):
    v = v + a * dv
    return np.maximum(v, floor) if np.isfinite(v).all() else None


try:  # compiled kernels (optional: numba)
    from ._ipm_kernels import (
        LegKernelOperator,
        advance,
        affine_mu,
        combined_target,
        corrector_target,
        direction_duals,
        direction_rhs,
        residual_stats,
        step_lengths,
    )
except ImportError:  # pragma: no cover - exercised only without numba
    LegKernelOperator = None
    step_lengths = _np_step_lengths
    direction_rhs = _np_direction_rhs
    direction_duals = _np_direction_duals
    residual_stats = _np_residual_stats
    affine_mu = _np_affine_mu
    combined_target = _np_combined_target
    corrector_target = _np_corrector_target
    advance = _np_advance


_Op = _DenseOperator | _LegOperator  # or LegKernelOperator (same interface)


def _operator(slp: StagedLP, settings: Settings):
    """The structured operator when the LP carries a leg-structure hint, else the dense one.

    With a leg structure, ``settings.kernels`` picks the compiled (numba) or the numpy
    implementation; ``"auto"`` is numba when it is installed.
    """
    if slp.legs is None:
        return _DenseOperator(slp)
    kernels = settings.kernels
    if kernels == "numba" and LegKernelOperator is None:
        raise ImportError("Settings.kernels='numba' but numba is not installed")
    if kernels == "numpy" or LegKernelOperator is None:
        return _LegOperator(slp)
    return LegKernelOperator(slp, blas_min_block=settings.blas_min_block)


# --------------------------------------------------------------------------- factorisation
def _banded(Md: np.ndarray, Mo: np.ndarray) -> np.ndarray:
    """Lower banded storage ``ab[i, j] = M[j + i, j]`` (``i < 2p``) of the block-tridiagonal M.

    Column ``j = t p + b`` holds block column ``t`` of ``Q_t = [Md_t; Mo_(t+1); 0]`` from row
    ``b`` on: ``ab[i, t p + b] = Q_t[b + i, b]``, read through one strided view of the stacked
    ``Q`` (the zero third block covers ``b + i >= 2p``, outside the block tridiagonal). The
    result is Fortran-ordered (what LAPACK takes without a copy).
    """
    T, p, _ = Md.shape
    Q = np.empty((T, 3 * p, p))
    Q[:, :p] = Md
    Q[:-1, p : 2 * p] = Mo[1:]
    Q[-1, p : 2 * p] = 0.0
    Q[:, 2 * p :] = 0.0
    it = Q.itemsize
    view = np.lib.stride_tricks.as_strided(
        Q, shape=(T, p, 2 * p), strides=(3 * p * p * it, (p + 1) * it, p * it), writeable=False
    )
    return np.ascontiguousarray(view).reshape(T * p, 2 * p).T  # [t, b, i] -> ab[i, t p + b]


class _Factor:
    """Regularised Cholesky factor of the arrow matrix ``[[K, k], [k^T, kappa]]``.

    ``K`` (block-tridiagonal) is Jacobi-scaled to unit diagonal, so the regularisation
    ``reg`` is relative; it is raised a hundredfold while LAPACK reports a non-positive pivot.
    """

    def __init__(self, Md, Mo, k, kappa, has_s: bool, reg: float = 1e-13):
        T, p, _ = Md.shape
        self.shape = (T, p)
        diag = np.diagonal(Md, axis1=1, axis2=2)
        if not (np.isfinite(Md).all() and np.isfinite(Mo).all()) or not (diag > 0).any():
            raise NumericalError("ipm", "normal matrix is not finite or has no positive diagonal")
        sc = 1.0 / np.sqrt(np.maximum(diag, 1e-30 * float(diag.max())))
        from scipy.linalg import lapack  # on first use (the compiled kernels do not need it)

        Ms = Md * sc[:, :, None] * sc[:, None, :]
        Ms[:, np.arange(p), np.arange(p)] += reg
        Os = np.zeros_like(Mo)
        Os[1:] = Mo[1:] * sc[1:, :, None] * sc[:-1, None, :]
        self.scale = sc.reshape(-1)
        delta = reg
        for _ in range(8):
            c, info = lapack.dpbtrf(_banded(Ms, Os), lower=1, overwrite_ab=1)
            if info == 0:
                break
            Ms[:, np.arange(p), np.arange(p)] += 99.0 * delta
            delta *= 100.0
        else:
            raise NumericalError("ipm", f"banded Cholesky failed (info={info})")
        if delta > reg:
            log.debug("banded Cholesky regularised to %.1e", delta)
        self.c = c
        self.delta = delta
        self.has_s = has_s
        if has_s:
            self.k = k.reshape(-1)
            self.v = self._solve_k(self.k)
            self.sigma = kappa - float(self.k @ self.v)
            floor = 1e-14 * max(abs(kappa), 1e-300)
            if not self.sigma > floor:
                self.sigma = floor + max(self.sigma, 0.0)

    def _solve_k(self, rhs: np.ndarray) -> np.ndarray:
        from scipy.linalg import lapack

        x, info = lapack.dpbtrs(self.c, (self.scale * rhs)[:, None], lower=1, overwrite_b=1)
        if info != 0:
            raise NumericalError("ipm", f"banded solve failed (info={info})")
        return self.scale * x[:, 0]

    def solve(self, ry: np.ndarray, rs: float) -> tuple[np.ndarray, float]:
        u = self._solve_k(ry.reshape(-1))
        if not self.has_s:
            return u.reshape(self.shape), 0.0
        ds = (rs - float(self.k @ u)) / self.sigma
        return (u - self.v * ds).reshape(self.shape), ds


def _normal_solve(op: _Op, D: np.ndarray, fac: _Factor, ry, rs, refine: int = 2):
    """Solve ``A^T D A dz = (ry, rs)`` with the factor, plus up to
    ``refine`` steps of iterative refinement."""
    dy, ds = fac.solve(ry, rs)
    scale = max(float(np.max(np.abs(ry), initial=0.0)), abs(rs), 1e-300)
    for _ in range(refine):
        My, Ms = op.apply_t(D * op.apply(dy, ds))
        ey, es = ry - My, rs - Ms
        err = max(float(np.max(np.abs(ey), initial=0.0)), abs(es))
        if err <= 1e-14 * scale:
            break
        cy, cs = fac.solve(ey, es)
        dy, ds = dy + cy, ds + cs
    return dy, ds


def _step(v: np.ndarray, dv: np.ndarray) -> float:
    """Largest ``a`` with ``v + a dv >= 0`` (``inf`` if none bounds it)."""
    ratio = np.divide(-v, dv, out=np.full_like(v, np.inf), where=dv < 0)
    return float(ratio.min())


def _initial_point(op: _Op, e: np.ndarray, c: np.ndarray, cg: float):
    """Mehrotra's starting point from least-squares estimates (normal matrix with D = 1)."""
    ones = np.ones_like(e)
    fac = op.factor(ones)
    ry, rs = op.apply_t(e)
    y, s = _normal_solve(op, ones, fac, ry, rs)
    w = e - op.apply(y, s)
    vy, vs = _normal_solve(op, ones, fac, -c, -cg)
    lam = -op.apply(vy, vs)
    w = w + max(-1.5 * float(w.min()), 0.0)
    lam = lam + max(-1.5 * float(lam.min()), 0.0)
    wl = float(np.sum(w * lam))
    w = w + 0.5 * wl / max(float(lam.sum()), 1e-300)
    lam = lam + 0.5 * wl / max(float(w.sum()), 1e-300)
    floor = 1e-2 * max(1.0, float(np.max(np.abs(e))))
    return y, s, np.maximum(w, floor), np.maximum(lam, 1e-2)


def _projected(op: _Op, lam: np.ndarray, c: np.ndarray, cg: float) -> np.ndarray | None:
    r"""``lam`` projected onto :math:`A^\top\lambda + c = 0` with weights :math:`\lambda`:
    :math:`\lambda - \Lambda A (A^\top \Lambda A)^{-1} (A^\top\lambda + c)` (``None`` if the
    factorisation fails). Entries may turn slightly negative; a caller's weak-duality bound
    clips or charges them."""
    ry, rs = op.apply_t(lam)
    try:
        fac = op.factor(lam, reg=1e-14)
        vy, vs = _normal_solve(op, lam, fac, ry + c, rs + cg, refine=2)
    except NumericalError:
        return None
    out = lam - lam * op.apply(vy, vs)
    return out if np.isfinite(out).all() else None


def _purified(op: _Op, lam: np.ndarray, w: np.ndarray, c: np.ndarray, cg: float,
              ratio: float, rounds: int = 3) -> np.ndarray | None:
    r"""``lam`` kept only on the rows it calls active (:math:`\lambda_i > r\,w_i`, ``r =
    ratio``) and projected there onto :math:`A^\top\lambda + c = 0` (weights
    :math:`\lambda`, so the rows set to zero stay zero); rows whose multiplier turns
    negative are dropped too and the projection repeated, at most ``rounds`` times. Returns
    the last projection clipped at zero (``None`` if a factorisation fails).

    At a well-centred iterate every product :math:`w_i\lambda_i` is about ``mu``, so the
    complementarity that a weak-duality bound pays is ``mu`` times the number of rows; on
    the active rows alone it is a fraction of that. The arithmetic is the projection's, and
    the bound the caller builds from the result is valid whatever it holds.
    """
    cur = np.where(lam > ratio * w, lam, 0.0)
    out = None
    for _ in range(rounds):
        out = _projected(op, cur, c, cg)
        if out is None:
            return None
        neg = out < 0
        if not neg.any():
            return out
        cur = np.where(neg, 0.0, out)
    return np.maximum(out, 0.0)


def _purify_best(op: _Op, best: dict, certificate, certificate_tol: float, c: np.ndarray,
                 cg: float, ratios: tuple[float, ...]) -> None:
    """Certify the purified multipliers of the best-certified iterate ``best`` at each of
    ``ratios`` in turn (see :func:`_purified`), until one meets ``certificate_tol``; the best
    certificate and its multipliers replace ``best["cgap"]`` and ``best["lam"]``."""
    for ratio in ratios:
        if best["cgap"] <= certificate_tol:
            break
        lam_q = _purified(op, best["lam"], best["w"], c, cg, ratio)
        qgap = np.inf if lam_q is None else certificate(best["y"], best["s"], lam_q)
        log.info("banded IPM: multipliers purified at %.0e: certified gap %.2e -> %.2e",
                 ratio, best["cgap"], qgap)
        if qgap < best["cgap"]:
            best.update(cgap=qgap, lam=lam_q)


def _certified_dual(
    op: _Op, lam: np.ndarray, w: np.ndarray, e: np.ndarray, c: np.ndarray, cg: float
) -> float:
    r"""A dual objective that is a valid lower bound, or ``-inf``.

    The multiplier is restricted to the rows guessed active (:math:`\lambda_i > w_i`), the
    others set to zero, and projected onto :math:`A^\top\lambda + c = 0` with weights
    :math:`\lambda`: :math:`\lambda' = \lambda - \Lambda A (A^\top \Lambda A)^{-1}
    (A^\top\lambda + c)` (twice, to remove rounding). If :math:`\lambda' \ge 0` it is dual
    feasible (to rounding) and :math:`-e^\top\lambda'` bounds the optimum from below.
    """
    lam = np.where(lam > w, lam, 0.0)
    for _ in range(2):
        lam = _projected(op, lam, c, cg)
        if lam is None or lam.min() < 0:
            return -np.inf
    # the projection is only a bound if it did reach dual feasibility (to rounding)
    ry, rs = op.apply_t(lam)
    res = max(float(np.max(np.abs(ry + c))), abs(rs + cg))
    if not res <= 1e-12 * (1.0 + max(float(np.max(np.abs(c))), abs(cg))):
        return -np.inf
    return -float(np.sum(e * lam))


def _direction(op, D, fac, w, lam, rp, ry, rs, rc):
    """Newton direction for residuals ``rp``, ``(ry, rs)`` and complementarity ``rc``.

    Solves ``A dz + dw - delta dl = -rp``, ``A^T dl = -(ry, rs)``, ``W dl + Lam dw = -rc``
    with ``D = Lam (W + delta Lam)^{-1}`` (dual regularisation ``delta``, see
    :func:`solve_staged`): the dual and complementarity equations hold exactly (up to the
    linear algebra), the primal one up to ``delta dl``, which the next iteration's exact
    residual corrects. The regularisation bounds ``D`` by ``1 / delta`` and with it the
    rounding floor ``eps max(D) |dz|`` of the normal equations.
    """
    q = direction_rhs(D, rc, lam, rp)
    qy, qs = op.apply_t(q)
    dy, ds = fac.solve(-ry + qy, -rs + qs)
    dl, dw = direction_duals(D, op.apply(dy, ds), q, rc, w, lam)
    return dy, ds, dw, dl


def _steps(w, lam, d, eta: float = 1.0) -> tuple[float, float]:
    ap, ad = step_lengths(w, d[2], lam, d[3])
    return min(1.0, eta * ap), min(1.0, eta * ad)


def _kkt_refine(op, D, fac, w, lam, rp, ry, rs, rc, delta, d, steps: int, floors=(0.0, 0.0)):
    r"""Up to ``steps`` iterative refinements of the direction ``d`` against the unreduced system.

    The residuals of :math:`A\,dz + dw - \delta\,dl = -r_p`, :math:`A^\top dl = -r_d` and
    :math:`W dl + \Lambda dw = -r_c` are computed without the scaling ``D`` and corrected by one
    more solve through the normal equations each (:func:`_direction`). Refining the normal
    equations instead (residual :math:`A^\top D A\,dz - r`) multiplies the rounding of
    :math:`A\,dz` by ``D`` (up to ``1 / delta``); here the dual equation, which the next
    iterate's dual residual inherits, is refined in its own units.

    Refinement stops once the primal and dual equations hold to 1 % of the iterate's own
    residuals ``rp``, ``(ry, rs)`` or to the absolute ``floors = (primal, dual)``, whichever is
    larger: a full step then shrinks both residuals a hundredfold.
    """
    p_ok = max(0.01 * float(np.max(np.abs(rp), initial=0.0)), floors[0])
    d_ok = max(0.01 * max(float(np.max(np.abs(ry), initial=0.0)), abs(rs)), floors[1])
    for k in range(steps):
        dy, ds, dw, dl = d
        e1 = -rp - (op.apply(dy, ds) + dw - delta * dl)
        ty, ts = op.apply_t(dl)
        e2y, e2s = -ry - ty, -rs - ts
        if float(np.max(np.abs(e1))) <= p_ok and max(float(np.max(np.abs(e2y))), abs(e2s)) <= d_ok:
            log.debug("    refined %d", k)
            break
        e3 = -rc - (w * dl + lam * dw)
        c = _direction(op, D, fac, w, lam, -e1, -e2y, -e2s, -e3)
        d = (dy + c[0], ds + c[1], dw + c[2], dl + c[3])
    return d


def _search_direction(op, D, fac, w, lam, rp, ry, rs, mu, n_correctors, refine, delta, floors):
    """Mehrotra predictor-corrector plus Gondzio centrality correctors.

    The directions are computed without refinement; the final one is refined ``refine``
    times against its combined complementarity target (:func:`_kkt_refine`; ``delta`` is the
    dual regularisation in ``D``).
    """
    aff = _direction(op, D, fac, w, lam, rp, ry, rs, w * lam)
    ap, ad = _steps(w, lam, aff)
    mu_aff = affine_mu(w, aff[2], lam, aff[3], ap, ad) / w.size
    sigma = min((mu_aff / mu) ** 3, 1.0) if mu > 0 else 0.0
    rc = combined_target(w, lam, aff[2], aff[3], sigma * mu)
    d = _direction(op, D, fac, w, lam, rp, ry, rs, rc)
    ap, ad = _steps(w, lam, d)
    target = sigma * mu
    for _ in range(n_correctors):
        a_min = min(ap, ad)
        if a_min >= 0.99:
            break
        at = min(1.0, 1.5 * a_min + 0.1)
        nrc = corrector_target(w, d[2], lam, d[3], at, target, rc)
        nd = _direction(op, D, fac, w, lam, rp, ry, rs, nrc)
        nap, nad = _steps(w, lam, nd)
        if min(nap, nad) < a_min + 0.1 * (at - a_min):
            break
        d, rc, ap, ad = nd, nrc, nap, nad
    if refine:
        d = _kkt_refine(op, D, fac, w, lam, rp, ry, rs, rc, delta, d, refine, floors)
    return d, sigma


def solve_staged(
    slp: StagedLP,
    settings: Settings | None = None,
    *,
    tol: float | None = None,
    primal_tol: float | None = None,
    max_iter: int | None = None,
    delta: float | None = None,
    refine: int | None = None,
    refine_gap: float | None = None,
    certify: bool = True,
    callback: Callable[[int, float, float, float], None] | None = None,
    stop: threading.Event | None = None,
    certificate: Callable[[np.ndarray, float, np.ndarray], float] | None = None,
    certificate_tol: float | None = None,
    certificate_alone: bool = True,
    certificate_projected: bool = False,
    fix_global: bool = False,
) -> StagedSolution:
    r"""Solve a :class:`StagedLP` with a Mehrotra predictor-corrector interior-point method.

    Parameters
    ----------
    slp : StagedLP
    settings : Settings, optional
        The method's knobs (``ipm_*`` fields, ``kernels``, ``blas_min_block``); default
        ``Settings()``. The keyword arguments below override them for one solve.
    tol : float, optional
        Stop when the relative gap :math:`|p - d| / \max(|p|, |d|, 10^{-9})` and the relative
        primal residual :math:`\|Az + w - e\|_\infty / (1 + \|e\|_\infty)` are below it and
        the relative dual residual :math:`\|A^\top\lambda + c\|_\infty / (1 + \|c\|_\infty)`
        is below ``settings.ipm_dual_tol`` (default ``settings.ipm_tol``). The normal
        equations limit the dual residual's accuracy, so its tolerance is looser; the final
        ``dual_objective`` is certified separately.
    primal_tol : float, optional
        Tolerance on the relative primal residual (default ``tol``). A residual ``r`` of a row
        whose slack enters an objective with weight ``w`` (the mutation epigraph rows, in
        :math:`V_t = h_t + w u_t`) lets the recomputed objective exceed the LP's by ``w r``;
        callers pass ``tol / w`` where that matters. Below ``tol`` it is reached by weakening
        the dual regularisation, which costs dual accuracy on some LPs.
    max_iter : int, optional
        Iteration limit (default ``settings.max_iter(T)``).
    delta : float, optional
        Dual regularisation of the Newton systems, ``D = lam / (w + delta lam)`` in scaled
        units (default ``settings.ipm_delta``). Residuals are always evaluated exactly, so it
        changes the path, not the answer (``0`` gives the plain Mehrotra method).
    refine, refine_gap : int, float, optional
        Largest number of refinement steps of the final direction of an iteration (against the
        unreduced system, stopping early once it holds; see :func:`_kkt_refine`), applied once
        the relative gap is below ``refine_gap``. Default: 3 and always for long problems
        (``T r > settings.ipm_refine_all_rows``), else 1 below a gap of 1e-3.
    certify : bool
        Project the final multipliers to exact dual feasibility for ``dual_objective`` (two
        extra factorisations). ``False`` leaves the raw LP dual value (``certified=False``);
        callers that bound the optimum from ``lam`` themselves (weak duality) can skip it.
    callback : callable, optional
        Called as ``callback(it, gap, pres, dres)`` once per iteration with the relative gap
        and residuals of the iterate (progress reports; it must not raise).
    stop : threading.Event, optional
        Checked before every iteration; once set, the solve raises
        :class:`~allocator.errors.SolveCancelled` (within one iteration).
    certificate : callable, optional
        ``certificate(y, s, lam) -> float``: the iterate's gap as certified by the caller
        (e.g. a valid dual bound from ``lam`` against the objective of the forces of ``y``).
        Asked once the relative gap is below ``settings.ipm_certify_below``; when it is at
        most ``certificate_tol`` (default ``tol``) the solve stops there with ``OPTIMAL``.
        It then decides the stop instead of ``tol``: the IPM runs on until it stalls or
        reaches the iteration limit, and returns the iterate with the smallest certified gap
        (with the usual status of that iterate); it runs at most
        ``settings.ipm_certify_extra`` iterations past the first that meets the IPM's own test
        at ``tol``. ``certificate_alone=False`` stops only where the IPM's own test holds as
        well (for a certificate that does not cover everything the caller needs of the
        iterate).
    certificate_projected : bool
        Where the IPM's own gap is below ``tol`` and the certificate still misses
        ``certificate_tol``, also certify the multipliers projected onto
        :math:`A^\top\lambda + c = 0` (weights :math:`\lambda`, one factorisation) and keep
        the better of the two. It removes the dual residual that the last iterations leave
        where the objective mixes two scales (stage 2's ``M S + mean V``). If the best
        certified iterate still misses ``certificate_tol`` when the IPM stops, its multipliers
        purified at each of ``settings.ipm_purify_ratios`` (kept on the rows it calls active
        and projected there, :func:`_purified`) are certified as well, and the best is kept.
    fix_global : bool
        If the certificate still misses ``certificate_tol`` at the end, fix the global scalar
        at its value and go on from the final iterate with the LP that remains (rows
        :math:`G y_t + F y_{t-1} + w = e - g s`, objective :math:`c^\top y`), for at most
        ``settings.ipm_fixed_global_iter`` iterations, stopping once the certificate holds or
        has not improved for 8 iterations; the better-certified of the two iterates is
        returned. The final iterate is feasible and well centred for that LP, so no new
        start is needed. Stage 2's weighted form
        :math:`M S + \mathrm{mean}\,V` uses it: its IPM's tolerances are relative to
        :math:`M S`, so the gap left in mean V is ``M`` times what they say, while the LP
        with ``S`` fixed measures its gap in mean V itself.

    If ``slp.meta["exact_penalty"]`` is set, the global scalar is an exact-penalty slack
    that should vanish at the optimum (stage 2 with a soft cap, see
    :func:`~allocator.formulations.staged.build_penalty_trajectory`); if it does not
    (``s > 1e-9`` relative to the cap), the penalty ``c_glob`` is raised a hundredfold and
    the LP re-solved (at most ``settings.ipm_penalty_raises`` times).

    Returns
    -------
    StagedSolution
        Objectives in N (times ``slp.objective_scale``); ``iterations`` and ``solve_time``
        summed over the re-solves.
    """
    settings = Settings() if settings is None else settings
    options = dict(
        tol=settings.ipm_tol if tol is None else tol,
        primal_tol=primal_tol,
        max_iter=settings.max_iter(slp.n_samples) if max_iter is None else max_iter,
        delta=settings.ipm_delta if delta is None else delta,
        refine=refine,
        refine_gap=refine_gap,
        certify=certify,
        callback=callback,
        stop=stop,
        certificate=certificate,
        certificate_tol=certificate_tol,
        certificate_alone=certificate_alone,
        certificate_projected=certificate_projected,
    )
    t0 = time.perf_counter()
    its = 0
    for _ in range(settings.ipm_penalty_raises + 1):
        sol = _solve_once(slp, settings, **options)
        its += sol.iterations
        cap = slp.meta.get("cap_scaled")
        if not slp.meta.get("exact_penalty") or sol.status != Status.OPTIMAL or cap is None:
            break
        if sol.s <= 1e-9 * max(abs(cap), 1.0):
            break
        log.info("banded IPM: exact-penalty slack %.3g > 0; raising the penalty", sol.s)
        slp = dataclasses.replace(slp, c_glob=100.0 * slp.c_glob)
    if fix_global and certificate is not None and slp.has_global and \
            sol.status == Status.OPTIMAL and sol.slack is not None:
        sol, more = _fixed_global(slp, settings, sol, its, options)
        its += more
    return dataclasses.replace(sol, iterations=its, solve_time=time.perf_counter() - t0)


_FIXED_PATIENCE = 8  # iterations without a better certificate that end the continuation


def _fixed_global(slp: StagedLP, settings: Settings, sol: StagedSolution, its: int,
                  options: dict) -> tuple[StagedSolution, int]:
    """``sol`` continued with the global scalar fixed at ``sol.s`` (``fix_global`` of
    :func:`solve_staged`): the better-certified solution, and the iterations it added."""
    certificate = options["certificate"]
    tol_c = options["tol"] if options["certificate_tol"] is None else options["certificate_tol"]
    s_fix = float(sol.s)
    before = certificate(sol.y, s_fix, sol.lam)
    if before <= tol_c:
        return sol, 0
    fixed = dataclasses.replace(slp, g=np.zeros_like(slp.g), e=slp.e - slp.g * s_fix,
                                c_glob=None)
    callback = options["callback"]
    opts = {**options, "max_iter": settings.ipm_fixed_global_iter, "certify": False,
            "certificate": lambda y, _s, lam: certificate(y, s_fix, lam),
            "certificate_alone": True, "certificate_patience": _FIXED_PATIENCE,
            "callback": None if callback is None else
            (lambda it, *a: callback(its + it, *a))}
    # multipliers the projection set to zero restart centred, at mu / w
    w0 = sol.slack
    mu = float(np.sum(w0 * sol.lam)) / w0.size
    lam0 = np.where(sol.lam > 0, sol.lam, mu / w0)
    try:
        cont = _solve_once(fixed, settings, start=(sol.y, 0.0, w0, lam0), **opts)
    except NumericalError as err:  # pragma: no cover - _solve_once reports these as a status
        log.info("banded IPM: continuation with the global scalar fixed failed: %s", err)
        return sol, 0
    if cont.status not in (Status.OPTIMAL, Status.MAX_ITER) or cont.lam is None:
        return sol, cont.iterations
    after = certificate(cont.y, s_fix, cont.lam)
    log.info("banded IPM: global scalar fixed at %.10g: certified gap %.2e -> %.2e in %d "
             "iterations", s_fix * slp.objective_scale, before, after, cont.iterations)
    if not after < before:
        return sol, cont.iterations
    c = np.asarray(slp.c, dtype=float)
    pobj = (float(np.sum(c * cont.y)) + float(slp.c_glob) * s_fix) * slp.objective_scale
    dual = -float(np.sum(np.asarray(slp.e) * cont.lam)) * slp.objective_scale
    return dataclasses.replace(cont, s=s_fix, objective=pobj, dual_objective=dual,
                               status=Status.OPTIMAL, certified=False), cont.iterations


def _solve_once(slp: StagedLP, settings: Settings, *, tol: float, primal_tol: float | None,
                max_iter: int, delta: float, refine: int | None, refine_gap: float | None,
                certify: bool, callback, stop=None, certificate=None,
                certificate_tol=None, certificate_alone=True,
                certificate_projected=False, start=None,
                certificate_patience=None) -> StagedSolution:
    """One interior-point solve (see :func:`solve_staged`)."""
    certificate_tol = tol if certificate_tol is None else certificate_tol
    n_correctors = settings.ipm_correctors
    dual_tol = settings.ipm_dual_tol
    step_fraction = settings.ipm_step_fraction
    t0 = time.perf_counter()
    ptol = tol if primal_tol is None else primal_tol
    if refine is None or refine_gap is None:
        # long problems lose accuracy in the normal equations: refine every direction more
        big = slp.n_samples * slp.n_rows > settings.ipm_refine_all_rows
        refine = (3 if big else 1) if refine is None else refine
        refine_gap = (np.inf if big else 1e-3) if refine_gap is None else refine_gap
    op = _operator(slp, settings)
    e = np.ascontiguousarray(slp.e, dtype=float)
    c = np.ascontiguousarray(slp.c, dtype=float)
    cg = float(slp.c_glob) if slp.has_global else 0.0
    e_norm = 1.0 + float(np.max(np.abs(e)))
    c_norm = 1.0 + max(float(np.max(np.abs(c))), abs(cg))
    # floors of the refinement's residuals
    floors = (settings.ipm_refine_floor * e_norm, settings.ipm_refine_floor * c_norm)
    status, it = Status.MAX_ITER, 0
    best: dict | None = None  # the iterate with the smallest max(gap, pres, dres)
    certified_best: dict | None = None  # the iterate with the smallest certified gap
    converged_for = 0  # iterations for which the IPM's own test has held
    stall = 0
    pres_hist: list[float] = []
    try:
        y, s, w, lam = _initial_point(op, e, c, cg) if start is None else start
        for it in range(max_iter + 1):
            rp, pmax, el, wl = residual_stats(op.apply(y, s), w, e, lam)
            ry, rs = op.apply_t(lam)
            ry, rs = ry + c, rs + cg
            pobj = float(np.sum(c * y)) + cg * s
            dobj = -el
            mu = wl / w.size
            pres = pmax / e_norm
            dres = max(float(np.max(np.abs(ry))), abs(rs)) / c_norm
            gap = abs(pobj - dobj) / max(abs(pobj), abs(dobj), 1e-9)
            log.debug(
                "it %3d  p %.10e  d %.10e  gap %.2e  pres %.2e  dres %.2e  mu %.2e",
                it,
                pobj,
                dobj,
                gap,
                pres,
                dres,
                mu,
            )
            if callback is not None:
                callback(it, gap, pres, dres)
            if stop is not None and stop.is_set():
                raise SolveCancelled(f"banded IPM stopped at iteration {it} on request")
            merit = max(gap, pres / ptol * tol, dres / dual_tol * tol)
            if best is None or merit < best["merit"]:
                best = dict(
                    merit=merit, y=y, s=s, w=w, lam=lam, gap=gap, pres=pres, dres=dres, it=it
                )
                stall = 0
            else:
                stall += 1
            if certificate is not None and gap <= settings.ipm_certify_below:
                cgap = certificate(y, s, lam)
                lam_c = lam
                if certificate_projected and gap <= tol and cgap > certificate_tol:
                    lam_p = _projected(op, lam, c, cg)
                    pgap = np.inf if lam_p is None else certificate(y, s, lam_p)
                    log.debug("    certified gap %.2e, projected %.2e", cgap, pgap)
                    if pgap < cgap:  # the bound clips negative entries: store them clipped
                        cgap, lam_c = pgap, np.maximum(lam_p, 0.0)
                log.debug("    certified gap %.2e", cgap)
                if certified_best is None or cgap < certified_best["cgap"]:
                    certified_best = dict(merit=merit, y=y, s=s, w=w, lam=lam_c, gap=gap,
                                          pres=pres, dres=dres, it=it, cgap=cgap)
                converged = gap <= tol and pres <= ptol and dres <= dual_tol
                if certificate_patience is not None and \
                        it - certified_best["it"] >= certificate_patience:
                    best = certified_best  # the certificate stopped improving: keep its best
                    break
                if cgap <= certificate_tol and (certificate_alone or converged):
                    status = Status.OPTIMAL
                    best = certified_best
                    break
                if converged:
                    converged_for += 1
                    if converged_for > settings.ipm_certify_extra:
                        status = Status.OPTIMAL  # the IPM's own test holds; gap reported
                        break
            elif certificate is None and gap <= tol and pres <= ptol and dres <= dual_tol:
                status = Status.OPTIMAL
                break
            if _primal_infeasible(op, lam, e, c_norm):
                status = Status.INFEASIBLE
                break
            if pobj < -1e10 * e_norm and pres < 1e-6:
                status = Status.UNBOUNDED
                break
            if it == max_iter or (stall >= 5 and best["merit"] < 1e-5):
                break
            if mu < 1e-18 * max(1.0, abs(pobj)):
                break  # complementarity exhausted: further steps only amplify rounding
            # the regularisation leaves a primal error ~ delta |dl| per step: when the primal
            # residual stops falling above the tolerance, weaken it
            pres_hist.append(pres)
            if len(pres_hist) > 2 and pres > ptol and pres > 0.5 * pres_hist[-3]:
                delta *= 0.01
            D = lam / (w + delta * lam)
            fac = op.factor(D, reg=settings.ipm_factor_reg)
            nref = refine if gap < refine_gap or pres > 1e-6 else 0
            d, sigma = _search_direction(
                op, D, fac, w, lam, rp, ry, rs, mu, n_correctors, nref, delta, floors
            )
            eta = step_fraction
            ap, ad = _steps(w, lam, d, eta)
            log.debug("    sigma %.2e  ap %.3f  ad %.3f", sigma, ap, ad)
            y, s = y + ap * d[0], s + ap * d[1]
            w, lam = advance(w, d[2], ap), advance(lam, d[3], ad)
            if w is None or lam is None or not (np.isfinite(y).all() and np.isfinite(s)):
                raise NumericalError("ipm", "non-finite iterate")
    except NumericalError as err:
        log.info("banded IPM: %s at iteration %d", err, it)
        status = Status.NUMERICAL_ERROR
    if status in (Status.INFEASIBLE, Status.UNBOUNDED) or best is None:
        return _finish(slp, t0, status, it, None, -np.inf, False)
    if certificate_projected and certified_best is not None and \
            certified_best["cgap"] > certificate_tol:
        _purify_best(op, certified_best, certificate, certificate_tol, c, cg,
                     settings.ipm_purify_ratios)
    if certified_best is not None and (
            certified_best["cgap"] <= certificate_tol or certificate_alone
            or (certified_best["gap"] <= tol and certified_best["pres"] <= ptol
                and certified_best["dres"] <= dual_tol)):
        # certified by the caller (though the IPM's own test may fail); the best certified
        # iterate when the certificate covers everything the caller needs; else the best
        # certified of the iterates that pass the IPM's own test
        best = certified_best
    if status != Status.OPTIMAL:
        ok = best["gap"] <= tol and best["pres"] <= ptol and best["dres"] <= dual_tol
        status = Status.OPTIMAL if ok else status
    dual = _certified_dual(op, best["lam"], best["w"], e, c, cg) if certify else -np.inf
    certified = bool(np.isfinite(dual))
    if certified and status != Status.OPTIMAL:
        pobj = float(np.sum(c * best["y"])) + cg * best["s"]
        cgap = (pobj - dual) / max(abs(pobj), abs(dual), 1e-9)
        if best["pres"] <= ptol and 0 <= cgap <= tol:
            status = Status.OPTIMAL
    if not certified:
        dual = -float(np.sum(e * best["lam"]))
        if certify:
            log.info("banded IPM: dual projection failed; dual objective is the raw LP dual")
    return _finish(slp, t0, status, it, best, dual, certified, c, cg, best["lam"])


def _finish(slp, t0, status, it, best, dual, certified, c=None, cg=0.0, lam=None) -> StagedSolution:
    sc = slp.objective_scale
    elapsed = time.perf_counter() - t0
    if best is None:
        y = np.full((slp.n_samples, slp.n_vars), np.nan)
        return StagedSolution(y, np.nan, np.nan, -np.inf, it, status, elapsed)
    pobj = float(np.sum(c * best["y"])) + cg * best["s"]
    log.info(
        "banded IPM: %s in %d iterations, %.3f s, objective %.10g, dual %.10g",
        status.value,
        it,
        elapsed,
        pobj * sc,
        dual * sc,
    )
    return StagedSolution(
        y=best["y"],
        s=float(best["s"]),
        objective=pobj * sc,
        dual_objective=dual * sc,
        iterations=it,
        status=status,
        solve_time=elapsed,
        primal_residual=best["pres"],
        dual_residual=best["dres"],
        gap=best["gap"],
        certified=certified,
        lam=lam,
        slack=best["w"],
    )


def _primal_infeasible(op: _Op, lam: np.ndarray, e: np.ndarray, c_norm: float) -> bool:
    """Farkas test: ``lam >= 0`` with ``A^T lam ~ 0`` and ``e^T lam < 0`` (scaled)."""
    et_l = float(np.sum(e * lam))
    if et_l >= -1e6 * c_norm:
        return False
    aty, ats = op.apply_t(lam)
    return max(float(np.max(np.abs(aty))), abs(ats)) / -et_l < 1e-9


def kernels_cached() -> bool:
    """Whether the compiled kernels are in numba's on-disk cache (``False`` before their first
    use after an install or a change: the first solve then compiles them, about 10 s).

    Without numba there is nothing to compile (``True``).
    """
    if LegKernelOperator is None:
        return True
    import os

    from . import _ipm_kernels

    try:
        paths = [f._cache._cache_file._index_path for f in vars(_ipm_kernels).values()
                 if hasattr(f, "_cache") and hasattr(f, "py_func")]
    except AttributeError:  # a numba without these cache internals: assume cached
        return True
    return all(os.path.exists(p) for p in paths)

