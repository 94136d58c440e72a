"""Banded LAPACK Cholesky of the normal matrix ``A^T D A`` (numpy path) and solves with a factor.

The block-tridiagonal part is stored in LAPACK's lower banded format (bandwidth ``2p - 1``)
and factored by ``dpbtrf``; the arrow column of the global scalar is eliminated by a Schur
complement (one extra right-hand side per factorisation). :func:`normal_solve` works with any
operator's factor (this one or :class:`~.block_cholesky.BlockFactor`).
"""

from __future__ import annotations

import logging

import numpy as np

from ...errors import NumericalError

__all__ = ["BandedFactor", "banded_storage", "normal_solve"]

log = logging.getLogger(__name__)

_MAX_REG_RAISES = 8  # a factor that needs more than 1e16 x its regularisation is hopeless
_REFINE_STOP = 1e-14  # a refinement residual below this, relative to the rhs, is rounding
_SCHUR_FLOOR = 1e-14  # the Schur complement of s, relative to its corner, is kept above this


def banded_storage(Md: np.ndarray, Mo: np.ndarray) -> np.ndarray:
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


class BandedFactor:
    """Regularised Cholesky factor of the arrow matrix ``[[K, k], [k^T, kappa]]``.

    ``K`` (block-tridiagonal) is Jacobi-scaled to unit diagonal, so the regularisation
    ``reg`` is relative; it is raised a hundredfold while LAPACK reports a non-positive pivot
    (at most ``_MAX_REG_RAISES`` times). Used by the numpy operators.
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
        for _ in range(_MAX_REG_RAISES):
            c, info = lapack.dpbtrf(banded_storage(Ms, Os), lower=1, overwrite_ab=1)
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
            floor = _SCHUR_FLOOR * max(abs(kappa), 1e-300)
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


def normal_solve(op, D: np.ndarray, fac, ry, rs, refine: int = 2):
    """Solve ``A^T D A dz = (ry, rs)`` with the factor, plus up to
    ``refine`` steps of iterative refinement."""
    dy, ds = fac.solve(ry, rs)
    scale = max(float(np.max(np.abs(ry), initial=0.0)), abs(rs), 1e-300)
    for _ in range(refine):
        My, Ms = op.apply_t(D * op.apply(dy, ds))
        ey, es = ry - My, rs - Ms
        err = max(float(np.max(np.abs(ey), initial=0.0)), abs(es))
        if err <= _REFINE_STOP * scale:
            break
        cy, cs = fac.solve(ey, es)
        dy, ds = dy + cy, ds + cs
    return dy, ds
