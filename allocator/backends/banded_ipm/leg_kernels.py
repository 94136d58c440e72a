r"""Compiled (numba) products of the banded IPM for leg-structured LPs.

The rows of a :class:`~allocator.formulations.staged.StagedLP` built with a
:class:`~allocator.formulations.staged.LegStructure` touch the null-space coordinates of a sample
through single legs: row ``i`` of sample ``t`` reads

.. math::
    a_{ti}\, C_{1,t}[\ell_i]\, x_t + b_{ti}\, C_{1,t-1}[\ell_i]\, x_{t-1}
    + G^q_{ti}\, q_t + F^q_{ti}\, q_{t-1} + g_{ti}\, s ,

with ``q_t = y_t[m:]`` the few epigraph columns (``h_t``, ``u_t``). The kernels below evaluate
:math:`A z`, :math:`A^\top \lambda` and the blocks of :math:`A^\top D A` in fused loops over
samples and rows; :class:`LegKernelOperator` wraps them with the interface of the numpy
operators (:mod:`.operators`) and factors through :mod:`.block_cholesky`. All of them release
the GIL. Imported only when numba is installed (:data:`.compiled.AVAILABLE`).
"""

from __future__ import annotations

import numba as nb
import numpy as np

from .block_cholesky import BlockFactor
from .compiled import JIT as _JIT

__all__ = ["LegKernelOperator"]


# ------------------------------------------------------------------------------- products
# Rows are processed in "groups" (unsigned, see _row_groups): runs of consecutive rows whose
# legs are consecutive (``leg = l0 + j``, step 1) or absent (step 0, the padded zero column
# ``n``) and that share their pattern of nonzero q-columns, so that the inner loops run over
# contiguous memory.
# ``xi``/``v``-like per-leg arrays are padded: row ``t + 1`` is sample ``t``, row 0 stands for
# "no predecessor" and column ``n`` for "no leg".


@nb.njit(**_JIT)
def _xi(C1, y, xi):  # pragma: no cover - compiled
    """``xi[t + 1, k] = C1[t, k] . x_t`` (``xi`` zeroed by the caller where padded)."""
    T, n, m = C1.shape
    for t in range(T):
        yt = y[t]
        for k in range(n):
            c = C1[t, k]
            acc = 0.0
            for j in range(m):
                acc += c[j] * yt[j]
            xi[t + 1, k] = acc


@nb.njit(**_JIT)
def _apply(C1, grp, gqi, a, b, GqT, Fq, has_fq, g, y, s, out):  # pragma: no cover
    T, n, m = C1.shape
    r = a.shape[1]
    nq = GqT.shape[1]
    xi = np.zeros((T + 1, n + 1))
    _xi(C1, y, xi)
    for t in range(T):
        xc = xi[t + 1]
        xp = xi[t]
        yt = y[t]
        at = a[t]
        bt = b[t]
        gt = g[t]
        ot = out[t]
        for gi in range(grp.shape[0]):
            r0, L, l0, step, nqg = grp[gi, 0], grp[gi, 1], grp[gi, 2], grp[gi, 3], grp[gi, 4]
            if step == 1:
                for j in range(L):
                    i = r0 + j
                    ot[i] = at[i] * xc[l0 + j] + bt[i] * xp[l0 + j] + gt[i] * s
            else:
                for j in range(L):
                    i = r0 + j
                    ot[i] = gt[i] * s
            for a1 in range(nqg):
                q = gqi[gi, a1]
                yq = yt[m + q]
                Gr = GqT[t, q]
                for j in range(L):
                    ot[r0 + j] += Gr[r0 + j] * yq
        if has_fq and t > 0:
            for i in range(r):
                acc = 0.0
                for q in range(nq):
                    acc += Fq[t, i, q] * y[t - 1, m + q]
                ot[i] += acc


@nb.njit(**_JIT)
def _apply_t(C1T, grp, gqi, a, b, GqT, Fq, has_fq, g, lam, out):  # pragma: no cover
    T, m, n = C1T.shape
    r = a.shape[1]
    nq = GqT.shape[1]
    v = np.zeros((T + 1, n + 1))
    out[:, m:] = 0.0
    sacc = 0.0
    for t in range(T):
        vc = v[t + 1]
        vp = v[t]
        lt = lam[t]
        at = a[t]
        bt = b[t]
        gt = g[t]
        ot = out[t]
        for gi in range(grp.shape[0]):
            r0, L, l0, step, nqg = grp[gi, 0], grp[gi, 1], grp[gi, 2], grp[gi, 3], grp[gi, 4]
            acc = 0.0
            if step == 1:
                for j in range(L):
                    i = r0 + j
                    li = lt[i]
                    vc[l0 + j] += at[i] * li
                    vp[l0 + j] += bt[i] * li
                    acc += gt[i] * li
            else:
                for j in range(L):
                    acc += gt[r0 + j] * lt[r0 + j]
            sacc += acc
            for a1 in range(nqg):
                q = gqi[gi, a1]
                Gr = GqT[t, q]
                acc = 0.0
                for j in range(L):
                    acc += Gr[r0 + j] * lt[r0 + j]
                ot[m + q] += acc
        if has_fq and t > 0:
            for i in range(r):
                for q in range(nq):
                    out[t - 1, m + q] += Fq[t, i, q] * lt[i]
    for t in range(T):
        vt = v[t + 1]
        for j in range(m):
            c = C1T[t, j]
            acc = 0.0
            for k in range(n):
                acc += c[k] * vt[k]
            out[t, j] = acc
    return sacc


@nb.njit(**_JIT)
def _normal(C1T, grp, gqi, a, b, GqT, Fq, has_fq, g, D, Md, Mo, kvec, dd, dgf):  # noqa: E501
    """Blocks of ``A^T D A`` except the ``x``-``x`` parts: lower triangles of the diagonal blocks
    ``Md``, sub-diagonal blocks ``Mo`` (block ``(t, t-1)`` at ``t``), the arrow column ``kvec``,
    and the per-leg weights ``dd`` (``x_t``-``x_t``) and ``dgf`` (``x_t``-``x_(t-1)``) from which
    the caller forms the ``x``-``x`` parts; returns ``kappa``."""
    T, m, n = C1T.shape
    r = a.shape[1]
    nq = GqT.shape[1]
    ddp = np.zeros((T + 1, n + 1))  # padded: row t + 1 is sample t
    kvp = np.zeros((T + 1, n + 1))
    dgf[:] = 0.0
    P = np.zeros((T + 1, nq, n + 1))  # x_t with q_t
    Pf = np.zeros((T, nq, n))  # x_t with q_(t-1)
    Pb = np.zeros((T, nq, n + 1))  # q_t with x_(t-1) (leg weights at t, basis of t-1)
    Md[:] = 0.0
    Mo[:] = 0.0
    kvec[:] = 0.0
    kappa = 0.0
    for t in range(T):
        dc = ddp[t + 1]
        dp = ddp[t]
        kc = kvp[t + 1]
        kp = kvp[t]
        Dt = D[t]
        at = a[t]
        bt = b[t]
        gt = g[t]
        dgt = dgf[t]
        for gi in range(grp.shape[0]):
            r0, L, l0, step, nqg = grp[gi, 0], grp[gi, 1], grp[gi, 2], grp[gi, 3], grp[gi, 4]
            acc = 0.0
            if step == 1:
                for j in range(L):
                    i = r0 + j
                    lj = l0 + j
                    d = Dt[i]
                    A_ = at[i]
                    B_ = bt[i]
                    gd = gt[i] * d
                    dc[lj] += A_ * A_ * d
                    dp[lj] += B_ * B_ * d
                    kc[lj] += A_ * gd
                    kp[lj] += B_ * gd
                    acc += gt[i] * gd
                if t > 0:
                    for j in range(L):
                        i = r0 + j
                        dgt[l0 + j] += at[i] * bt[i] * Dt[i]
            else:
                for j in range(L):
                    i = r0 + j
                    acc += gt[i] * gt[i] * Dt[i]
            kappa += acc
            for a1 in range(nqg):
                q1 = gqi[gi, a1]
                G1 = GqT[t, q1]
                acc = 0.0
                for j in range(L):
                    i = r0 + j
                    acc += G1[i] * gt[i] * Dt[i]
                kvec[t, m + q1] += acc
                if step == 1:
                    Pc = P[t + 1, q1]
                    Pbt = Pb[t, q1]
                    for j in range(L):
                        i = r0 + j
                        gd = Dt[i] * G1[i]
                        Pc[l0 + j] += at[i] * gd
                        Pbt[l0 + j] += bt[i] * gd
                for a2 in range(a1 + 1):
                    q2 = gqi[gi, a2]
                    G2 = GqT[t, q2]
                    acc = 0.0
                    for j in range(L):
                        i = r0 + j
                        acc += G1[i] * G2[i] * Dt[i]
                    if q2 <= q1:
                        Md[t, m + q1, m + q2] += acc
                    else:
                        Md[t, m + q2, m + q1] += acc
        if has_fq and t > 0:
            for i in range(r):
                d = Dt[i]
                gi_ = gt[i] * d
                for q1 in range(nq):
                    fq1 = Fq[t, i, q1] * d
                    kvec[t - 1, m + q1] += Fq[t, i, q1] * gi_
                    for q2 in range(q1 + 1):
                        Md[t - 1, m + q1, m + q2] += fq1 * Fq[t, i, q2]
                    for q2 in range(nq):  # row: q_t (G), column: q_(t-1) (F)
                        Mo[t, m + q2, m + q1] += GqT[t, q2, i] * fq1
    if has_fq:
        _fq_legs(grp, a, b, Fq, D, P, Pf)
    for t in range(T):
        for k in range(n):
            dd[t, k] = ddp[t + 1, k]
    for t in range(T):
        Mdt = Md[t]
        kvt = kvp[t + 1]
        for j in range(m):
            cj = C1T[t, j]
            acc = 0.0
            for k in range(n):
                acc += cj[k] * kvt[k]
            kvec[t, j] = acc
            for q in range(nq):
                pq = P[t + 1, q]
                acc = 0.0
                for k in range(n):
                    acc += pq[k] * cj[k]
                Mdt[m + q, j] = acc
        if t > 0:
            Mot = Mo[t]
            for j in range(m):
                cj = C1T[t, j]
                cp = C1T[t - 1, j]
                for q in range(nq):
                    pf = Pf[t, q]
                    pb = Pb[t, q]
                    acc = 0.0
                    acc2 = 0.0
                    for k in range(n):
                        acc += pf[k] * cj[k]
                        acc2 += pb[k] * cp[k]
                    Mot[j, m + q] = acc
                    Mot[m + q, j] = acc2
    return kappa


@nb.njit(**_JIT)
def _fq_legs(grp, a, b, Fq, D, P, Pf):  # pragma: no cover - compiled
    """Leg terms of the rows with ``F^q`` parts (rare): ``x_(t-1)``-``q_(t-1)`` and
    ``x_t``-``q_(t-1)``."""
    T = a.shape[0]
    nq = Fq.shape[2]
    for t in range(1, T):
        for gi in range(grp.shape[0]):
            r0, L, l0, step = grp[gi, 0], grp[gi, 1], grp[gi, 2], grp[gi, 3]
            if step != 1:
                continue
            for j in range(L):
                i = r0 + j
                d = D[t, i]
                for q in range(nq):
                    fd = d * Fq[t, i, q]
                    P[t, q, l0 + j] += b[t, i] * fd
                    Pf[t, q, l0 + j] += a[t, i] * fd


@nb.njit(**_JIT)
def _scale_columns(C1T, d, out):  # pragma: no cover - compiled
    """``out[t] = C1T[t] diag(d[t])``."""
    T, m, n = C1T.shape
    for t in range(T):
        dt = d[t]
        for j in range(m):
            c = C1T[t, j]
            o = out[t, j]
            for k in range(n):
                o[k] = c[k] * dt[k]


# ------------------------------------------------------------------------------ wrappers
def _row_groups(leg: np.ndarray, qnz: np.ndarray, n: int):
    """Runs of rows with consecutive legs (or none) and equal q-patterns.

    Returns ``groups`` ``(ng, 5)``: first row, length, first leg (``n`` if none), leg step
    (1 or 0) and number of q-columns; and ``group_q`` ``(ng, nq)``: those q-columns.
    """
    r, nq = qnz.shape
    groups, cols = [], []
    i = 0
    while i < r:
        j = i + 1
        if leg[i] >= 0:
            while j < r and leg[j] == leg[j - 1] + 1 and (qnz[j] == qnz[i]).all():
                j += 1
        else:
            while j < r and leg[j] < 0 and (qnz[j] == qnz[i]).all():
                j += 1
        q = np.flatnonzero(qnz[i])
        groups.append((i, j - i, leg[i] if leg[i] >= 0 else n, 1 if leg[i] >= 0 else 0, q.size))
        cols.append(np.pad(q, (0, nq - q.size)))
        i = j
    return (
        # unsigned: numba then indexes without negative-index wraparound checks (3x faster)
        np.ascontiguousarray(groups, dtype=np.uint64),
        np.ascontiguousarray(np.reshape(cols, (len(cols), nq)), dtype=np.int64),
    )


class LegKernelOperator:
    """Products with ``A``, ``A^T`` and the factor of ``A^T D A`` for a leg-structured LP.

    Same interface as :class:`.operators.LegOperator` (``apply``, ``apply_t``, ``factor``).
    """

    kind = "numba"

    def __init__(self, slp, blas_min_block: int = 160):
        legs = slp.legs
        self.blas_min_block = int(blas_min_block)
        self.T, self.r, self.p = slp.n_samples, slp.n_rows, slp.n_vars
        self.m = slp.n_null
        self.has_s = slp.has_global
        self.C1 = np.ascontiguousarray(legs.basis, dtype=float)
        self.leg = np.ascontiguousarray(legs.leg, dtype=np.int64)
        ok = self.leg >= 0
        n = self.C1.shape[1]
        self.a = np.ascontiguousarray(np.where(ok, legs.a, 0.0), dtype=float)
        self.b = np.ascontiguousarray(np.where(ok, legs.b, 0.0), dtype=float)
        self.b[0] = 0.0
        Gq = slp.Gq
        self.GqT = np.ascontiguousarray(Gq.transpose(0, 2, 1), dtype=float)
        self.Fq = np.ascontiguousarray(slp.Fq, dtype=float)
        has_fq = bool(np.any(self.Fq))
        self.g = np.ascontiguousarray(slp.g if self.has_s else np.zeros((self.T, self.r)))
        self.C1T = np.ascontiguousarray(self.C1.transpose(0, 2, 1))
        self.groups, self.group_q = _row_groups(self.leg, np.any(Gq != 0, axis=0), n)
        rest = (self.groups, self.group_q, self.a, self.b, self.GqT, self.Fq, has_fq, self.g)
        self._args = (self.C1, *rest)
        self._args_t = (self.C1T, *rest)

    def apply(self, y: np.ndarray, s: float) -> np.ndarray:
        """``A z`` as ``(T, r)``."""
        out = np.empty((self.T, self.r))
        _apply(*self._args, np.ascontiguousarray(y), float(s), out)
        return out

    def apply_t(self, lam: np.ndarray) -> tuple[np.ndarray, float]:
        """``A^T lambda`` as ``((T, p), scalar)``."""
        out = np.empty((self.T, self.p))
        s = _apply_t(*self._args_t, np.ascontiguousarray(lam), out)
        return out, (float(s) if self.has_s else 0.0)

    def normal(self, D: np.ndarray, _reuse: bool = False):
        """Blocks of ``A^T D A`` (lower triangles of the diagonal blocks), arrow column and
        corner scalar."""
        T, p = self.T, self.p
        n, m = self.C1.shape[1], self.m
        if _reuse and getattr(self, "_buf", None) is not None:
            Md, Mo, dd, dgf, S = self._buf
        else:
            Md, Mo = np.empty((T, p, p)), np.empty((T, p, p))
            dd, dgf, S = np.empty((T, n)), np.empty((T, n)), np.empty((T, m, n))
            if _reuse:
                self._buf = (Md, Mo, dd, dgf, S)
        k = np.empty((T, p))
        kappa = _normal(*self._args_t, np.ascontiguousarray(D), Md, Mo, k, dd, dgf)
        # x-x parts: C1_t^T diag(dd_t) C1_t and C1_t^T diag(dgf_t) C1_(t-1) (batched GEMM)
        _scale_columns(self.C1T, dd, S)
        np.matmul(S, self.C1, out=Md[:, :m, :m])
        if T > 1:
            _scale_columns(self.C1T, dgf, S)
            np.matmul(S[1:], self.C1[:-1], out=Mo[1:, :m, :m])
        return Md, Mo, k, float(kappa)

    def factor(self, D: np.ndarray, reg: float = 1e-13) -> BlockFactor:
        """Factor of ``A^T D A``.

        The normal blocks and the factor live in buffers reused between calls (fresh memory of
        that size costs page faults on every factorisation), so a factor is valid only until
        the next call of ``factor`` on this operator.
        """
        if getattr(self, "_fbuf", None) is None:
            self._fbuf = (np.empty((self.T, self.p, self.p)), np.empty((self.T, self.p, self.p)))
        return BlockFactor(*self.normal(D, _reuse=True), self.has_s, reg, buffers=self._fbuf,
                           blas_min_block=self.blas_min_block)

