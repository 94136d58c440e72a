r"""The continuation with the global scalar fixed (``IPMOptions.fix_global``).

Stage 2's weighted form :math:`M S + \mathrm{mean}\,V` measures its IPM's tolerances relative
to :math:`M S`, so the gap left in mean ``V`` is ``M`` times what they say. With ``S`` fixed
at its value the LP that remains (rows :math:`G y_t + F y_{t-1} + w = e - g s`, objective
:math:`c^\top y`) measures its gap in mean ``V`` itself, and the final iterate is feasible and
well centred for it, so the IPM goes on from there without a new start.
"""

from __future__ import annotations

import dataclasses
import logging
from dataclasses import dataclass

import numpy as np

from ...errors import NumericalError
from ...formulations.staged_lp import StagedLP
from ...ipm_options import IPMOptions
from ...result import Status
from .mehrotra import solve_once
from .solution import Certificate, StagedSolution

__all__ = ["continue_with_global_fixed"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class _FixedGlobalCertificate:
    """The caller's certificate of the original LP, with its global scalar held at ``s``."""

    certificate: Certificate
    s: float

    def __call__(self, y: np.ndarray, s: float, lam: np.ndarray) -> float:
        return self.certificate(y, self.s, lam)


def continue_with_global_fixed(slp: StagedLP, options: IPMOptions, sol: StagedSolution,
                               its: int, certificate: Certificate,
                               callback=None, stop=None) -> tuple[StagedSolution, int]:
    """``sol`` continued with the global scalar fixed at ``sol.s``: the better-certified of
    the two solutions, and the iterations the continuation added (``its``: iterations so far,
    for the callback's count)."""
    ctol = options.stop_certified_at
    s_fix = float(sol.s)
    before = certificate(sol.y, s_fix, sol.lam)
    if before <= ctol:
        return sol, 0
    fixed = dataclasses.replace(slp, g=np.zeros_like(slp.g), e=slp.e - slp.g * s_fix,
                                c_glob=None)
    opts = options.replace(max_iter=options.fixed_global_iter, certify=False,
                           certificate_alone=True,
                           certificate_patience=options.fixed_global_patience)
    inner = None if callback is None else (lambda it, *a: callback(its + it, *a))
    # multipliers the projection set to zero restart centred, at mu / w
    w0 = sol.slack
    mu = float(np.sum(w0 * sol.lam)) / w0.size
    lam0 = np.where(sol.lam > 0, sol.lam, mu / w0)
    try:
        cont = solve_once(fixed, opts, certificate=_FixedGlobalCertificate(certificate, s_fix),
                          callback=inner, stop=stop, start=(sol.y, 0.0, w0, lam0))
    except NumericalError as err:  # pragma: no cover - solve_once reports these as a status
        log.info("banded IPM: continuation with the global scalar fixed failed: %s", err)
        return sol, 0
    if cont.status not in (Status.OPTIMAL, Status.MAX_ITER) or cont.lam is None:
        return sol, cont.iterations
    after = certificate(cont.y, s_fix, cont.lam)
    log.info("banded IPM: global scalar fixed at %.10g: certified gap %.2e -> %.2e in %d "
             "iterations", s_fix * slp.objective_scale, before, after, cont.iterations)
    if not after < before:
        return sol, cont.iterations
    c = np.asarray(slp.c, dtype=float)
    pobj = (float(np.sum(c * cont.y)) + float(slp.c_glob) * s_fix) * slp.objective_scale
    dual = -float(np.sum(np.asarray(slp.e) * cont.lam)) * slp.objective_scale
    return dataclasses.replace(cont, s=s_fix, objective=pobj, dual_objective=dual,
                               status=Status.OPTIMAL, certified=False), cont.iterations
