r"""The reduced KKT system of one sample's LP at a vertex: at most 8 x 8, whatever the legs.

The LP (forces scaled to O(1), costs normalised, docs/methods.md) is, over
:math:`x = (\tau_1, \dots, \tau_n, h, u)`,

.. math::
    \min\ c_h h + c_u u \quad\text{s.t.}\quad J\tau = b,\qquad
    n_i^\top x \le e_i \ (i \in \text{leg and global constraints}).

Each leg ``j`` has up to six constraints, numbered by type ``k``:

====  ==========================  ===  =====  =====  ============
type  constraint                  s    c_h    c_u    e
====  ==========================  ===  =====  =====  ============
0     :math:`\tau_j - h \le 0`    +1   -1     0      0
1     :math:`-\tau_j - h \le 0`   -1   -1     0      0
2     :math:`\tau_j - u \le p_j`  +1   0      -1     p_j
3     :math:`-\tau_j - u \le -p_j` -1  0      -1     -p_j
4     :math:`\tau_j \le v_j`      +1   0      0      v_j
5     :math:`-\tau_j \le -l_j`    -1   0      0      -l_j
====  ==========================  ===  =====  =====  ============

and two global ones, :math:`-h \le -h_0` and :math:`-u \le -u_0`, where ``h_0`` and ``u_0``
are the peak force and mutation of the fixed (e.g. passive) legs, which leave the LP. A
working set ``W`` (the constraints held active) is stored per leg: ``wcnt[j]`` of them,
types ``wl[j, :wcnt[j]]``, the first one *primary*. A leg with none is *free*. The primary
eliminates
:math:`\tau_j = s(e - c_h h - c_u u)`; every further constraint of the leg, and each global one
in ``W``, becomes a row in ``(h, u)`` alone. What is left is square when ``W`` is a vertex:

.. math::
    M = \begin{pmatrix} a_F & g_H & g_U \\ 0 & e_h & e_u \end{pmatrix}, \qquad
    g_H = -\sum_{\text{tied}} s_j c_{h,j} a_j,\quad g_U = -\sum_{\text{tied}} s_j c_{u,j} a_j,

with ``a_F`` the columns of the free legs and at most two ``(h, u)`` rows (more would be
linearly dependent), so ``M`` has order 6, 7 or 8. Its primal solve gives every force; its
transposed solve gives the dynamics multipliers ``y`` and, from them, the multiplier of every
constraint in ``W`` in one pass over the legs.

Every function takes ``J`` as given, (6, n), and works leg by leg on contiguous rows, so that
each pass over the legs is a vector loop. :func:`assemble` also writes the primary constraint
of every leg as coefficients of its force, :math:`\tau_j = x_e + x_h h + x_u u`
(``xe``, ``xh``, ``xu``: ``s e``, ``-s c_h``, ``-s c_u``; a fixed leg ``x_e = l_j``, a free one
zeros) with its sign ``sg`` (0 when not tied), and the sums ``g_H = sum_j x_{h,j} a_j``,
``g_U = sum_j x_{u,j} a_j``, ``rb = sum_j x_{e,j} a_j``: the point and the multipliers then
take one pass over the legs each, and a direction none over ``J``. A pivot changes the primary
constraint of at most two legs, so it updates the sums by their columns instead of a pass.
"""

from __future__ import annotations

import numpy as np

from ._compiled import njit

__all__ = ["coef", "exists", "assemble", "primal", "dual", "TYPES", "MAXE", "ALL"]

TYPES = 6
"""Constraint types of a leg."""
MAXE = 2
"""Most ``(h, u)`` rows a vertex can hold."""
_SINGULAR = 1e-13  # smallest pivot of M relative to its largest entry


@njit
def coef(t, p, lo, hi):
    """``(s, c_h, c_u, e)`` of constraint type ``t`` of a leg (module table)."""
    s = 1.0 - 2.0 * (t & 1)
    ch = -1.0 if t < 2 else 0.0
    cu = -1.0 if (t == 2 or t == 3) else 0.0
    if t < 2:
        e = 0.0
    elif t < 4:
        e = s * p
    elif t == 4:
        e = hi
    else:
        e = -lo
    return s, ch, cu, e


@njit
def exists(t, has_prev, lo, hi):
    """Whether constraint type ``t`` is part of the LP (mutation rows need previous forces,
    bound rows a finite bound)."""
    if t < 2:
        return True
    if t < 4:
        return has_prev
    if t == 4:
        return hi < np.inf
    return lo > -np.inf


ALL = -2
"""``j1`` of :func:`assemble`: every leg's primary constraint is computed again."""


@njit
def _primary(j, p, lo, hi, fixed, wcnt, wl):
    """``(sg, xh, xu, xe)`` of leg ``j`` (module docstring), without branches."""
    t = wl[j, 0]
    tied = (wcnt[j] > 0) & (fixed[j] == 0)
    s1 = -1.0 if t & 1 else 1.0
    pj = p[j]
    hj = hi[j]
    lj = lo[j]
    se = 0.0 if t < 2 else (pj if t < 4 else (hj if t == 4 else lj))
    return (s1 if tied else 0.0, s1 if tied & (t < 2) else 0.0,
            s1 if tied & ((t >> 1) == 1) else 0.0, se if tied else (lj if fixed[j] else 0.0))


@njit
def assemble(J, p, lo, hi, fixed, wcnt, wl, gw, free, erow, M, LU, piv, xe, xh, xu, sg, sums,
             j1, j2):
    """Build and factor ``M`` for the working set; return ``(nF, nE, ok)``.

    ``free``: (8,) the free legs found; ``erow``: (2, 3) of each ``(h, u)`` row its owner
    (``3 j + k`` for the ``k``-th constraint of leg ``j``, ``-1 - g`` for global ``g``), and its
    ``e_h``, ``e_u`` as floats in columns 1, 2; ``xe``, ``xh``, ``xu``, ``sg`` (n,): the legs'
    primary constraints, ``sums`` (3, 6): ``g_H``, ``g_U`` and ``rb`` (module docstring).
    With ``j1 = ALL`` these are computed over every leg (one pass over ``J``); otherwise only
    legs ``j1`` and ``j2`` (``-1``: none) changed their primary constraint since the last
    call (a pivot), and the sums are updated by their columns. ``ok`` is false when ``W`` is
    not a vertex (wrong count, or ``M`` singular).
    """
    n = J.shape[1]
    if j1 == ALL:
        for j in range(n):
            sg[j], xh[j], xu[j], xe[j] = _primary(j, p, lo, hi, fixed, wcnt, wl)
        for i in range(6):
            row = J[i]
            aH = 0.0
            aU = 0.0
            aE = 0.0
            for j in range(n):
                a = row[j]
                aH += xh[j] * a
                aU += xu[j] * a
                aE += xe[j] * a
            sums[0, i] = aH
            sums[1, i] = aU
            sums[2, i] = aE
    else:
        for q in range(2):
            j = j1 if q == 0 else j2
            if j < 0 or (q == 1 and j == j1):
                continue
            oh = xh[j]
            ou = xu[j]
            oe = xe[j]
            sg[j], xh[j], xu[j], xe[j] = _primary(j, p, lo, hi, fixed, wcnt, wl)
            dh = xh[j] - oh
            du = xu[j] - ou
            de = xe[j] - oe
            if dh != 0.0 or du != 0.0 or de != 0.0:
                for i in range(6):
                    a = J[i, j]
                    sums[0, i] += dh * a
                    sums[1, i] += du * a
                    sums[2, i] += de * a
    # the free legs and the legs with further constraints
    nF = 0
    nE = 0
    for j in range(n):
        c = wcnt[j]
        if c == 1 or fixed[j]:
            continue
        if c == 0:
            if nF >= 6 + MAXE - 2:
                return nF + 1, nE, False
            free[nF] = j
            nF += 1
            continue
        s1, h1, u1, _ = coef(wl[j, 0], p[j], lo[j], hi[j])
        for k in range(1, c):
            if nE >= MAXE:
                return nF, nE + 1, False
            s2, h2, u2, _ = coef(wl[j, k], p[j], lo[j], hi[j])
            erow[nE, 0] = 3 * j + k
            erow[nE, 1] = h2 - s2 * s1 * h1
            erow[nE, 2] = u2 - s2 * s1 * u1
            nE += 1
    for g in range(2):
        if gw[g]:
            if nE >= MAXE:
                return nF, nE + 1, False
            erow[nE, 0] = -1 - g
            erow[nE, 1] = -1.0 if g == 0 else 0.0
            erow[nE, 2] = -1.0 if g == 1 else 0.0
            nE += 1
    m = 6 + nE
    if nF + 2 != m:
        return nF, nE, False
    for r in range(m):
        for c in range(m):
            M[r, c] = 0.0
    for i in range(6):
        M[i, nF] = sums[0, i]
        M[i, nF + 1] = sums[1, i]
        for c in range(nF):
            M[i, c] = J[i, free[c]]
    for r in range(nE):
        M[6 + r, nF] = erow[r, 1]
        M[6 + r, nF + 1] = erow[r, 2]
    return nF, nE, _lu(M, LU, piv, m)


@njit
def _lu(M, LU, piv, m):
    """LU with partial pivoting of ``M[:m, :m]`` into ``LU``; false if (nearly) singular."""
    big = 0.0
    for r in range(m):
        for c in range(m):
            LU[r, c] = M[r, c]
            a = abs(M[r, c])
            if a > big:
                big = a
    if big == 0.0:
        return False
    for k in range(m):
        q = k
        a = abs(LU[k, k])
        for r in range(k + 1, m):
            if abs(LU[r, k]) > a:
                a = abs(LU[r, k])
                q = r
        if a <= _SINGULAR * big:
            return False
        piv[k] = q
        if q != k:
            for c in range(m):
                LU[k, c], LU[q, c] = LU[q, c], LU[k, c]
        inv = 1.0 / LU[k, k]
        for r in range(k + 1, m):
            f = LU[r, k] * inv
            LU[r, k] = f
            if f != 0.0:
                for c in range(k + 1, m):
                    LU[r, c] -= f * LU[k, c]
    return True


@njit
def _solve(LU, piv, m, v):
    """``M v' = v`` in place."""
    for k in range(m):
        q = piv[k]
        if q != k:
            v[k], v[q] = v[q], v[k]
    for r in range(m):
        acc = v[r]
        for c in range(r):
            acc -= LU[r, c] * v[c]
        v[r] = acc
    for r in range(m - 1, -1, -1):
        acc = v[r]
        for c in range(r + 1, m):
            acc -= LU[r, c] * v[c]
        v[r] = acc / LU[r, r]


@njit
def _solve_t(LU, piv, m, v):
    """``M^T v' = v`` in place."""
    for r in range(m):
        acc = v[r]
        for c in range(r):
            acc -= LU[c, r] * v[c]
        v[r] = acc / LU[r, r]
    for r in range(m - 1, -1, -1):
        acc = v[r]
        for c in range(r + 1, m):
            acc -= LU[c, r] * v[c]
        v[r] = acc
    for k in range(m - 1, -1, -1):
        q = piv[k]
        if q != k:
            v[k], v[q] = v[q], v[k]


@njit
def primal(J, b, p, lo, hi, wl, nF, nE, free, erow, LU, piv, xe, xh, xu, sg, sums, v, x, jd,
           kd, eg):
    """Solve for the point of ``W`` (``jd < -2``), or for the direction that keeps every other
    constraint of ``W`` active and opens constraint ``(jd, kd)`` at unit rate (``jd = -1 - g``:
    global ``g``). Writes the forces (or their rates) in ``x[:n]`` and returns ``(h, u)``.

    Fixed legs get their force ``xe`` in the point, and 0 in a direction. ``eg`` (2,): the
    right-hand sides of the global constraints ``-h <= eg[0]``, ``-u <= eg[1]`` (minus the
    fixed legs' peak force and mutation). A direction makes no pass over ``J``."""
    n = J.shape[1]
    direction = jd > -3
    m = 6 + nE
    # the leg whose primary constraint opens: e_1 = -1, so its force moves by -s_1
    open1 = direction and jd >= 0 and kd == 0
    for i in range(6):
        v[i] = 0.0 if direction else b[i] - sums[2, i]
    if open1:
        for i in range(6):
            v[i] += sg[jd] * J[i, jd]
    for r in range(nE):
        own = int(erow[r, 0])
        if own < 0:
            if direction:
                v[6 + r] = -1.0 if jd == own else 0.0
            else:
                v[6 + r] = eg[-1 - own]
            continue
        j = own // 3
        k = own - 3 * j
        s1, _, _, e1 = coef(wl[j, 0], p[j], lo[j], hi[j])
        s2, _, _, e2 = coef(wl[j, k], p[j], lo[j], hi[j])
        if direction:
            e1 = -1.0 if (j == jd and kd == 0) else 0.0
            e2 = -1.0 if (j == jd and kd == k) else 0.0
        v[6 + r] = e2 - s2 * s1 * e1
    _solve(LU, piv, m, v)
    h = v[nF]
    u = v[nF + 1]
    if direction:
        for j in range(n):
            x[j] = xh[j] * h + xu[j] * u
        if open1:
            x[jd] -= sg[jd]
    else:
        for j in range(n):
            x[j] = xe[j] + xh[j] * h + xu[j] * u
    for c in range(nF):
        x[free[c]] = v[c]
    return h, u


@njit
def dual(J, p, lo, hi, wcnt, wl, nF, nE, free, erow, LU, piv, xh, xu, sg, v, ct, ch, cu, jq,
         y, mu, mug, g):
    r"""Multipliers of ``W`` for the cost ``c~`` with ``c~_h = ch``, ``c~_u = cu`` and force
    components ``ct`` ((n,); with ``jq >= 0`` the single entry ``ct[0]`` at leg ``jq``, none
    when ``jq = n``; with ``jq = -2`` none at all): ``c~ = J^T y - sum_W mu_i n_i``. Writes
    ``y`` (6,), ``mu`` (3, n) per leg in the order of ``wl``, ``mug`` (2,) for the global
    constraints (0 where not in ``W``), and ``g = J^T y`` (n,).
    """
    n = J.shape[1]
    m = 6 + nE
    rh = ch
    ru = cu
    if jq == -1:
        for j in range(n):
            cj = ct[j]
            rh += xh[j] * cj
            ru += xu[j] * cj
    elif 0 <= jq < n:
        rh += xh[jq] * ct[0]
        ru += xu[jq] * ct[0]
    for c in range(nF):
        v[c] = _ct(ct, jq, free[c])
    v[nF] = rh
    v[nF + 1] = ru
    _solve_t(LU, piv, m, v)
    for i in range(6):
        y[i] = v[i]
    y0, y1, y2, y3, y4, y5 = v[0], v[1], v[2], v[3], v[4], v[5]
    J0, J1, J2, J3, J4, J5 = J[0], J[1], J[2], J[3], J[4], J[5]
    m0 = mu[0]
    if jq == -1:
        for j in range(n):
            gj = y0 * J0[j] + y1 * J1[j] + y2 * J2[j] + y3 * J3[j] + y4 * J4[j] + y5 * J5[j]
            g[j] = gj
            m0[j] = sg[j] * (gj - ct[j])
    else:
        for j in range(n):
            gj = y0 * J0[j] + y1 * J1[j] + y2 * J2[j] + y3 * J3[j] + y4 * J4[j] + y5 * J5[j]
            g[j] = gj
            m0[j] = sg[j] * gj
        if 0 <= jq < n:
            m0[jq] = sg[jq] * (g[jq] - ct[0])
    mug[0] = 0.0
    mug[1] = 0.0
    m1 = mu[1]
    m2 = mu[2]
    for j in range(n):
        m1[j] = 0.0
        m2[j] = 0.0
    for r in range(nE):
        own = int(erow[r, 0])
        if own < 0:
            mug[-1 - own] = -v[6 + r]
        else:
            j = own // 3
            mu[own - 3 * j, j] = -v[6 + r]
    # a leg with further constraints in W: its primary multiplier net of theirs
    for r in range(nE):
        own = int(erow[r, 0])
        if own < 0:
            continue
        j = own // 3
        if own - 3 * j != 1:
            continue  # the leg's second row: done with its first
        gj = g[j] - _ct(ct, jq, j)
        for k in range(1, wcnt[j]):
            sk, _, _, _ = coef(wl[j, k], p[j], lo[j], hi[j])
            gj -= mu[k, j] * sk
        m0[j] = sg[j] * gj


@njit
def _ct(ct, jq, j):
    if jq == -1:
        return ct[j]
    if jq == -2:
        return 0.0
    return ct[0] if j == jq else 0.0
