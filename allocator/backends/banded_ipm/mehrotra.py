r"""The interior-point iteration: one Mehrotra predictor-corrector solve of a :class:`StagedLP`.

Each iteration measures the iterate (residuals, gap, complementarity), keeps the best by merit
and, once the gap is small, the best by the caller's certificate (:class:`~.solution.
Certificate`), tests the stops, and takes one step along the direction of
:func:`~.directions.search_direction`. The end (:func:`_conclude`) picks the iterate to return
and its status, and builds the certified dual objective (:mod:`.endgame`).
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable

import numpy as np

from ...errors import NumericalError, SolveCancelled
from ...formulations.staged_lp import StagedLP
from ...ipm_options import IPMOptions
from ...result import Status
from . import endgame
from .directions import initial_point, search_direction, step_pair
from .elementwise import advance, residual_stats
from .operators import make_operator
from .solution import Certificate, IterateRecord, StagedSolution

__all__ = ["solve_once", "primal_infeasible"]

log = logging.getLogger(__name__)

_GAP_FLOOR = 1e-9  # denominator floor of the relative gap (objectives near zero)
_STALL_ITERATIONS = 5  # iterations without a better merit that end a solve ...
_STALL_MERIT = 1e-5  # ... once its best merit is below this
_MU_EXHAUSTED = 1e-18  # complementarity (relative to the objective) below which steps only
#                        amplify rounding
_PRIMAL_PROGRESS = 0.5  # a primal residual not halved in two iterations has stalled ...
_DELTA_WEAKEN = 0.01  # ... and the dual regularisation is weakened by this factor
_REFINE_PRIMAL = 1e-6  # directions are refined while the primal residual is above this
_UNBOUNDED_OBJECTIVE = 1e10  # a primal objective below -this x |e| with ...
_UNBOUNDED_PRIMAL = 1e-6  # ... a primal residual below this is unbounded
_FARKAS_SCALE = 1e6  # Farkas test: e^T lam below -this x |c| with ...
_FARKAS_TOL = 1e-9  # ... |A^T lam| below this x |e^T lam| proves primal infeasibility


def solve_once(slp: StagedLP, options: IPMOptions, *, certificate: Certificate | None = None,
               callback: Callable[[int, float, float, float], None] | None = None,
               stop: threading.Event | None = None, start=None) -> StagedSolution:
    """One interior-point solve of ``slp`` (see :func:`~allocator.backends.banded_ipm.
    solve_staged` for the options' meaning); ``start = (y, s, w, lam)`` replaces Mehrotra's
    starting point (a continuation)."""
    o = options
    t0 = time.perf_counter()
    tol, ptol, dual_tol, ctol = o.tol, o.primal_tolerance, o.dual_tol, o.stop_certified_at
    refine, refine_gap = o.refinement(slp.n_samples * slp.n_rows)
    delta = o.delta
    op = make_operator(slp, o)
    e = np.ascontiguousarray(slp.e, dtype=float)
    c = np.ascontiguousarray(slp.c, dtype=float)
    cg = float(slp.c_glob) if slp.has_global else 0.0
    e_norm = 1.0 + float(np.max(np.abs(e)))
    c_norm = 1.0 + max(float(np.max(np.abs(c))), abs(cg))
    floors = (o.refine_floor * e_norm, o.refine_floor * c_norm)  # refinement's residual floors
    status, it = Status.MAX_ITER, 0
    best: IterateRecord | None = None  # the iterate with the smallest merit
    cbest: IterateRecord | None = None  # the iterate with the smallest certified gap
    converged_for = 0  # iterations for which the IPM's own test has held
    stall = 0
    pres_hist: list[float] = []
    try:
        y, s, w, lam = initial_point(op, e, c, cg) if start is None else start
        for it in range(o.max_iter + 1):
            rp, pmax, el, wl = residual_stats(op.apply(y, s), w, e, lam)
            ry, rs = op.apply_t(lam)
            ry, rs = ry + c, rs + cg
            pobj = float(np.sum(c * y)) + cg * s
            dobj = -el
            mu = wl / w.size
            pres = pmax / e_norm
            dres = max(float(np.max(np.abs(ry))), abs(rs)) / c_norm
            gap = abs(pobj - dobj) / max(abs(pobj), abs(dobj), _GAP_FLOOR)
            log.debug("it %3d  p %.10e  d %.10e  gap %.2e  pres %.2e  dres %.2e  mu %.2e",
                      it, pobj, dobj, gap, pres, dres, mu)
            if callback is not None:
                callback(it, gap, pres, dres)
            if stop is not None and stop.is_set():
                raise SolveCancelled(f"banded IPM stopped at iteration {it} on request")
            merit = max(gap, pres / ptol * tol, dres / dual_tol * tol)
            record = IterateRecord(merit, y, s, w, lam, gap, pres, dres, it)
            if best is None or merit < best.merit:
                best, stall = record, 0
            else:
                stall += 1
            converged = record.converged(tol, ptol, dual_tol)
            if certificate is not None and gap <= o.certify_below:
                cgap, lam_c = _certify(op, certificate, record, o, c, cg)
                if cbest is None or cgap < cbest.cgap:
                    cbest = IterateRecord(merit, y, s, w, lam_c, gap, pres, dres, it, cgap)
                if o.certificate_patience is not None and \
                        it - cbest.it >= o.certificate_patience:
                    best = cbest  # the certificate stopped improving: keep its best
                    break
                if cgap <= ctol and (o.certificate_alone or converged):
                    status, best = Status.OPTIMAL, cbest
                    break
                if converged:
                    converged_for += 1
                    if converged_for > o.certify_extra:
                        status = Status.OPTIMAL  # the IPM's own test holds; gap reported
                        break
            elif certificate is None and converged:
                status = Status.OPTIMAL
                break
            if primal_infeasible(op, lam, e, c_norm):
                status = Status.INFEASIBLE
                break
            if pobj < -_UNBOUNDED_OBJECTIVE * e_norm and pres < _UNBOUNDED_PRIMAL:
                status = Status.UNBOUNDED
                break
            if it == o.max_iter or (stall >= _STALL_ITERATIONS and best.merit < _STALL_MERIT):
                break
            if mu < _MU_EXHAUSTED * max(1.0, abs(pobj)):
                break
            # the regularisation leaves a primal error ~ delta |dl| per step: when the primal
            # residual stops falling above the tolerance, weaken it
            pres_hist.append(pres)
            if len(pres_hist) > 2 and pres > ptol and pres > _PRIMAL_PROGRESS * pres_hist[-3]:
                delta *= _DELTA_WEAKEN
            D = lam / (w + delta * lam)
            fac = op.factor(D, reg=o.factor_reg)
            nref = refine if gap < refine_gap or pres > _REFINE_PRIMAL else 0
            d, sigma = search_direction(op, D, fac, w, lam, rp, ry, rs, mu, o.correctors, nref,
                                        delta, floors)
            ap, ad = step_pair(w, lam, d, o.step_fraction)
            log.debug("    sigma %.2e  ap %.3f  ad %.3f", sigma, ap, ad)
            y, s = y + ap * d[0], s + ap * d[1]
            w, lam = advance(w, d[2], ap), advance(lam, d[3], ad)
            if w is None or lam is None or not (np.isfinite(y).all() and np.isfinite(s)):
                raise NumericalError("ipm", "non-finite iterate")
    except NumericalError as err:
        log.info("banded IPM: %s at iteration %d", err, it)
        status = Status.NUMERICAL_ERROR
    if status in (Status.INFEASIBLE, Status.UNBOUNDED) or best is None:
        return _finish(slp, t0, status, it, None, -np.inf, False)
    return _conclude(slp, op, o, t0, status, it, best, cbest, certificate, e, c, cg)


def _certify(op, certificate: Certificate, rec: IterateRecord, o: IPMOptions, c, cg):
    """The certified gap of an iterate and the multipliers that give it: its own, or (with
    ``certificate_projected``, once its gap is below ``tol``) their projection if better."""
    cgap = certificate(rec.y, rec.s, rec.lam)
    lam_c = rec.lam
    if o.certificate_projected and rec.gap <= o.tol and cgap > o.stop_certified_at:
        lam_p = endgame.projected(op, rec.lam, c, cg)
        pgap = np.inf if lam_p is None else certificate(rec.y, rec.s, lam_p)
        log.debug("    certified gap %.2e, projected %.2e", cgap, pgap)
        if pgap < cgap:  # the bound clips negative entries: store them clipped
            cgap, lam_c = pgap, np.maximum(lam_p, 0.0)
    log.debug("    certified gap %.2e", cgap)
    return cgap, lam_c


def _conclude(slp, op, o: IPMOptions, t0, status, it, best: IterateRecord,
              cbest: IterateRecord | None, certificate, e, c, cg) -> StagedSolution:
    """The iterate to return, its status and its dual objective."""
    tol, ptol, ctol = o.tol, o.primal_tolerance, o.stop_certified_at
    if o.certificate_projected and cbest is not None and cbest.cgap > ctol:
        endgame.purify_best(op, cbest, certificate, ctol, c, cg, o.purify_ratios)
    if cbest is not None and (cbest.cgap <= ctol or o.certificate_alone
                              or cbest.converged(tol, ptol, o.dual_tol)):
        # certified by the caller (though the IPM's own test may fail); the best certified
        # iterate when the certificate covers everything the caller needs; else the best
        # certified of the iterates that pass the IPM's own test
        best = cbest
    if status != Status.OPTIMAL and best.converged(tol, ptol, o.dual_tol):
        status = Status.OPTIMAL
    dual = endgame.certified_dual(op, best.lam, best.w, e, c, cg) if o.certify else -np.inf
    certified = bool(np.isfinite(dual))
    if certified and status != Status.OPTIMAL:
        pobj = float(np.sum(c * best.y)) + cg * best.s
        cgap = (pobj - dual) / max(abs(pobj), abs(dual), _GAP_FLOOR)
        if best.pres <= ptol and 0 <= cgap <= tol:
            status = Status.OPTIMAL
    if not certified:
        dual = -float(np.sum(e * best.lam))
        if o.certify:
            log.info("banded IPM: dual projection failed; dual objective is the raw LP dual")
    return _finish(slp, t0, status, it, best, dual, certified, c, cg)


def _finish(slp, t0, status, it, best: IterateRecord | None, dual, certified, c=None,
            cg=0.0) -> StagedSolution:
    sc = slp.objective_scale
    elapsed = time.perf_counter() - t0
    if best is None:
        y = np.full((slp.n_samples, slp.n_vars), np.nan)
        return StagedSolution(y, np.nan, np.nan, -np.inf, it, status, elapsed)
    pobj = float(np.sum(c * best.y)) + cg * best.s
    log.info("banded IPM: %s in %d iterations, %.3f s, objective %.10g, dual %.10g",
             status.value, it, elapsed, pobj * sc, dual * sc)
    return StagedSolution(y=best.y, s=float(best.s), objective=pobj * sc,
                          dual_objective=dual * sc, iterations=it, status=status,
                          solve_time=elapsed, primal_residual=best.pres,
                          dual_residual=best.dres, gap=best.gap, certified=certified,
                          lam=best.lam, slack=best.w)


def primal_infeasible(op, lam: np.ndarray, e: np.ndarray, c_norm: float) -> bool:
    """Farkas test: ``lam >= 0`` with ``A^T lam ~ 0`` and ``e^T lam < 0`` (scaled)."""
    et_l = float(np.sum(e * lam))
    if et_l >= -_FARKAS_SCALE * c_norm:
        return False
    aty, ats = op.apply_t(lam)
    return max(float(np.max(np.abs(aty))), abs(ats)) / -et_l < _FARKAS_TOL
