r"""Compiled (numba) kernels of the banded interior-point method for leg-structured LPs.

The rows of a :class:`~allocator.formulations.staged.StagedLP` built with a
:class:`~allocator.formulations.staged.LegStructure` touch the null-space coordinates of a sample
through single legs: row ``i`` of sample ``t`` reads

.. math::
    a_{ti}\, C_{1,t}[\ell_i]\, x_t + b_{ti}\, C_{1,t-1}[\ell_i]\, x_{t-1}
    + G^q_{ti}\, q_t + F^q_{ti}\, q_{t-1} + g_{ti}\, s ,

with ``q_t = y_t[m:]`` the few epigraph columns (``h_t``, ``u_t``). The kernels below evaluate
:math:`A z`, :math:`A^\top \lambda` and the blocks of :math:`A^\top D A` in fused loops over
samples and rows, and factor the block-tridiagonal normal matrix with a block Cholesky
(:math:`L_t L_t^\top = M_t - W_t W_t^\top`, :math:`W_t = M_{t,t-1} L_{t-1}^{-\top}`), cost
:math:`O(T p^3)`. All of them release the GIL.

Only imported when numba is installed; :mod:`allocator.backends.banded_ipm` falls back to its
numpy/LAPACK implementation otherwise (or when ``Settings.kernels="numpy"``).
"""

from __future__ import annotations

import numba as nb
import numpy as np

from ..errors import NumericalError

__all__ = ["LegKernelOperator", "BlockFactor"]

_FM = {"reassoc", "contract"}  # let LLVM vectorise reductions; no finite-math assumptions
_JIT = dict(nogil=True, cache=True, fastmath=_FM, error_model="numpy")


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


# ------------------------------------------------------------------------- factorisation
@nb.njit(**_JIT)
def _btchol(Md, Mo, sc, reg, L, WT):  # pragma: no cover - compiled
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


def _btchol_blas(Md, Mo, sc, reg, L, WT):
    """:func:`_btchol` with one ``dsyrk``, ``dpotrf`` and ``dtrsm`` per block (same contract).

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
def _btsolve(L, WT, sc, rhs, out):  # pragma: no cover - compiled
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

    Same interface as ``banded_ipm._LegOperator`` (``apply``, ``apply_t``, ``factor``).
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

        The normal blocks and the factor live in buffers reused between calls (fresh memory
        costs page faults: about 2 s per factorisation of 6x6, 450 MB, on the 2-core VM), so a
        factor is valid only until the next call of ``factor`` on this operator.
        """
        if getattr(self, "_fbuf", None) is None:
            self._fbuf = (np.empty((self.T, self.p, self.p)), np.empty((self.T, self.p, self.p)))
        return BlockFactor(*self.normal(D, _reuse=True), self.has_s, reg, buffers=self._fbuf,
                           blas_min_block=self.blas_min_block)


class BlockFactor:
    """Regularised block Cholesky factor of the arrow matrix ``[[K, k], [k^T, kappa]]``.

    ``K`` is Jacobi-scaled to unit diagonal, so ``reg`` is relative; it is raised a
    hundredfold while a pivot is not positive (at most 8 times). ``buffers``: optional
    ``(L, WT)`` arrays ``(T, p, p)`` to hold the factor (overwritten). Blocks of
    ``blas_min_block`` or more variables are factored through LAPACK (:func:`_btchol_blas`;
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
        chol = _btchol_blas if p >= blas_min_block else _btchol
        for _ in range(8):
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
            self.k = k
            self.v = self._solve_k(k)
            self.sigma = kappa - float(np.sum(k * self.v))
            floor = 1e-14 * max(abs(kappa), 1e-300)
            if not self.sigma > floor:
                self.sigma = floor + max(self.sigma, 0.0)

    def _solve_k(self, rhs: np.ndarray) -> np.ndarray:
        out = np.empty(self.shape)
        _btsolve(self.L, self.WT, self.sc, np.ascontiguousarray(rhs), out)
        return out

    def solve(self, ry: np.ndarray, rs: float) -> tuple[np.ndarray, float]:
        u = self._solve_k(ry)
        if not self.has_s:
            return u, 0.0
        ds = (rs - float(np.sum(self.k * u))) / self.sigma
        return u - self.v * ds, ds


# --------------------------------------------------------------------------- elementwise
@nb.njit(**_JIT)
def _step_lengths(w, dw, lam, dl):  # pragma: no cover - compiled
    ap = np.inf
    ad = np.inf
    for i in range(w.size):
        if dw[i] < 0.0:
            r = -w[i] / dw[i]
            if r < ap:
                ap = r
        if dl[i] < 0.0:
            r = -lam[i] / dl[i]
            if r < ad:
                ad = r
    return ap, ad


@nb.njit(**_JIT)
def _direction_rhs(D, rc, lam, rp, q):  # pragma: no cover - compiled
    for i in range(D.size):
        q[i] = D[i] * (rc[i] / lam[i] - rp[i])


@nb.njit(**_JIT)
def _direction_duals(D, Adz, q, rc, w, lam, dl, dw):  # pragma: no cover - compiled
    for i in range(D.size):
        v = D[i] * Adz[i] - q[i]
        dl[i] = v
        dw[i] = (-rc[i] - w[i] * v) / lam[i]


def step_lengths(w, dw, lam, dl) -> tuple[float, float]:
    """Largest ``a_p``, ``a_d`` with ``w + a_p dw >= 0``, ``lam + a_d dl >= 0`` (``inf`` if
    unbounded)."""
    ap, ad = _step_lengths(w.ravel(), dw.ravel(), lam.ravel(), dl.ravel())
    return float(ap), float(ad)


def direction_rhs(D, rc, lam, rp):
    """``q = D (rc / lam - rp)``."""
    q = np.empty_like(D)
    _direction_rhs(D.ravel(), rc.ravel(), lam.ravel(), rp.ravel(), q.ravel())
    return q


def direction_duals(D, Adz, q, rc, w, lam):
    """``dl = D A dz - q`` and ``dw = (-rc - w dl) / lam``."""
    dl = np.empty_like(D)
    dw = np.empty_like(D)
    _direction_duals(
        D.ravel(),
        Adz.ravel(),
        q.ravel(),
        rc.ravel(),
        w.ravel(),
        lam.ravel(),
        dl.ravel(),
        dw.ravel(),
    )
    return dl, dw


@nb.njit(**_JIT)
def _residual_stats(Az, w, e, lam, rp):  # pragma: no cover - compiled
    pmax = 0.0
    el = 0.0
    wl = 0.0
    for i in range(Az.size):
        v = Az[i] + w[i] - e[i]
        rp[i] = v
        if abs(v) > pmax:
            pmax = abs(v)
        el += e[i] * lam[i]
        wl += w[i] * lam[i]
    return pmax, el, wl


@nb.njit(**_JIT)
def _affine_mu(w, dw, lam, dl, ap, ad):  # pragma: no cover - compiled
    acc = 0.0
    for i in range(w.size):
        acc += (w[i] + ap * dw[i]) * (lam[i] + ad * dl[i])
    return acc


@nb.njit(**_JIT)
def _combined_target(w, lam, dw, dl, shift, rc):  # pragma: no cover - compiled
    for i in range(w.size):
        rc[i] = w[i] * lam[i] + dw[i] * dl[i] - shift


@nb.njit(**_JIT)
def _corrector_target(w, dw, lam, dl, at, target, rc, out):  # pragma: no cover - compiled
    lo = 0.1 * target
    hi = 10.0 * target
    for i in range(w.size):
        v = (w[i] + at * dw[i]) * (lam[i] + at * dl[i])
        c = min(max(v, lo), hi) - v
        if c < -hi:
            c = -hi
        out[i] = rc[i] - c


@nb.njit(**_JIT)
def _advance(v, dv, a, floor):  # pragma: no cover - compiled
    ok = True
    for i in range(v.size):
        x = v[i] + a * dv[i]
        if not np.isfinite(x):
            ok = False
        v[i] = max(x, floor)
    return ok


def residual_stats(Az, w, e, lam):
    """``rp = A z + w - e`` and ``(max |rp|, e . lam, w . lam)`` in one pass."""
    rp = np.empty_like(Az)
    pmax, el, wl = _residual_stats(Az.ravel(), w.ravel(), e.ravel(), lam.ravel(), rp.ravel())
    return rp, float(pmax), float(el), float(wl)


def affine_mu(w, dw, lam, dl, ap, ad) -> float:
    """``sum((w + ap dw) (lam + ad dl))``."""
    return float(_affine_mu(w.ravel(), dw.ravel(), lam.ravel(), dl.ravel(), ap, ad))


def combined_target(w, lam, dw, dl, shift):
    """Mehrotra's complementarity target ``w lam + dw dl - shift``."""
    rc = np.empty_like(w)
    _combined_target(w.ravel(), lam.ravel(), dw.ravel(), dl.ravel(), shift, rc.ravel())
    return rc


def corrector_target(w, dw, lam, dl, at, target, rc):
    """Gondzio's corrected target: ``rc - (clip(v, 0.1 t, 10 t) - v)`` (the correction floored
    at ``-10 t``) with ``v = (w + at dw)(lam + at dl)``."""
    out = np.empty_like(rc)
    _corrector_target(
        w.ravel(), dw.ravel(), lam.ravel(), dl.ravel(), at, target, rc.ravel(), out.ravel()
    )
    return out


def advance(v, dv, a, floor=1e-300):
    """``max(v + a dv, floor)`` in place (a fresh copy of ``v``); ``None`` if not finite."""
    v = np.array(v, copy=True)
    return v if _advance(v.ravel(), dv.ravel(), a, floor) else None
