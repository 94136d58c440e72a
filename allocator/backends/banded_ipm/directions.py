"""Newton directions of the interior-point method: Mehrotra's predictor-corrector, Gondzio's
centrality correctors, iterative refinement against the unreduced KKT system, and the start.

Every direction is one solve with the factor of the normal matrix ``A^T D A``
(``D = Lam (W + delta Lam)^-1``); :func:`kkt_refine` corrects it against the equations
without ``D``, which keeps the dual residual near rounding however long the trajectory.
"""

from __future__ import annotations

import logging

import numpy as np

from .elementwise import (
    affine_mu,
    combined_target,
    corrector_target,
    direction_duals,
    direction_rhs,
    step_lengths,
)
from .factor import normal_solve

__all__ = ["initial_point", "newton_direction", "step_pair", "kkt_refine", "search_direction"]

log = logging.getLogger(__name__)

_START_SHIFT = 1.5  # Mehrotra's start: negative slacks and multipliers shifted 1.5x past zero
_START_FLOOR = 1e-2  # ... and floored at this (relative to the right-hand side for slacks)
_REFINE_SHARE = 0.01  # refinement ends once the equations hold to 1 % of the residuals
_FULL_STEP = 0.99  # no corrector once both step lengths reach this
_CORRECTOR_REACH = (1.5, 0.1)  # a corrector aims at the step length 1.5 a + 0.1 (Gondzio)
_CORRECTOR_GAIN = 0.1  # ... and is kept if it gains at least 10 % of that increase


def initial_point(op, e: np.ndarray, c: np.ndarray, cg: float):
    """Mehrotra's starting point from least-squares estimates (normal matrix with D = 1)."""
    ones = np.ones_like(e)
    fac = op.factor(ones)
    ry, rs = op.apply_t(e)
    y, s = normal_solve(op, ones, fac, ry, rs)
    w = e - op.apply(y, s)
    vy, vs = normal_solve(op, ones, fac, -c, -cg)
    lam = -op.apply(vy, vs)
    w = w + max(-_START_SHIFT * float(w.min()), 0.0)
    lam = lam + max(-_START_SHIFT * float(lam.min()), 0.0)
    wl = float(np.sum(w * lam))
    w = w + 0.5 * wl / max(float(lam.sum()), 1e-300)
    lam = lam + 0.5 * wl / max(float(w.sum()), 1e-300)
    floor = _START_FLOOR * max(1.0, float(np.max(np.abs(e))))
    return y, s, np.maximum(w, floor), np.maximum(lam, _START_FLOOR)


def newton_direction(op, D, fac, w, lam, rp, ry, rs, rc):
    """Newton direction for residuals ``rp``, ``(ry, rs)`` and complementarity ``rc``.

    Solves ``A dz + dw - delta dl = -rp``, ``A^T dl = -(ry, rs)``, ``W dl + Lam dw = -rc`` with ``D
    = Lam (W + delta Lam)^{-1}`` (dual regularisation ``delta``, see
    :class:`~allocator.ipm_options.IPMOptions`): the dual and complementarity equations hold exactly
    (up to the linear algebra), the primal one up to ``delta dl``, which the next iteration's exact
    residual corrects. The regularisation bounds ``D`` by ``1 / delta`` and with it the rounding
    floor ``eps max(D) |dz|`` of the normal equations.
    """
    q = direction_rhs(D, rc, lam, rp)
    qy, qs = op.apply_t(q)
    dy, ds = fac.solve(-ry + qy, -rs + qs)
    dl, dw = direction_duals(D, op.apply(dy, ds), q, rc, w, lam)
    return dy, ds, dw, dl


def step_pair(w, lam, d, eta: float = 1.0) -> tuple[float, float]:
    ap, ad = step_lengths(w, d[2], lam, d[3])
    return min(1.0, eta * ap), min(1.0, eta * ad)


def kkt_refine(op, D, fac, w, lam, rp, ry, rs, rc, delta, d, steps: int, floors=(0.0, 0.0)):
    r"""Up to ``steps`` iterative refinements of the direction ``d`` against the unreduced system.

    The residuals of :math:`A\,dz + dw - \delta\,dl = -r_p`, :math:`A^\top dl = -r_d` and
    :math:`W dl + \Lambda dw = -r_c` are computed without the scaling ``D`` and corrected by one
    more solve through the normal equations each (:func:`newton_direction`). Refining the normal
    equations instead (residual :math:`A^\top D A\,dz - r`) multiplies the rounding of
    :math:`A\,dz` by ``D`` (up to ``1 / delta``); here the dual equation, which the next
    iterate's dual residual inherits, is refined in its own units.

    Refinement stops once the primal and dual equations hold to 1 % of the iterate's own
    residuals ``rp``, ``(ry, rs)`` or to the absolute ``floors = (primal, dual)``, whichever is
    larger: a full step then shrinks both residuals a hundredfold.
    """
    p_ok = max(_REFINE_SHARE * float(np.max(np.abs(rp), initial=0.0)), floors[0])
    d_ok = max(_REFINE_SHARE * max(float(np.max(np.abs(ry), initial=0.0)), abs(rs)), floors[1])
    for k in range(steps):
        dy, ds, dw, dl = d
        e1 = -rp - (op.apply(dy, ds) + dw - delta * dl)
        ty, ts = op.apply_t(dl)
        e2y, e2s = -ry - ty, -rs - ts
        if float(np.max(np.abs(e1))) <= p_ok and max(float(np.max(np.abs(e2y))), abs(e2s)) <= d_ok:
            log.debug("    refined %d", k)
            break
        e3 = -rc - (w * dl + lam * dw)
        c = newton_direction(op, D, fac, w, lam, -e1, -e2y, -e2s, -e3)
        d = (dy + c[0], ds + c[1], dw + c[2], dl + c[3])
    return d


def search_direction(op, D, fac, w, lam, rp, ry, rs, mu, n_correctors, refine, delta, floors):
    """Mehrotra predictor-corrector plus Gondzio centrality correctors.

    The directions are computed without refinement; the final one is refined ``refine``
    times against its combined complementarity target (:func:`kkt_refine`; ``delta`` is the
    dual regularisation in ``D``).
    """
    aff = newton_direction(op, D, fac, w, lam, rp, ry, rs, w * lam)
    ap, ad = step_pair(w, lam, aff)
    mu_aff = affine_mu(w, aff[2], lam, aff[3], ap, ad) / w.size
    sigma = min((mu_aff / mu) ** 3, 1.0) if mu > 0 else 0.0
    rc = combined_target(w, lam, aff[2], aff[3], sigma * mu)
    d = newton_direction(op, D, fac, w, lam, rp, ry, rs, rc)
    ap, ad = step_pair(w, lam, d)
    target = sigma * mu
    for _ in range(n_correctors):
        a_min = min(ap, ad)
        if a_min >= _FULL_STEP:
            break
        at = min(1.0, _CORRECTOR_REACH[0] * a_min + _CORRECTOR_REACH[1])
        nrc = corrector_target(w, d[2], lam, d[3], at, target, rc)
        nd = newton_direction(op, D, fac, w, lam, rp, ry, rs, nrc)
        nap, nad = step_pair(w, lam, nd)
        if min(nap, nad) < a_min + _CORRECTOR_GAIN * (at - a_min):
            break
        d, rc, ap, ad = nd, nrc, nap, nad
    if refine:
        d = kkt_refine(op, D, fac, w, lam, rp, ry, rs, rc, delta, d, refine, floors)
    return d, sigma
