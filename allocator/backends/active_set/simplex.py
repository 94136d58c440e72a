r"""One sample's LP by a primal--dual active-set (simplex) method on the reduced KKT system.

The iterate is a vertex: a working set ``W`` of ``n - 4`` active constraints (:mod:`.kkt`).
Each iteration assembles and factors the reduced system (order 6 to 8), solves it for the
point and for the multipliers, and makes a few passes over the legs; its cost is O(n).

* **Warm start.** ``W`` is the previous sample's (constraints the new sample lacks dropped).
  If its point and multipliers are both feasible the sample is solved with no pivot.
* **Dual phase** (the point violates a constraint): the most violated constraint enters
  ``W``; the one whose multiplier reaches zero first leaves (dual ratio test). When no
  multiplier decreases, the LP is infeasible. A working set whose multipliers are not
  feasible is first made so by shifting the costs: ``c' = c - sum delta_i n_i`` raises the
  multiplier of constraint ``i`` by ``delta_i`` (to ``|mu_i|``) and leaves the point.
* **Primal phase** (costs restored, the point feasible): the constraint with the most
  negative multiplier leaves ``W``; the first constraint the move reaches enters (primal ratio
  test), until every multiplier is nonnegative.
* **Degeneracy.** After ``_BLAND_AFTER`` consecutive steps of length zero, both phases choose
  by least index (Bland's rule), under which the simplex method cannot cycle; a cap on the
  pivots ends any other failure, and the caller solves that sample by DAQP.
* **Cold start** (first sample, a fault, a working set that is not a vertex): a crash from
  the least-norm forces (:func:`_cold`), then the phases above. So does a warm start whose
  point violates constraints at more than half of the legs (a dual pivot mends about one leg,
  so the previous working set is far: e.g. every mutation changing sign at a reversal).
"""

from __future__ import annotations

import numpy as np

from ._compiled import njit
from .kkt import ALL, TYPES, assemble, coef, dual, exists, primal

__all__ = ["solve", "OPTIMAL", "INFEASIBLE", "ITERATION_LIMIT", "SINGULAR", "UNBOUNDED",
           "TOO_FEW_LEGS"]

OPTIMAL = 0
INFEASIBLE = 1
ITERATION_LIMIT = 2
SINGULAR = 3
UNBOUNDED = 4
TOO_FEW_LEGS = 5

_BLAND_AFTER = 8  # consecutive degenerate steps before least-index choice
_PIVOT = 1e-11  # smallest rate that counts in a ratio test
_ZERO_COST = -2  # dual(): the force components of the cost are all zero


@njit
def _in_w(wcnt, wl, j, t):
    for k in range(wcnt[j]):
        if wl[j, k] == t:
            return k
    return -1


@njit
def _remove(wcnt, wl, gw, j, k):
    """Drop the ``k``-th constraint of leg ``j`` from ``W`` (``j < 0``: global ``-1 - j``)."""
    if j < 0:
        gw[-1 - j] = 0
        return
    for q in range(k, wcnt[j] - 1):
        wl[j, q] = wl[j, q + 1]
    wcnt[j] -= 1


@njit
def _add(wcnt, wl, gw, j, t):
    """Add constraint type ``t`` of leg ``j`` to ``W`` (``j < 0``: global ``-1 - j``)."""
    if j < 0:
        gw[-1 - j] = 1
        return True
    if wcnt[j] >= 3:
        return False
    wl[j, wcnt[j]] = t
    wcnt[j] += 1
    return True


@njit
def gram(J, fixed, masked, G):
    """The lower triangle of ``J J^T`` into ``G`` (6, 6), over every leg or (``masked``) over
    the legs that are not fixed."""
    n = J.shape[1]
    for r in range(6):
        a = J[r]
        for c in range(r + 1):
            q = J[c]
            acc = 0.0
            if masked:
                for j in range(n):
                    acc += 0.0 if fixed[j] else a[j] * q[j]
            else:
                for j in range(n):
                    acc += a[j] * q[j]
            G[r, c] = acc


@njit
def chol_solve(G, b, z):
    """``z = G^-1 b`` by the Cholesky factor of ``G`` (lower triangle, overwritten); false if
    ``G`` is singular."""
    big = 0.0
    for r in range(6):
        big = max(big, G[r, r])
    for c in range(6):
        d = G[c, c]
        for k in range(c):
            d -= G[c, k] * G[c, k]
        if not d > 1e-24 * big:
            return False
        d = np.sqrt(d)
        G[c, c] = d
        for r in range(c + 1, 6):
            acc = G[r, c]
            for k in range(c):
                acc -= G[r, k] * G[c, k]
            G[r, c] = acc / d
    for r in range(6):
        acc = b[r]
        for k in range(r):
            acc -= G[r, k] * z[k]
        z[r] = acc / G[r, r]
    for r in range(5, -1, -1):
        acc = z[r]
        for k in range(r + 1, 6):
            acc -= G[k, r] * z[k]
        z[r] = acc / G[r, r]
    return True


@njit
def _least_norm(J, b, fixed, work, out):
    """``out = J^T (J J^T)^-1 b`` over the legs that are not fixed (6 x 6 Cholesky factor);
    false if ``J J^T`` is singular."""
    n = J.shape[1]
    G = work[:36].reshape((6, 6))
    z = work[36:42]
    gram(J, fixed, True, G)
    if not chol_solve(G, b, z):
        return False
    for j in range(n):
        acc = 0.0
        for i in range(6):
            acc += J[i, j] * z[i]
        out[j] = 0.0 if fixed[j] else acc
    return True


@njit
def _cold(J, b, p, has_prev, fixed, wcnt, wl, gw, work, tau0):
    """A crash vertex from the least-norm forces ``tau0`` (after previous forces ``p``: the
    least-norm change, ``tau0 = p + J^+ (b - J p)``): every leg tied in the direction of its
    least-norm force (at a first sample ``tau = +-h`` with ``u = u_0`` held) or change
    (otherwise ``tau = p +- u`` with ``h = h_0`` held), and five free legs, chosen greedily
    among the smallest least-norm forces (changes) for columns independent of the tied legs'
    sum. ``tau0`` enters with the fixed legs' forces. False when no such columns exist (``J``
    of rank below 6)."""
    n = J.shape[1]
    r = work[42:48]
    for i in range(6):
        r[i] = b[i]
        for j in range(n):
            if fixed[j] or has_prev:
                r[i] -= J[i, j] * (tau0[j] if fixed[j] else p[j])
    if not _least_norm(J, r, fixed, work, tau0):
        return False
    for j in range(n):
        if has_prev and not fixed[j]:
            tau0[j] += p[j]
    R = work[48 : 48 + 6 * n].reshape((6, n))
    g = work[48 + 6 * n : 54 + 6 * n]
    for i in range(6):
        g[i] = 0.0
    scale = 0.0
    for j in range(n):
        wcnt[j] = 0
        if fixed[j]:
            continue
        wcnt[j] = 1
        d = tau0[j] - (p[j] if has_prev else 0.0)
        up = d >= 0.0
        wl[j, 0] = (2 if up else 3) if has_prev else (0 if up else 1)
        sg = 1.0 if up else -1.0
        for i in range(6):
            g[i] += sg * J[i, j]
        scale = max(scale, abs(tau0[j]))
    gw[0] = 1 if has_prev else 0
    gw[1] = 0 if has_prev else 1
    # Gram-Schmidt against the tied legs' column first, then five legs
    gn = 0.0
    for i in range(6):
        gn += g[i] * g[i]
    gn = np.sqrt(gn)
    big = 0.0
    for j in range(n):
        for i in range(6):
            R[i, j] = J[i, j]
            big = max(big, abs(J[i, j]))
    if gn > 1e-10 * big:
        for i in range(6):
            g[i] /= gn
        for j in range(n):
            d = 0.0
            for i in range(6):
                d += g[i] * R[i, j]
            for i in range(6):
                R[i, j] -= d * g[i]
    for _ in range(5):
        best = -1
        bs = np.inf
        for j in range(n):
            if fixed[j] or wcnt[j] == 0:
                continue
            s = 0.0
            for i in range(6):
                s += R[i, j] * R[i, j]
            # independent enough (relative to the leg's own column), then the smallest force
            a = 0.0
            for i in range(6):
                a += J[i, j] * J[i, j]
            if s <= 1e-6 * a or s <= (1e-10 * big) ** 2:
                continue
            score = abs(tau0[j] - (p[j] if has_prev else 0.0)) / np.sqrt(s / a)
            if score < bs:
                bs = score
                best = j
        if best < 0:
            return False
        wcnt[best] = 0
        nrm = 0.0
        for i in range(6):
            nrm += R[i, best] * R[i, best]
        nrm = np.sqrt(nrm)
        for i in range(6):
            g[i] = R[i, best] / nrm
        for j in range(n):
            if fixed[j] or wcnt[j] == 0:
                continue
            d = 0.0
            for i in range(6):
                d += g[i] * R[i, j]
            for i in range(6):
                R[i, j] -= d * g[i]
    return True


@njit
def _leg_violation(x, h, u, p, lo, hi, fixed, has_prev, lv):
    """``lv[j]``: the largest violation of any constraint of leg ``j``, in ``W`` or not
    (``-inf`` for a fixed leg; the constraints of ``W`` hold at the point up to rounding). One
    vector pass."""
    n = x.shape[0]
    if has_prev:
        for j in range(n):
            xj = x[j]
            a = max(abs(xj) - h, abs(xj - p[j]) - u)
            c = max(xj - hi[j], lo[j] - xj)
            lv[j] = -np.inf if fixed[j] else max(a, c)
    else:
        for j in range(n):
            xj = x[j]
            c = max(xj - hi[j], lo[j] - xj)
            lv[j] = -np.inf if fixed[j] else max(abs(xj) - h, c)


@njit
def _violation(x, h, u, p, lo, hi, fixed, has_prev, wcnt, wl, gw, eg, bland, tol, lv):
    """The constraint outside ``W`` to enter in the dual phase: ``(j, t, violation)``;
    ``j = -1 - g`` for global ``g``; violation ``<= tol`` when the point is feasible.
    ``lv`` (n,): scratch for :func:`_leg_violation`, which bounds every leg's candidates, so
    that only a leg above the best so far is searched."""
    _leg_violation(x, h, u, p, lo, hi, fixed, has_prev, lv)
    n = x.shape[0]
    bj = 0
    bt = -1
    bv = tol
    for j in range(n):
        if not lv[j] > bv:
            continue
        mask = 0
        for k in range(wcnt[j]):
            mask |= 1 << wl[j, k]
        xj = x[j]
        for t in range(TYPES):
            if t == 0:
                viol = xj - h
            elif t == 1:
                viol = -xj - h
            elif t == 2:
                if not has_prev:
                    break
                viol = xj - u - p[j]
            elif t == 3:
                viol = p[j] - xj - u
            elif t == 4:
                viol = xj - hi[j]  # -inf where no bound
            else:
                viol = lo[j] - xj
            if viol > bv and not (mask >> t) & 1:
                bv = viol
                bj = j
                bt = t
                if bland:
                    return bj, bt, bv
        if not has_prev:
            viol = xj - hi[j]
            if viol > bv and not (mask >> 4) & 1:
                bv = viol
                bj = j
                bt = 4
                if bland:
                    return bj, bt, bv
            viol = lo[j] - xj
            if viol > bv and not (mask >> 5) & 1:
                bv = viol
                bj = j
                bt = 5
                if bland:
                    return bj, bt, bv
    for g in range(2):
        if gw[g] == 0:
            viol = -(h if g == 0 else u) - eg[g]
            if viol > bv:
                bv = viol
                bj = -1 - g
                bt = 0
                if bland:
                    return bj, bt, bv
    return bj, bt, bv


@njit
def _dual_feasible(mu, mug, tol):
    """Whether no multiplier of ``W`` is below ``-tol`` (one vector pass: ``mu`` and ``mug``
    are 0 outside ``W``)."""
    bad = (mug[0] < -tol) | (mug[1] < -tol)
    for k in range(3):
        m = mu[k]
        for j in range(m.shape[0]):
            bad |= m[j] < -tol
    return not bad


@njit
def solve(J, b, lo, hi, p, has_prev, c_h, c_u, cold, max_iter, warm_iter, tol_p, tol_d, fv,
          iv):
    r"""Solve one sample (scaled data, module docstring). Returns ``(status, pivots)``.

    ``lo``, ``hi``: (n,) bounds with the mutation bound merged in (``-inf``/``inf`` where none;
    ``lo == hi`` fixes a leg, e.g. a passive one); ``p``: previous forces (ignored unless
    ``has_prev``); ``fv``, ``iv``: the :func:`views` and :func:`iviews` of the workspace of
    :func:`workspace_sizes` (made once by the caller), which keeps ``W`` from one call to the
    next. A warm start that needs more than ``warm_iter`` pivots, or whose point violates
    constraints at more than half of the legs that are not fixed, starts again from the crash
    (at most ``max_iter`` pivots). On return ``x`` holds the
    forces, ``hu`` ``h`` and ``u``, and ``y``, ``mu``, ``mug`` the multipliers (with
    ``g = J^T y``). ``J``: (6, n).
    """
    n = J.shape[1]
    x = fv[0]
    eg = fv[15]
    wcnt, wl, gw, fixed, free, piv, _ = iv
    nact = 0
    bad = False
    eg0 = 0.0
    eg1 = 0.0
    for j in range(n):
        lj = lo[j]
        bad |= lj > hi[j]
        f = lj == hi[j]
        fixed[j] = 1 if f else 0
        if f:
            x[j] = lj
            wcnt[j] = 0
            eg0 = min(eg0, -abs(lj))
            if has_prev:
                eg1 = min(eg1, -abs(lj - p[j]))
        else:
            nact += 1
            if not cold:
                k = 0
                while k < wcnt[j]:
                    if exists(wl[j, k], has_prev, lj, hi[j]):
                        k += 1
                    else:
                        _remove(wcnt, wl, gw, j, k)
    if bad:
        return INFEASIBLE, 0
    if nact < 6:
        return TOO_FEW_LEGS, 0
    eg[0] = eg0
    eg[1] = eg1
    st, it = _run(J, b, lo, hi, p, has_prev, c_h, c_u, cold, max_iter if cold else warm_iter,
                  tol_p, tol_d, fv, iv)
    if not cold and st != OPTIMAL and st != INFEASIBLE:
        # the previous working set is far from this sample's: start again from the crash
        st, it2 = _run(J, b, lo, hi, p, has_prev, c_h, c_u, True, max_iter, tol_p, tol_d, fv,
                       iv)
        it += it2
    return st, it


@njit
def _run(J, b, lo, hi, p, has_prev, c_h, c_u, cold, max_iter, tol_p, tol_d, fv, iv):
    """The phases of :func:`solve` from the working set in ``iv`` (``cold``: from the
    crash)."""
    n = J.shape[1]
    (x, dx, ct, mu, dmu, y, dy, v, M, LU, erow, mug, dmug, ctq, sums, eg, xe, xh, xu, sg, g,
     gd, work, hu) = fv
    wcnt, wl, gw, fixed, free, piv, _ = iv
    nF, nE, ok = assemble(J, p, lo, hi, fixed, wcnt, wl, gw, free, erow, M, LU, piv, xe, xh,
                          xu, sg, sums, ALL, -1)
    if cold or not ok:
        for j in range(n):
            dx[j] = x[j]
        if not _cold(J, b, p, has_prev, fixed, wcnt, wl, gw, work, dx):
            return SINGULAR, 0
        nF, nE, ok = assemble(J, p, lo, hi, fixed, wcnt, wl, gw, free, erow, M, LU, piv, xe,
                              xh, xu, sg, sums, ALL, -1)
        if not ok:
            return SINGULAR, 0
    sh = c_h
    su = c_u
    cq = _ZERO_COST  # ct is zero until the costs are shifted
    h, u = primal(J, b, p, lo, hi, wl, nF, nE, free, erow, LU, piv, xe, xh, xu, sg, sums, v, x,
                  -3, 0, eg)
    dual(J, p, lo, hi, wcnt, wl, nF, nE, free, erow, LU, piv, xh, xu, sg, v, ct, sh, su, cq,
         y, mu, mug, g)
    qj, qt, qv = _violation(x, h, u, p, lo, hi, fixed, has_prev, wcnt, wl, gw, eg, False, tol_p,
                            gd)
    if qt >= 0 and not cold:
        far = 0  # legs violated (gd: their largest violations) against legs in the LP
        live = 0
        for j in range(n):
            far += gd[j] > tol_p
            live += fixed[j] == 0
        if 2 * far > live:
            return ITERATION_LIMIT, 0  # solve() starts again from the crash
    if qt >= 0 and not _dual_feasible(mu, mug, tol_d):
        # both infeasible: shift the costs so that this W is dual feasible (mu_i -> |mu_i|)
        cq = -1
        for j in range(n):
            ct[j] = 0.0
        for j in range(n):
            if fixed[j]:
                continue
            for k in range(wcnt[j]):
                if mu[k, j] < 0.0:
                    s, ch, cu, _ = coef(wl[j, k], p[j], lo[j], hi[j])
                    d = -2.0 * mu[k, j]
                    ct[j] -= d * s
                    sh -= d * ch
                    su -= d * cu
        for gg in range(2):
            if gw[gg] and mug[gg] < 0.0:
                d = -2.0 * mug[gg]
                if gg == 0:
                    sh += d
                else:
                    su += d
        dual(J, p, lo, hi, wcnt, wl, nF, nE, free, erow, LU, piv, xh, xu, sg, v, ct, sh, su, cq,
             y, mu, mug, g)
    it = 0
    deg = 0
    # ---------------------------------------------------------------- dual phase
    while qt >= 0:
        if it >= max_iter:
            return ITERATION_LIMIT, it
        it += 1
        bland = deg >= _BLAND_AFTER
        if bland:
            qj, qt, qv = _violation(x, h, u, p, lo, hi, fixed, has_prev, wcnt, wl, gw, eg,
                                    True, tol_p, gd)
        if qj >= 0:
            s, ch, cu, _ = coef(qt, p[qj], lo[qj], hi[qj])
            ctq[0] = s
        else:
            ch = -1.0 if qj == -1 else 0.0
            cu = -1.0 if qj == -2 else 0.0
            ctq[0] = 0.0
        dual(J, p, lo, hi, wcnt, wl, nF, nE, free, erow, LU, piv, xh, xu, sg, v, ctq, ch, cu,
             qj if qj >= 0 else n, dy, dmu, dmug, gd)
        lj, lk, step = _dual_ratio(mu, dmu, mug, dmug, wcnt, gw, fixed, bland)
        if lk < 0:
            return INFEASIBLE, it
        deg = deg + 1 if step <= 1e-14 else 0
        ok, nF, nE, h, u = _swap(J, b, p, lo, hi, fixed, wcnt, wl, gw, free, erow, M, LU, piv,
                                 xe, xh, xu, sg, sums, v, x, eg, ct, sh, su, cq, y, mu, mug, g,
                                 lj, lk, qj, qt)
        if not ok:
            return SINGULAR, it
        qj, qt, qv = _violation(x, h, u, p, lo, hi, fixed, has_prev, wcnt, wl, gw, eg, False,
                                tol_p, gd)
    # ---------------------------------------------------------------- primal phase
    if cq != _ZERO_COST:
        cq = _ZERO_COST
        dual(J, p, lo, hi, wcnt, wl, nF, nE, free, erow, LU, piv, xh, xu, sg, v, ct, c_h, c_u,
             cq, y, mu, mug, g)
    deg = 0
    while not _dual_feasible(mu, mug, tol_d):
        bland = deg >= _BLAND_AFTER
        oj, ok_, mmin = _min_mu(mu, mug, wcnt, gw, fixed, bland, tol_d)
        if it >= max_iter:
            return ITERATION_LIMIT, it
        it += 1
        # open constraint (oj, ok_): every other constraint of W stays active
        dh, du = primal(J, b, p, lo, hi, wl, nF, nE, free, erow, LU, piv, xe, xh, xu, sg, sums, v,
                        dx, oj, ok_, eg)
        ej, et, step = _primal_ratio(x, h, u, dx, dh, du, p, lo, hi, fixed, has_prev, wcnt, wl,
                                     gw, eg, bland, gd)
        if et < 0:
            return UNBOUNDED, it
        deg = deg + 1 if step <= 1e-14 else 0
        ok, nF, nE, h, u = _swap(J, b, p, lo, hi, fixed, wcnt, wl, gw, free, erow, M, LU, piv,
                                 xe, xh, xu, sg, sums, v, x, eg, ct, c_h, c_u, cq, y, mu, mug, g,
                                 oj, ok_, ej, et)
        if not ok:
            return SINGULAR, it
    hu[0] = h
    hu[1] = u
    return OPTIMAL, it


@njit
def _swap(J, b, p, lo, hi, fixed, wcnt, wl, gw, free, erow, M, LU, piv, xe, xh, xu, sg, sums, v,
          x, eg, ct, ch, cu, cq, y, mu, mug, g, oj, ok_, ej, et):
    """One pivot of either phase: constraint ``ok_`` of leg ``oj`` leaves ``W``, type ``et`` of
    leg ``ej`` enters (``j < 0``: global ``-1 - j``); then ``M`` is factored again and the point
    and the multipliers (for the costs ``ct, ch, cu``; ``cq`` as ``jq`` of :func:`dual`)
    solved. Returns ``(ok, nF, nE, h, u)``; ``ok`` false when the new ``W`` is not a vertex."""
    _remove(wcnt, wl, gw, oj, ok_)
    if not _add(wcnt, wl, gw, ej, et):
        return False, 0, 0, 0.0, 0.0
    nF, nE, ok = assemble(J, p, lo, hi, fixed, wcnt, wl, gw, free, erow, M, LU, piv, xe, xh, xu,
                          sg, sums, oj, ej)
    if not ok:
        return False, nF, nE, 0.0, 0.0
    h, u = primal(J, b, p, lo, hi, wl, nF, nE, free, erow, LU, piv, xe, xh, xu, sg, sums, v, x,
                  -3, 0, eg)
    dual(J, p, lo, hi, wcnt, wl, nF, nE, free, erow, LU, piv, xh, xu, sg, v, ct, ch, cu, cq, y,
         mu, mug, g)
    return True, nF, nE, h, u


@njit
def _better(step, rate, best_step, best_rate, bland):
    """Whether a ratio test's candidate beats the best so far: a shorter step, or (unless
    under Bland's rule, which keeps the least index) an equal step with a larger rate."""
    return step < best_step - 1e-15 or (not bland and step <= best_step + 1e-15
                                        and rate > best_rate)


@njit
def _min_mu(mu, mug, wcnt, gw, fixed, bland=False, tol=0.0):
    """The constraint of ``W`` with the most negative multiplier: ``(j, k, mu)`` (``j < 0``:
    global); under Bland's rule the first below ``-tol``."""
    n = wcnt.shape[0]
    bj = 0
    bk = -1
    bm = np.inf
    for j in range(n):
        if fixed[j]:
            continue
        for k in range(wcnt[j]):
            if mu[k, j] < bm:
                bm = mu[k, j]
                bj = j
                bk = k
                if bland and bm < -tol:
                    return bj, bk, bm
    for g in range(2):
        if gw[g] and mug[g] < bm:
            bm = mug[g]
            bj = -1 - g
            bk = 0
            if bland and bm < -tol:
                return bj, bk, bm
    return bj, bk, bm


@njit
def _beaten(num, rate, best_step):
    """Whether the step ``num / rate`` (``rate > 0``) is surely above ``best_step + 1e-15``,
    so that it cannot win a ratio test (:func:`_better`): a product, with a margin far above
    rounding, in place of the quotient."""
    return num > (best_step + 1e-15) * (1.0 + 1e-12) * rate


@njit
def _dual_ratio(mu, dmu, mug, dmug, wcnt, gw, fixed, bland):
    """The constraint of ``W`` to leave: first multiplier to reach zero as the entering
    one grows. ``(j, k, step)``; ``k < 0`` when none decreases (the LP is infeasible).
    (``mu``, ``dmu`` are 0 outside ``W``.)"""
    n = wcnt.shape[0]
    bj = 0
    bk = -1
    bs = np.inf
    br = 0.0
    m0 = mu[0]
    d0 = dmu[0]
    for j in range(n):
        r = d0[j]
        num = max(m0[j], 0.0)
        if (r < -_PIVOT) & (not _beaten(num, -r, bs)):
            s = num / -r
            if _better(s, -r, bs, br, bland):
                bs = s
                br = -r
                bj = j
                bk = 0
        if wcnt[j] > 1:
            for k in range(1, wcnt[j]):
                r = dmu[k, j]
                if r < -_PIVOT:
                    s = max(mu[k, j], 0.0) / -r
                    if _better(s, -r, bs, br, bland):
                        bs = s
                        br = -r
                        bj = j
                        bk = k
    for g in range(2):
        if gw[g]:
            r = dmug[g]
            if r < -_PIVOT:
                s = max(mug[g], 0.0) / -r
                if _better(s, -r, bs, br, bland):
                    bs = s
                    br = -r
                    bj = -1 - g
                    bk = 0
    return bj, bk, bs


@njit
def _primal_ratio(x, h, u, dx, dh, du, p, lo, hi, fixed, has_prev, wcnt, wl, gw, eg, bland,
                  lm):
    """The constraint outside ``W`` that the move ``x + s dx`` reaches first:
    ``(j, t, s)``; ``t < 0`` when none does. ``lm`` (n,): scratch for each leg's least step
    over its six constraints (those of ``W`` too, whose rates vanish), one vector pass; only a
    leg whose least step can beat the best so far is weighed, and of its candidates only
    those whose step can (:func:`_beaten`)."""
    n = x.shape[0]
    big = np.inf
    for j in range(n):
        xj = x[j]
        dj = dx[j]
        pj = p[j]
        # rate and slack of s tau - c_h h - c_u u <= e, types 0 to 5 (module table of .kkt)
        r0 = dj - dh
        r1 = -dj - dh
        r4 = dj
        r5 = -dj
        a0 = max(h - xj, 0.0) / r0 if r0 > _PIVOT else big
        a1 = max(h + xj, 0.0) / r1 if r1 > _PIVOT else big
        a4 = max(hi[j] - xj, 0.0) / r4 if r4 > _PIVOT else big
        a5 = max(xj - lo[j], 0.0) / r5 if r5 > _PIVOT else big
        least = min(min(a0, a1), min(a4, a5))
        if has_prev:
            r2 = dj - du
            r3 = -dj - du
            a2 = max(pj + u - xj, 0.0) / r2 if r2 > _PIVOT else big
            a3 = max(xj + u - pj, 0.0) / r3 if r3 > _PIVOT else big
            least = min(least, min(a2, a3))
        lm[j] = big if fixed[j] else least
    bj = 0
    bt = -1
    bs = np.inf
    br = 0.0
    for j in range(n):
        thr = (bs + 1e-15) * (1.0 + 1e-12)
        if fixed[j] or not lm[j] <= thr:
            continue
        mask = 0
        for k in range(wcnt[j]):
            mask |= 1 << wl[j, k]
        xj = x[j]
        dj = dx[j]
        pj = p[j]
        hj = hi[j]
        lj = lo[j]
        r0 = dj - dh
        s0 = max(h - xj, 0.0)
        r1 = -dj - dh
        s1 = max(h + xj, 0.0)
        r2 = dj - du
        s2 = max(pj + u - xj, 0.0)
        r3 = -dj - du
        s3 = max(xj + u - pj, 0.0)
        r4 = dj
        s4 = max(hj - xj, 0.0)
        r5 = -dj
        s5 = max(xj - lj, 0.0)
        c0 = (r0 > _PIVOT) & (s0 <= thr * r0) & ((mask & 1) == 0)
        c1 = (r1 > _PIVOT) & (s1 <= thr * r1) & ((mask & 2) == 0)
        c2 = has_prev & (r2 > _PIVOT) & (s2 <= thr * r2) & ((mask & 4) == 0)
        c3 = has_prev & (r3 > _PIVOT) & (s3 <= thr * r3) & ((mask & 8) == 0)
        c4 = (hj < np.inf) & (r4 > _PIVOT) & (s4 <= thr * r4) & ((mask & 16) == 0)
        c5 = (lj > -np.inf) & (r5 > _PIVOT) & (s5 <= thr * r5) & ((mask & 32) == 0)
        if not (c0 | c1 | c2 | c3 | c4 | c5):
            continue
        for t in range(TYPES):
            if t == 0:
                c, r, num = c0, r0, s0
            elif t == 1:
                c, r, num = c1, r1, s1
            elif t == 2:
                c, r, num = c2, r2, s2
            elif t == 3:
                c, r, num = c3, r3, s3
            elif t == 4:
                c, r, num = c4, r4, s4
            else:
                c, r, num = c5, r5, s5
            if c and not _beaten(num, r, bs):
                st = num / r
                if _better(st, r, bs, br, bland):
                    bs = st
                    br = r
                    bj = j
                    bt = t
    for g in range(2):
        if gw[g] != 0:
            continue
        r = -(dh if g == 0 else du)
        if r > _PIVOT:
            slack = eg[g] + (h if g == 0 else u)
            st = max(slack, 0.0) / r
            if _better(st, r, bs, br, bland):
                bs = st
                br = r
                bj = -1 - g
                bt = 0
    return bj, bt, bs


def workspace_sizes(n: int) -> tuple[int, int]:
    """Lengths of the float and integer workspaces of :func:`solve` for ``n`` legs."""
    return 23 * n + 320, 6 * n + 32


@njit
def views(fbuf, n):
    """Named views of the float workspace: ``x``, ``dx``, ``ct``, ``mu``, ``dmu`` ((3, n)),
    ``y``, ``dy``, ``v``, ``M``, ``LU``, ``erow``, ``mug``, ``dmug``, ``ctq``, ``sums`` (3, 6),
    ``eg``,
    the primary constraints ``xe``, ``xh``, ``xu``, ``sg``, ``g = J^T y``, ``gd`` (scratch:
    ``J^T dy``, the legs' violations), the
    crash's ``work`` and ``hu`` (``h``, ``u``). Made once per call from Python (each view costs
    a reference count)."""
    o = n + 2
    x = fbuf[:n]
    dx = fbuf[o : o + n]
    o += n
    ct = fbuf[o : o + n]
    o += n
    mu = fbuf[o : o + 3 * n].reshape((3, n))
    o += 3 * n
    dmu = fbuf[o : o + 3 * n].reshape((3, n))
    o += 3 * n
    xe = fbuf[o : o + n]
    o += n
    xh = fbuf[o : o + n]
    o += n
    xu = fbuf[o : o + n]
    o += n
    sg = fbuf[o : o + n]
    o += n
    g = fbuf[o : o + n]
    o += n
    gd = fbuf[o : o + n]
    o += n
    y = fbuf[o : o + 6]
    dy = fbuf[o + 6 : o + 12]
    v = fbuf[o + 12 : o + 20]
    M = fbuf[o + 20 : o + 84].reshape((8, 8))
    LU = fbuf[o + 84 : o + 148].reshape((8, 8))
    sums = fbuf[o + 148 : o + 166].reshape((3, 6))
    erow = fbuf[o + 166 : o + 172].reshape((2, 3))
    mug = fbuf[o + 172 : o + 174]
    dmug = fbuf[o + 174 : o + 176]
    ctq = fbuf[o + 176 : o + 177]
    eg = fbuf[o + 178 : o + 180]
    work = fbuf[o + 184 : o + 248 + 6 * n]
    hu = fbuf[n : n + 2]
    return (x, dx, ct, mu, dmu, y, dy, v, M, LU, erow, mug, dmug, ctq, sums, eg, xe, xh, xu,
            sg, g, gd, work, hu)


@njit
def iviews(ibuf, n):
    """Named views of the integer workspace: ``wcnt``, ``wl``, ``gw``, ``fixed``, ``free``,
    ``piv`` and ``rows`` (1,), whether the working set held has mutation rows."""
    wcnt = ibuf[:n]
    wl = ibuf[n : 4 * n].reshape((n, 3))
    gw = ibuf[4 * n : 4 * n + 2]
    fixed = ibuf[4 * n + 2 : 5 * n + 2]
    free = ibuf[5 * n + 2 : 5 * n + 10]
    piv = ibuf[5 * n + 10 : 5 * n + 18]
    rows = ibuf[ibuf.shape[0] - 1 :]
    return wcnt, wl, gw, fixed, free, piv, rows
