"""One sample end to end: its own force scale, the solve, the certificate; and the batched loop
over a trajectory that calls it sample after sample in one compiled function."""

from __future__ import annotations

import numpy as np

from ._compiled import njit
from .certify import certify
from .simplex import OPTIMAL, chol_solve, gram, iviews, solve, views

__all__ = ["allocate_sample", "allocate_batch", "NOT_CERTIFIED", "NOT_FINITE", "STATS"]

NOT_CERTIFIED = 6
NOT_FINITE = 7
STATS = ("H", "U", "V", "bound", "gap", "residual", "pivots", "status")
"""Columns of a sample's statistics row ([N] where a force)."""

_TOL_P = 1e-11  # primal feasibility (scaled forces)
_TOL_D = 1e-12  # dual feasibility (normalised costs)
_WARM_ITER = 24  # pivots from the previous working set before starting from the crash


@njit
def allocate_sample(J, b, lo, hi, K, prev, has_prev, w, scale0, tol, max_iter, cold, fbuf,
                    ibuf, sbuf, out_x, out_y, stats):
    """Allocate one sample in [N]; return its status (``OPTIMAL`` when certified).

    ``J`` (6, n), ``b`` (6,); ``lo``, ``hi``, ``K``: (n,) force bounds and mutation bound [N]
    (``inf`` where none); ``prev``: previous forces [N] (read when ``has_prev``). The sample's
    LP is scaled by the larger of its least-norm peak force and the previous peak force
    (``scale0`` when both vanish). ``out_x`` (n,) [N], ``out_y`` (6,) dynamics multipliers
    (scaled units), ``stats`` (8,) as :data:`STATS`.
    """
    n = J.shape[1]
    return _sample(J, b, lo, hi, K, prev, has_prev, w, scale0, tol, max_iter, cold,
                   views(fbuf, n), iviews(ibuf, n), _sviews(sbuf, n), out_x, out_y, stats)


@njit
def _sviews(sbuf, n):
    """Named views of the scaled-data workspace: ``bs``, ``los``, ``his``, ``ps``, ``cert``,
    ``G``, ``z``."""
    return (sbuf[:6], sbuf[6 : 6 + n], sbuf[6 + n : 6 + 2 * n], sbuf[6 + 2 * n : 6 + 3 * n],
            sbuf[6 + 3 * n : 12 + 3 * n], sbuf[12 + 3 * n : 48 + 3 * n].reshape((6, 6)),
            sbuf[48 + 3 * n : 54 + 3 * n])


@njit
def _sample(J, b, lo, hi, K, prev, has_prev, w, scale0, tol, max_iter, cold, fv, iv, sv, out_x,
            out_y, stats):
    """:func:`allocate_sample` on the workspace's views."""
    n = J.shape[1]
    bs, los, his, ps, cert, G, z = sv
    (x, _, _, mu, _, y, _, _, _, _, _, mug, _, _, _, eg, xe, xh, xu, sg, g, _, _, _) = fv
    wcnt, wl, gw, fixed, _, _, held = iv
    for k in range(8):
        stats[k] = np.nan
    finite = True
    for i in range(6):
        finite &= np.isfinite(b[i])
    # J J^T over every leg: its diagonal is finite when every entry of J is (a non-finite
    # diagonal from huge finite entries is told apart by the scan)
    gram(J, fixed, False, G)
    for i in range(6):
        finite &= np.isfinite(G[i, i])
    if not finite:
        for i in range(6):
            finite &= np.isfinite(b[i])
            for j in range(n):
                finite &= np.isfinite(J[i, j])
        if not finite:
            stats[7] = NOT_FINITE
            return NOT_FINITE
    sc = -1.0
    if chol_solve(G, b, z):  # the least-norm forces J^T z: their peak
        z0, z1, z2, z3, z4, z5 = z[0], z[1], z[2], z[3], z[4], z[5]
        J0, J1, J2, J3, J4, J5 = J[0], J[1], J[2], J[3], J[4], J[5]
        for j in range(n):
            sc = max(sc, abs(z0 * J0[j] + z1 * J1[j] + z2 * J2[j] + z3 * J3[j] + z4 * J4[j]
                             + z5 * J5[j]))
    if has_prev:
        for j in range(n):
            sc = max(sc, abs(prev[j]))
    if not (sc > 0.0 and np.isfinite(sc)):
        sc = scale0
    bmax = 0.0
    for i in range(6):
        bs[i] = b[i] / sc
        bmax = max(bmax, abs(bs[i]))
    # by the reciprocal where it is a normal number (a product, not a quotient, per leg)
    inv = 1.0 / sc
    if 1e-300 < sc < 1e300:
        if has_prev:
            for j in range(n):
                pj = prev[j] * inv
                kj = K[j] * inv
                ps[j] = pj
                los[j] = max(lo[j] * inv, pj - kj)
                his[j] = min(hi[j] * inv, pj + kj)
        else:
            for j in range(n):
                ps[j] = 0.0
                los[j] = lo[j] * inv
                his[j] = hi[j] * inv
    else:
        for j in range(n):
            lj = lo[j] / sc
            hj = hi[j] / sc
            if has_prev:
                ps[j] = prev[j] / sc
                kj = K[j] / sc
                lj = max(lj, ps[j] - kj)
                hj = min(hj, ps[j] + kj)
            else:
                ps[j] = 0.0
            los[j] = lj
            his[j] = hj
    rows = has_prev and w > 0.0  # the mutation rows (with w = 0 they never bind)
    cold = cold or held[0] != (1 if rows else 0)  # the working set held is of the other kind
    held[0] = 1 if rows else 0
    status, it = solve(J, bs, los, his, ps, rows, 1.0 / (1.0 + w), w / (1.0 + w), cold,
                       max_iter, _WARM_ITER, _TOL_P, _TOL_D, fv, iv)
    stats[6] = it
    if status != OPTIMAL:
        stats[7] = status
        return status
    certify(J, bs, los, his, ps, has_prev, rows, w, x, y, g, mu, mug, wcnt, wl, gw, fixed, eg,
            xe, xh, xu, sg, cert)
    V = cert[2]
    gap = (V - cert[3]) / max(V, 1.0 / sc)
    stats[0] = cert[0] * sc
    stats[1] = cert[1] * sc
    stats[2] = V * sc
    stats[3] = cert[3] * sc
    stats[4] = max(gap, 0.0)
    stats[5] = cert[4] * sc
    for j in range(n):
        out_x[j] = x[j] * sc
    for i in range(6):
        out_y[i] = y[i]
    if not (gap <= tol and cert[4] <= tol * max(1.0, bmax)):
        stats[7] = NOT_CERTIFIED
        return NOT_CERTIFIED
    stats[7] = OPTIMAL
    return OPTIMAL


@njit
def allocate_batch(J, b, lo, hi, K, prev, has_prev, w, scale0, tol, max_iter, cold, start,
                   fbuf, ibuf, sbuf, F, Y, S):
    """Samples ``start, start + 1, ...`` of a trajectory in one loop, each from the previous
    one's forces and working set. ``J``: (T, 6, n); ``b``: (T, 6) [N, N·m]; ``lo``, ``hi``:
    (T, n) [N]; ``K``: (n,) [N]; ``prev``: (n,) forces before ``start`` (read when
    ``has_prev``). Writes ``F`` (T, n) [N], ``Y`` (T, 6), ``S`` (T, 8) row by row and returns
    the first sample that is not certified (``T`` when all are)."""
    T, _, n = J.shape
    fv = views(fbuf, n)
    iv = iviews(ibuf, n)
    sv = _sviews(sbuf, n)
    for t in range(start, T):
        p = prev if t == start else F[t - 1]
        hp = has_prev if t == start else True
        st = _sample(J[t], b[t], lo[t], hi[t], K, p, hp, w, scale0, tol, max_iter,
                     cold and t == start, fv, iv, sv, F[t], Y[t], S[t])
        if st != OPTIMAL:
            return t
    return T


def sample_workspace(n: int) -> int:
    """Length of the scaled-data workspace ``sbuf`` for ``n`` legs."""
    return 3 * n + 64
