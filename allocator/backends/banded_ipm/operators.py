"""Products with the constraint matrix of a :class:`StagedLP`: ``A z``, ``A^T lambda``, the
blocks of ``A^T D A`` and their factor, in numpy; and the choice of operator for a solve.

:class:`DenseOperator` works on full blocks (any :class:`StagedLP`), :class:`LegOperator` on
the leg structure (:class:`~allocator.formulations.staged.LegStructure`), and
:class:`~.leg_kernels.LegKernelOperator` is the compiled twin of the latter. All three have
``apply``, ``apply_t``, ``normal`` and ``factor``, and ``kind`` names them.
"""

from __future__ import annotations

import numpy as np

from ...formulations.staged_lp import StagedLP
from ...ipm_options import IPMOptions
from . import compiled
from .factor import BandedFactor

__all__ = ["DenseOperator", "LegOperator", "make_operator"]

_CHUNK = 2048  # samples per block of the vectorised products (bounds temporaries)


class _NumpyFactor:
    """``factor`` of the numpy operators: banded LAPACK Cholesky of their ``normal`` blocks."""

    def factor(self, D: np.ndarray, reg: float = 1e-13) -> BandedFactor:
        """Regularised factor of ``A^T D A`` (see :class:`~.factor.BandedFactor`)."""
        return BandedFactor(*self.normal(D), self.has_s, reg)


class DenseOperator(_NumpyFactor):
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


class LegOperator(_NumpyFactor):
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


def make_operator(slp: StagedLP, options: IPMOptions):
    """The structured operator when the LP carries a leg structure, else the dense one.

    With a leg structure, ``options.kernels`` picks the compiled (numba) or the numpy
    implementation; ``"auto"`` is numba when it is installed.
    """
    if slp.legs is None:
        return DenseOperator(slp)
    kernels = options.kernels
    if kernels == "numba" and not compiled.AVAILABLE:
        raise ImportError("kernels='numba' but numba is not installed")
    if kernels == "numpy" or not compiled.AVAILABLE:
        return LegOperator(slp)
    from .leg_kernels import LegKernelOperator

    return LegKernelOperator(slp, blas_min_block=options.blas_min_block)
