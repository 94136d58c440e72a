r"""A compiled bounded-variable simplex for the capacity LPs of one sample.

For a sample's ``J`` (6, n), wrench ``b`` (6,) and force bounds, and a direction ``d`` (6,) of
wrench space, the LP

.. math:: \max s \quad \text{s.t.}\quad J \tau - s d = b,\quad lo \le \tau \le hi,\quad s \ge 0

gives how far the wrench can move from ``b`` along ``d`` with an allocation still within the
bounds. It has six equality rows whatever the number of legs, so its bases are 6 x 6: a pivot
is two 6 x 6 solves and one pass over the legs to price them. Phase 1 starts from the legs at
their bounds and six artificial columns; phase 2 maximises ``s`` with the artificials held at
zero. A basis can be handed from one solve to the next (the same direction at the next sample,
usually still optimal: no pivot); it is used when its point is feasible, and otherwise phase 1
starts from its legs at the bounds they were at. Dantzig's rule picks the entering column,
Bland's rule after :data:`_DEGENERATE_BLAND` degenerate pivots in a row (which terminates).

Every solve ends with the multipliers ``y`` of its basis, and the bound
``U(y) = -(y^T b + sum_j min(r_j lo_j, r_j hi_j))`` (``r = c - A^T y``) that weak duality gives
for any ``y`` with ``y^T d >= 1``: :func:`dual_bound`.
"""

from __future__ import annotations

import numpy as np

from .active_set._compiled import njit

__all__ = ["OPTIMAL", "INFEASIBLE", "ITERATION_LIMIT", "SINGULAR", "UNBOUNDED", "solve_direction",
           "solve_trajectory", "dual_bound", "new_state"]

OPTIMAL, INFEASIBLE, ITERATION_LIMIT, SINGULAR, UNBOUNDED = 0, 1, 2, 3, 4
_LOWER, _UPPER, _BASIC, _FIXED = 0, 1, 2, 3
_DEGENERATE_BLAND = 10


def new_state(n: int):
    """``(basis (6,) int, status (n + 7,) int, x (n + 7,) float)``: an empty start (the next
    solve is cold: ``basis[0] = -1``)."""
    basis = np.full(6, -1, dtype=np.int64)
    return basis, np.zeros(n + 7, dtype=np.int64), np.zeros(n + 7)


@njit
def _column(J, d, sign, j, out):
    n = J.shape[1]
    if j < n:
        for i in range(6):
            out[i] = J[i, j]
    elif j == n:
        for i in range(6):
            out[i] = -d[i]
    else:
        for i in range(6):
            out[i] = 0.0
        out[j - n - 1] = sign[j - n - 1]


@njit
def _lu(A, piv):
    """In-place LU of the 6 x 6 ``A`` with partial pivoting; False if singular."""
    for k in range(6):
        p = k
        big = abs(A[k, k])
        for i in range(k + 1, 6):
            if abs(A[i, k]) > big:
                big = abs(A[i, k])
                p = i
        piv[k] = p
        if big < 1e-13:
            return False
        if p != k:
            for c in range(6):
                t = A[k, c]
                A[k, c] = A[p, c]
                A[p, c] = t
        for i in range(k + 1, 6):
            A[i, k] /= A[k, k]
            f = A[i, k]
            for c in range(k + 1, 6):
                A[i, c] -= f * A[k, c]
    return True


@njit
def _solve(A, piv, r):
    """``B x = r`` in place (``A``, ``piv``: the LU of B)."""
    for k in range(6):
        p = piv[k]
        if p != k:
            t = r[k]
            r[k] = r[p]
            r[p] = t
    for i in range(6):
        for k in range(i):
            r[i] -= A[i, k] * r[k]
    for i in range(5, -1, -1):
        for k in range(i + 1, 6):
            r[i] -= A[i, k] * r[k]
        r[i] /= A[i, i]


@njit
def _solve_t(A, piv, r):
    """``B^T x = r`` in place."""
    for i in range(6):
        for k in range(i):
            r[i] -= A[k, i] * r[k]
        r[i] /= A[i, i]
    for i in range(5, -1, -1):
        for k in range(i + 1, 6):
            r[i] -= A[k, i] * r[k]
    for k in range(5, -1, -1):
        p = piv[k]
        if p != k:
            t = r[k]
            r[k] = r[p]
            r[p] = t


@njit
def _bounds(j, n, lo, hi, phase):
    if j < n:
        return lo[j], hi[j]
    if j == n:
        return 0.0, np.inf
    return (0.0, np.inf) if phase == 1 else (0.0, 0.0)


@njit
def _cost(j, n, phase):
    if phase == 1:
        return 1.0 if j > n else 0.0
    return -1.0 if j == n else 0.0


@njit
def _basic_point(J, b, d, sign, basis, status, x, LU, piv, col):
    """``x_B`` from the nonbasic values; False if the basis is singular."""
    n = J.shape[1]
    rhs = b.copy()
    for j in range(n + 7):
        if status[j] != _BASIC and x[j] != 0.0:
            _column(J, d, sign, j, col)
            for i in range(6):
                rhs[i] -= col[i] * x[j]
    for k in range(6):
        _column(J, d, sign, basis[k], col)
        for i in range(6):
            LU[i, k] = col[i]
    if not _lu(LU, piv):
        return False
    _solve(LU, piv, rhs)
    for k in range(6):
        x[basis[k]] = rhs[k]
    return True


@njit
def solve_direction(J, b, lo, hi, d, basis, status, x, y, tol, max_iter):
    """``max s``: see the module docstring. ``J`` (6, n), ``b`` (6,), ``lo``/``hi`` (n,) finite,
    ``d`` (6,); ``basis`` (6,), ``status`` (n + 7,), ``x`` (n + 7,): the state, reused as a
    warm start when ``basis[0] >= 0``; ``y`` (6,): the multipliers on return. ``x[n]`` is
    ``s``. Returns ``(status, pivots)``."""
    n = J.shape[1]
    sign = np.ones(6)
    LU = np.empty((6, 6))
    piv = np.zeros(6, dtype=np.int64)
    col = np.empty(6)
    w = np.empty(6)
    phase = 2
    warm = basis[0] >= 0
    had_basis = warm
    if warm:
        for j in range(n + 1, n + 7):  # artificials held at zero
            if status[j] != _BASIC:
                status[j] = _FIXED
                x[j] = 0.0
        for j in range(n + 1):
            if status[j] == _LOWER:
                x[j] = lo[j] if j < n else 0.0
            elif status[j] == _UPPER:
                x[j] = hi[j]
        if _basic_point(J, b, d, sign, basis, status, x, LU, piv, col):
            for k in range(6):
                j = basis[k]
                lb, ub = _bounds(j, n, lo, hi, 2)
                if x[j] < lb - tol or x[j] > ub + tol:
                    warm = False
                    break
        else:
            warm = False
    if not warm:
        # phase 1 from the legs at a bound, s = 0 and six artificials: a leg keeps the bound
        # it was at in the handed basis (a crash close to it), the others take the one
        # nearer zero
        for j in range(n):
            keep = had_basis and status[j] == _UPPER
            if had_basis and (status[j] == _LOWER or keep):
                pass
            elif abs(lo[j]) <= abs(hi[j]):
                status[j] = _LOWER
            else:
                status[j] = _UPPER
            x[j] = hi[j] if status[j] == _UPPER else lo[j]
        status[n], x[n] = _LOWER, 0.0
        r = b.copy()
        for j in range(n):
            for i in range(6):
                r[i] -= J[i, j] * x[j]
        for i in range(6):
            sign[i] = 1.0 if r[i] >= 0 else -1.0
            basis[i] = n + 1 + i
            status[n + 1 + i] = _BASIC
            x[n + 1 + i] = abs(r[i])
        phase = 1
        _basic_point(J, b, d, sign, basis, status, x, LU, piv, col)
    pivots = 0
    degenerate = 0
    while True:
        # multipliers of the basis: B^T y = c_B
        for k in range(6):
            y[k] = _cost(basis[k], n, phase)
        _solve_t(LU, piv, y)
        # pricing
        q = -1
        best = 0.0
        up = True
        for j in range(n + 7):
            st = status[j]
            if st == _BASIC or st == _FIXED:
                continue
            _column(J, d, sign, j, col)
            rj = _cost(j, n, phase)
            for i in range(6):
                rj -= y[i] * col[i]
            lb, ub = _bounds(j, n, lo, hi, phase)
            if ub - lb <= 0.0:
                continue
            if st == _LOWER and rj < -tol:
                score = -rj
                inc = True
            elif st == _UPPER and rj > tol:
                score = rj
                inc = False
            else:
                continue
            if degenerate >= _DEGENERATE_BLAND:
                q, up = j, inc
                break
            if score > best:
                best, q, up = score, j, inc
        if q < 0:
            if phase == 1:
                infeas = 0.0
                for j in range(n + 1, n + 7):
                    infeas += x[j]
                if infeas > tol * (1.0 + np.abs(b).max()):
                    return INFEASIBLE, pivots
                phase = 2
                for j in range(n + 1, n + 7):
                    if status[j] != _BASIC:
                        status[j] = _FIXED
                        x[j] = 0.0
                degenerate = 0
                continue
            return OPTIMAL, pivots
        if pivots >= max_iter:
            return ITERATION_LIMIT, pivots
        # direction: x_B moves by -theta * B^-1 a_q when x_q increases
        _column(J, d, sign, q, w)
        _solve(LU, piv, w)
        sgn = 1.0 if up else -1.0
        lq, uq = _bounds(q, n, lo, hi, phase)
        theta = uq - lq  # a bound flip of the entering variable
        leave = -1
        leave_up = False
        for k in range(6):
            wk = sgn * w[k]
            j = basis[k]
            lb, ub = _bounds(j, n, lo, hi, phase)
            if wk > 1e-11:
                step = (x[j] - lb) / wk
                if step < theta:
                    theta, leave, leave_up = step, k, False
            elif wk < -1e-11:
                step = (ub - x[j]) / -wk
                if step < theta:
                    theta, leave, leave_up = step, k, True
        if not np.isfinite(theta):
            return UNBOUNDED, pivots
        if theta < 0.0:
            theta = 0.0
        degenerate = degenerate + 1 if theta <= 1e-12 else 0
        x[q] += sgn * theta
        for k in range(6):
            x[basis[k]] -= sgn * theta * w[k]
        pivots += 1
        if leave < 0:  # the entering variable reaches its other bound
            status[q] = _LOWER if status[q] == _UPPER else _UPPER
            continue
        j_out = basis[leave]
        lb, ub = _bounds(j_out, n, lo, hi, phase)
        x[j_out] = ub if leave_up else lb
        status[j_out] = _UPPER if leave_up else _LOWER
        if j_out > n and phase == 2:
            status[j_out] = _FIXED
        basis[leave] = q
        status[q] = _BASIC
        if not _basic_point(J, b, d, sign, basis, status, x, LU, piv, col):
            return SINGULAR, pivots


@njit
def dual_bound(J, b, lo, hi, d, y) -> float:
    """The upper bound on ``max s`` that the multipliers ``y`` certify (weak duality; ``inf``
    when ``y^T d`` is not positive): with ``y`` scaled to ``y^T d = 1``,
    ``U = -y^T b - sum_j min(-g_j lo_j, -g_j hi_j)``, ``g = J^T y``, i.e. the largest ``s``
    any allocation in the bounds could reach along ``d``."""
    n = J.shape[1]
    yd = 0.0
    for i in range(6):
        yd += y[i] * d[i]
    if not yd > 0.0:
        return np.inf
    u = 0.0
    for i in range(6):
        u -= y[i] * b[i]
    for j in range(n):
        g = 0.0
        for i in range(6):
            g += J[i, j] * y[i]
        u += max(g * lo[j], g * hi[j])
    return u / yd


@njit
def solve_trajectory(J, b, lo, hi, dirs, tol, max_iter, s_out, u_out, y_out, flag_out):
    """Every direction LP of every sample, in one compiled loop, each direction warm-started
    from its basis at the previous sample.

    ``J`` (T, 6, n), ``b`` (T, 6), ``lo``/``hi`` (T, n), ``dirs`` (V, 6), all in the sample's
    force unit. Writes ``s_out``, ``u_out`` (T, V): the primal ``s`` and its certified bound;
    ``y_out`` (T, V, 6) the multipliers; ``flag_out`` (T, V): 0 certified, 1 infeasible (the
    sample's wrench is outside the zonotope), 2 not certified (to be solved elsewhere). Returns
    the pivots in all.
    """
    T, _, n = J.shape
    V = dirs.shape[0]
    basis = np.full((V, 6), -1, dtype=np.int64)
    status = np.zeros((V, n + 7), dtype=np.int64)
    x = np.zeros((V, n + 7))
    y = np.zeros(6)
    pivots = 0
    for t in range(T):
        Jt, bt, lt, ht = J[t], b[t], lo[t], hi[t]
        scale = 1.0
        for i in range(6):
            scale = max(scale, abs(bt[i]))
        for v in range(V):
            st, piv = solve_direction(Jt, bt, lt, ht, dirs[v], basis[v], status[v], x[v], y,
                                      tol, max_iter)
            pivots += piv
            for i in range(6):
                y_out[t, v, i] = y[i]
            if st == INFEASIBLE:
                flag_out[t, v] = 1
                basis[v, 0] = -1
                continue
            if st != OPTIMAL:
                flag_out[t, v] = 2
                basis[v, 0] = -1
                continue
            s = x[v, n]
            u = dual_bound(Jt, bt, lt, ht, dirs[v], y)
            ok = u - s <= tol * (1.0 + abs(s))
            for j in range(n):
                if x[v, j] < lt[j] - tol or x[v, j] > ht[j] + tol:
                    ok = False
            for i in range(6):
                r = -bt[i] - s * dirs[v, i]
                for j in range(n):
                    r += Jt[i, j] * x[v, j]
                if abs(r) > tol * scale:
                    ok = False
            s_out[t, v] = s
            u_out[t, v] = max(u, s)
            flag_out[t, v] = 0 if ok else 2
            if not ok:
                basis[v, 0] = -1
    return pivots
