r"""Block Cholesky factor of the block-tridiagonal normal matrix, compiled (numba) or per block
through LAPACK/BLAS.

:math:`L_t L_t^\top = M_t - W_t W_t^\top`, :math:`W_t = M_{t,t-1} L_{t-1}^{-\top}`, cost
:math:`O(T p^3)`; the arrow column of the global scalar is eliminated by a Schur complement
(:class:`BlockFactor`). Imported only when numba is installed.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from ...errors import NumericalError
from .compiled import JIT as _JIT

__all__ = ["ArrowSchur", "BlockFactor", "btchol", "btchol_blas", "btsolve"]

_MAX_REG_RAISES = 8  # a factor that needs more than 1e16 x its regularisation is hopeless
_SCHUR_FLOOR = 1e-14  # the Schur complement of s, relative to its corner, is kept above this


# ------------------------------------------------------------------------- factorisation
@nb.njit(**_JIT)
def btchol(Md, Mo, sc, reg, L, WT):  # pragma: no cover - compiled
    """Block Cholesky of the Jacobi-scaled block-tridiagonal matrix plus ``reg I``.

    Reads the lower triangles of ``Md`` and all of ``Mo``; writes ``L`` (lower) and
    ``WT[t] = W_t^T`` (stored transposed, so that the triangular solve and the update run
    along rows). Returns 0, ``1 +`` the index of the first non-positive pivot, or -1 if a
    pivot is NaN.
    """
    T, p, _ = Md.shape
    for t in range(T):
        Lt = L[t]
        st = sc[t]
        for i in range(p):
            for j in range(i + 1):
                Lt[i, j] = Md[t, i, j] * st[i] * st[j]
            Lt[i, i] += reg
        if t > 0:
            Wt = WT[t]
            sp = sc[t - 1]
            Lp = L[t - 1]
            for j in range(p):
                for i in range(p):
                    Wt[j, i] = Mo[t, i, j] * st[i] * sp[j]
            # W <- W Lp^{-T}, i.e. WT <- Lp^{-1} WT (forward substitution over rows)
            for j in range(p):
                Wj = Wt[j]
                for k in range(j):
                    f = Lp[j, k]
                    Wk = Wt[k]
                    for i in range(p):
                        Wj[i] -= f * Wk[i]
                inv = 1.0 / Lp[j, j]
                for i in range(p):
                    Wj[i] *= inv
            # L <- L - W W^T = L - WT^T WT (lower triangle)
            for k in range(p):
                Wk = Wt[k]
                for i in range(p):
                    f = Wk[i]
                    Li = Lt[i]
                    for j in range(i + 1):
                        Li[j] -= f * Wk[j]
        for j in range(p):
            Lj = Lt[j]
            acc = Lj[j]
            for k in range(j):
                acc -= Lj[k] * Lj[k]
            if not acc > 0.0:
                if acc != acc:
                    return -1
                return t * p + j + 1
            dj = np.sqrt(acc)
            Lj[j] = dj
            inv = 1.0 / dj
            for i in range(j + 1, p):
                Li = Lt[i]
                acc = Li[j]
                for k in range(j):
                    acc -= Li[k] * Lj[k]
                Li[j] = acc * inv
    return 0


def btchol_blas(Md, Mo, sc, reg, L, WT):
    """:func:`btchol` with one ``dsyrk``, ``dpotrf`` and ``dtrsm`` per block (same contract).

    For large blocks, where the ``O(p^3)`` work dominates the Python loop over samples. Each
    call works in place on a Fortran view of the output buffers: ``L[t].T`` (its upper triangle
    is the C-order lower factor) and ``WT[t].T`` (which is ``W_t`` in Fortran order), so
    LAPACK and BLAS copy nothing.
    """
    from scipy.linalg import blas as _blas  # on first use: scipy.linalg costs 0.1 s to import
    from scipy.linalg import lapack as _lapack

    T, p, _ = Md.shape
    diag = np.arange(p)
    for t in range(T):
        st = sc[t]
        np.multiply(Md[t], st[:, None] * st[None, :], out=L[t])  # lower triangle is used
        L[t, diag, diag] += reg
        M = L[t].T  # Fortran view: its upper triangle holds the block
        if t > 0:
            # W_t = (S_t Mo_t S_(t-1)) L_(t-1)^{-T}, then M <- M - W_t W_t^T
            W = WT[t].T
            np.multiply(Mo[t], st[:, None] * sc[t - 1][None, :], out=W)
            U = L[t - 1].T  # upper factor L_(t-1)^T, Fortran order
            W = _blas.dtrsm(1.0, U, W, side=1, lower=0, trans_a=0, diag=0, overwrite_b=1)
            M = _blas.dsyrk(-1.0, W, beta=1.0, c=M, trans=0, lower=0, overwrite_c=1)
            if not np.shares_memory(W, WT[t]):
                WT[t] = W.T
        c, info = _lapack.dpotrf(M, lower=0, clean=0, overwrite_a=1)
        if info != 0:
            bad = info < 0 or np.isnan(c[info - 1, info - 1])
            return -1 if bad else t * p + info
        if not np.shares_memory(c, L[t]):
            L[t] = c.T
    # OpenBLAS's dpotrf does not flag NaN pivots; a NaN anywhere reaches a diagonal
    if not np.isfinite(np.diagonal(L, axis1=1, axis2=2)).all():
        return -1
    return 0


@nb.njit(**_JIT)
def btsolve(L, WT, sc, rhs, out):  # pragma: no cover - compiled
    """``out = S (L L^T)^{-1} S rhs`` with ``S = diag(sc)`` (the scaled factor's inverse).

    Every loop reads rows of ``L`` and ``WT``.
    """
    T, p, _ = L.shape
    for t in range(T):
        ot = out[t]
        for i in range(p):
            ot[i] = rhs[t, i] * sc[t, i]
        if t > 0:
            op = out[t - 1]
            Wt = WT[t]
            for k in range(p):
                xk = op[k]
                Wk = Wt[k]
                for i in range(p):
                    ot[i] -= Wk[i] * xk
        for i in range(p):
            Li = L[t, i]
            acc = ot[i]
            for k in range(i):
                acc -= Li[k] * ot[k]
            ot[i] = acc / Li[i]
    for t in range(T - 1, -1, -1):
        ot = out[t]
        if t < T - 1:
            on = out[t + 1]
            Wn = WT[t + 1]
            for i in range(p):
                Wi = Wn[i]
                acc = 0.0
                for k in range(p):
                    acc += Wi[k] * on[k]
                ot[i] -= acc
        for i in range(p - 1, -1, -1):
            Li = L[t, i]
            xi = ot[i] / Li[i]
            ot[i] = xi
            for k in range(i):
                ot[k] -= Li[k] * xi
    for t in range(T):
        for i in range(p):
            out[t, i] *= sc[t, i]



class ArrowSchur:
    """Elimination of the arrow column ``k`` (corner ``kappa``) of the global scalar through the
    factor's ``_solve_k``: one extra right-hand side, ``sigma = kappa - k^T K^-1 k`` kept above
    :data:`_SCHUR_FLOOR` of the corner. Subclasses set ``has_s`` and call :meth:`_eliminate`."""

    def _eliminate(self, k: np.ndarray, kappa: float) -> None:
        self.k = k
        self.v = self._solve_k(k)
        self.sigma = kappa - float(np.sum(k * self.v))
        floor = _SCHUR_FLOOR * max(abs(kappa), 1e-300)
        if not self.sigma > floor:
            self.sigma = floor + max(self.sigma, 0.0)

    def solve(self, ry: np.ndarray, rs: float) -> tuple[np.ndarray, float]:
        """``(dy, ds)`` with ``[[K, k], [k^T, kappa]] (dy, ds) = (ry, rs)``."""
        u = self._solve_k(ry)
        if not self.has_s:
            return u, 0.0
        ds = (rs - float(np.sum(self.k * u))) / self.sigma
        return u - self.v * ds, ds


class BlockFactor(ArrowSchur):
    """Regularised block Cholesky factor of the arrow matrix ``[[K, k], [k^T, kappa]]``.

    ``K`` is Jacobi-scaled to unit diagonal, so ``reg`` is relative; it is raised a
    hundredfold while a pivot is not positive (at most 8 times). ``buffers``: optional
    ``(L, WT)`` arrays ``(T, p, p)`` to hold the factor (overwritten). Blocks of
    ``blas_min_block`` or more variables are factored through LAPACK (:func:`btchol_blas`;
    per-block call overhead makes it slower below, see ``Settings.blas_min_block``).
    """

    def __init__(self, Md, Mo, k, kappa, has_s: bool, reg: float = 1e-13, buffers=None,
                 blas_min_block: int = 160):
        T, p, _ = Md.shape
        self.shape = (T, p)
        diag = np.diagonal(Md, axis1=1, axis2=2)
        if not (np.isfinite(diag).all() and (diag > 0).any()):
            raise NumericalError("ipm", "normal matrix is not finite or has no positive diagonal")
        self.sc = np.ascontiguousarray(1.0 / np.sqrt(np.maximum(diag, 1e-30 * float(diag.max()))))
        if buffers is None:
            buffers = (np.empty((T, p, p)), np.empty((T, p, p)))
        self.L, self.WT = buffers  # (T, p, p) each, overwritten
        self.WT[0] = 0.0
        delta = reg
        chol = btchol_blas if p >= blas_min_block else btchol
        for _ in range(_MAX_REG_RAISES):
            info = chol(Md, Mo, self.sc, delta, self.L, self.WT)
            if info == 0:
                break
            if info < 0:
                raise NumericalError("ipm", "normal matrix is not finite")
            delta *= 100.0
        else:
            raise NumericalError("ipm", f"block Cholesky failed (pivot {info})")
        self.delta = delta
        self.has_s = has_s
        if has_s:
            self._eliminate(k, kappa)

    def _solve_k(self, rhs: np.ndarray) -> np.ndarray:
        out = np.empty(self.shape)
        btsolve(self.L, self.WT, self.sc, np.ascontiguousarray(rhs), out)
        return out


