r"""The certificate of one sample: values recomputed from the forces, and a dual bound.

For any multipliers (``y`` free, ``mu >= 0``) and any feasible ``x``, weak duality gives
:math:`c^\top x \ge y^\top b - \sum_W \mu_i e_i + r^\top x` with the stationarity residual
:math:`r = c - A_E^\top y + \sum_W \mu_i n_i`. An optimum lies in the box
:math:`|\tau_j| \le V`, :math:`l_j \le \tau_j \le v_j`, :math:`0 \le h \le V`,
:math:`0 \le u \le \bar u` (:math:`\bar u = V / w`; 0 at a first sample; :math:`V + \max|p|`
when ``w = 0``), ``V`` the value of the returned forces, so charging ``r^T x`` at its least over
that box gives a lower bound on the optimum that holds whatever the residual: the bound is
exact arithmetic on the returned numbers, not a trust in the solver's termination.
"""

from __future__ import annotations

import numpy as np

from ._compiled import njit
from .kkt import coef

__all__ = ["certify"]


@njit
def certify(J, b, lo, hi, p, has_prev, rows, w, x, y, g, mu, mug, wcnt, wl, gw, fixed, eg, xe,
            xh, xu, sg, out):
    """Fill ``out[:4]`` with ``H, U, V`` of the forces ``x`` and the bound on ``V``, and
    ``out[4]`` with ``max |J x - b|`` (all scaled; ``out`` (5,)).

    ``J``: (6, n); ``g``: ``J^T y`` as :func:`.kkt.dual` wrote it with ``y``; ``mu``: (3, n);
    ``xe``, ``xh``, ``xu``, ``sg``: the primary constraints of the legs (:mod:`.kkt`), from
    which the first multiplier of each leg is charged; ``has_prev``: whether ``p`` holds
    previous forces; ``rows``: whether the LP has the mutation rows (not when ``w = 0``: ``u``
    costs nothing, and the rows never bind)."""
    n = J.shape[1]
    c_h = 1.0 / (1.0 + w)
    c_u = w / (1.0 + w)
    H = 0.0
    U = 0.0
    pmax = 0.0
    if has_prev:
        for j in range(n):
            H = max(H, abs(x[j]))
            U = max(U, abs(x[j] - p[j]))
            pmax = max(pmax, abs(p[j]))
    else:
        for j in range(n):
            H = max(H, abs(x[j]))
    V = H + w * U
    res = 0.0
    d = 0.0
    for i in range(6):
        row = J[i]
        acc = 0.0
        for j in range(n):
            acc += row[j] * x[j]
        res = max(res, abs(acc - b[i]))
        d += y[i] * b[i]
    # r_j = -a_j^T y + sum of the leg's positive multipliers times their signs; the charge
    # is the least of r_j tau_j over the box of an optimum (tau_j = x_j on a fixed leg)
    rh = c_h
    ru = c_u
    charge = 0.0
    m0 = mu[0]
    for j in range(n):
        pos = m0[j] > 0.0 and wcnt[j] == 1
        ms = m0[j] * sg[j] if pos else 0.0
        r = ms - g[j]
        rh -= ms * xh[j] if pos else 0.0
        ru -= ms * xu[j] if pos else 0.0
        d -= ms * xe[j] if pos else 0.0
        fx = fixed[j] != 0
        a = x[j] if fx else max(-V, lo[j])
        z = x[j] if fx else min(V, hi[j])
        rc = min(r * a, r * z)
        charge += 0.0 if wcnt[j] > 1 else rc
    for j in range(n):
        if wcnt[j] <= 1 or fixed[j]:
            continue
        r = -g[j]
        for k in range(wcnt[j]):
            m = mu[k, j]
            if m > 0.0:
                s, ch, cu, e = coef(wl[j, k], p[j], lo[j], hi[j])
                r += m * s
                rh += m * ch
                ru += m * cu
                d -= m * e
        charge += min(r * max(-V, lo[j]), r * min(V, hi[j]))
    if gw[0] and mug[0] > 0.0:
        rh -= mug[0]
        d -= mug[0] * eg[0]
    if gw[1] and mug[1] > 0.0:
        ru -= mug[1]
        d -= mug[1] * eg[1]
    if not rows:
        ubar = 0.0
    elif w > 0.0:
        ubar = V / w
    else:
        ubar = V + pmax
    charge += min(0.0, rh * V) + min(0.0, ru * ubar)
    out[0] = H
    out[1] = U
    out[2] = V
    out[3] = (d + charge) * (1.0 + w)
    out[4] = res
    if not np.isfinite(out[3]):
        out[3] = -np.inf
