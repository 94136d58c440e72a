r"""The certificate end game: multipliers made dual feasible, so that a valid bound follows.

An interior-point iterate's multipliers leave a dual residual :math:`A^\top\lambda + c`, and
at a centred iterate their complementarity on inactive rows is most of the gap. These
functions project them onto :math:`A^\top\lambda + c = 0` (weights :math:`\lambda`, one
factorisation), purify them (keep only the rows they call active, then project), and build a
dual objective that is a valid lower bound when the projection lands in the dual cone.
"""

from __future__ import annotations

import logging

import numpy as np

from ...errors import NumericalError
from .factor import normal_solve
from .solution import Certificate, IterateRecord

__all__ = ["projected", "purified", "purify_best", "certified_dual"]

log = logging.getLogger(__name__)

_PROJECTION_REG = 1e-14  # relative regularisation of the projection's factor (rounding only)
_PURIFY_ROUNDS = 3  # projections after which rows that turn negative are simply clipped
_DUAL_FEASIBLE = 1e-12  # relative dual residual that counts as exact dual feasibility


def projected(op, lam: np.ndarray, c: np.ndarray, cg: float) -> np.ndarray | None:
    r"""``lam`` projected onto :math:`A^\top\lambda + c = 0` with weights :math:`\lambda`:
    :math:`\lambda - \Lambda A (A^\top \Lambda A)^{-1} (A^\top\lambda + c)` (``None`` if the
    factorisation fails). Entries may turn slightly negative; a caller's weak-duality bound
    clips or charges them."""
    ry, rs = op.apply_t(lam)
    try:
        fac = op.factor(lam, reg=_PROJECTION_REG)
        vy, vs = normal_solve(op, lam, fac, ry + c, rs + cg, refine=2)
    except NumericalError:
        return None
    out = lam - lam * op.apply(vy, vs)
    return out if np.isfinite(out).all() else None


def purified(op, lam: np.ndarray, w: np.ndarray, c: np.ndarray, cg: float,
              ratio: float, rounds: int = _PURIFY_ROUNDS) -> np.ndarray | None:
    r"""``lam`` kept only on the rows it calls active (:math:`\lambda_i > r\,w_i`, ``r =
    ratio``) and projected there onto :math:`A^\top\lambda + c = 0` (weights
    :math:`\lambda`, so the rows set to zero stay zero); rows whose multiplier turns
    negative are dropped too and the projection repeated, at most ``rounds`` times. Returns
    the last projection clipped at zero (``None`` if a factorisation fails).

    At a well-centred iterate every product :math:`w_i\lambda_i` is about ``mu``, so the
    complementarity that a weak-duality bound pays is ``mu`` times the number of rows; on
    the active rows alone it is a fraction of that. The arithmetic is the projection's, and
    the bound the caller builds from the result is valid whatever it holds.
    """
    cur = np.where(lam > ratio * w, lam, 0.0)
    out = None
    for _ in range(rounds):
        out = projected(op, cur, c, cg)
        if out is None:
            return None
        neg = out < 0
        if not neg.any():
            return out
        cur = np.where(neg, 0.0, out)
    return np.maximum(out, 0.0)


def purify_best(op, best: IterateRecord, certificate: Certificate, certificate_tol: float,
                c: np.ndarray, cg: float, ratios: tuple[float, ...]) -> None:
    """Certify the purified multipliers of the best-certified iterate ``best`` at each of
    ``ratios`` in turn (see :func:`purified`), until one meets ``certificate_tol``; the best
    certificate and its multipliers replace ``best.cgap`` and ``best.lam``."""
    for ratio in ratios:
        if best.cgap <= certificate_tol:
            break
        lam_q = purified(op, best.lam, best.w, c, cg, ratio)
        qgap = np.inf if lam_q is None else certificate(best.y, best.s, lam_q)
        log.info("banded IPM: multipliers purified at %.0e: certified gap %.2e -> %.2e",
                 ratio, best.cgap, qgap)
        if qgap < best.cgap:
            best.cgap, best.lam = qgap, lam_q


def certified_dual(
    op, lam: np.ndarray, w: np.ndarray, e: np.ndarray, c: np.ndarray, cg: float
) -> float:
    r"""A dual objective that is a valid lower bound, or ``-inf``.

    The multiplier is restricted to the rows guessed active (:math:`\lambda_i > w_i`), the
    others set to zero, and projected onto :math:`A^\top\lambda + c = 0` with weights
    :math:`\lambda`: :math:`\lambda' = \lambda - \Lambda A (A^\top \Lambda A)^{-1}
    (A^\top\lambda + c)` (twice, to remove rounding). If :math:`\lambda' \ge 0` it is dual
    feasible (to rounding) and :math:`-e^\top\lambda'` bounds the optimum from below.
    """
    lam = np.where(lam > w, lam, 0.0)
    for _ in range(2):
        lam = projected(op, lam, c, cg)
        if lam is None or lam.min() < 0:
            return -np.inf
    # the projection is only a bound if it did reach dual feasibility (to rounding)
    ry, rs = op.apply_t(lam)
    res = max(float(np.max(np.abs(ry + c))), abs(rs + cg))
    if not res <= _DUAL_FEASIBLE * (1.0 + max(float(np.max(np.abs(c))), abs(cg))):
        return -np.inf
    return -float(np.sum(e * lam))
