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
def certify(Jt, b, lo, hi, p, has_prev, rows, w, x, y, mu, mug, wcnt, wl, gw, fixed, eg, out):
    """Fill ``out[:4]`` with ``H, U, V`` of the forces ``x`` and the bound on ``V``, and
    ``out[4]`` with ``max |J x - b|`` (all scaled; ``out`` (11,), ``out[5:]`` scratch).

    ``Jt``: (n, 6), ``J`` transposed; ``has_prev``: whether ``p`` holds previous forces;
    ``rows``: whether the LP has the mutation rows (not when ``w = 0``: ``u`` costs nothing,
    and the rows never bind)."""
    n = Jt.shape[0]
    c_h = 1.0 / (1.0 + w)
    c_u = w / (1.0 + w)
    H = 0.0
    U = 0.0
    pmax = 0.0
    for j in range(n):
        H = max(H, abs(x[j]))
        if has_prev:
            U = max(U, abs(x[j] - p[j]))
            pmax = max(pmax, abs(p[j]))
    V = H + w * U
    r6 = out[5:11]
    for i in range(6):
        r6[i] = -b[i]
    for j in range(n):
        xj = x[j]
        for i in range(6):
            r6[i] += Jt[j, i] * xj
    res = 0.0
    d = 0.0
    for i in range(6):
        res = max(res, abs(r6[i]))
        d += y[i] * b[i]
    rh = c_h
    ru = c_u
    charge = 0.0
    for j in range(n):
        g = 0.0
        for i in range(6):
            g += Jt[j, i] * y[i]
        r = -g
        if not fixed[j]:
            for k in range(wcnt[j]):
                m = mu[j, k]
                if m > 0.0:
                    s, ch, cu, e = coef(wl[j, k], p[j], lo[j], hi[j])
                    r += m * s
                    rh += m * ch
                    ru += m * cu
                    d -= m * e
            a = max(-V, lo[j])
            z = min(V, hi[j])
        else:
            a = x[j]
            z = x[j]
        charge += min(r * a, r * z)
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
