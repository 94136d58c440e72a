"""The banded IPM's entry point: one solve, re-solved while an exact penalty is too weak, then
continued with the global scalar fixed when the caller's certificate asks for it."""

from __future__ import annotations

import dataclasses
import logging
import threading
import time
from collections.abc import Callable

from ...formulations.staged_lp import StagedLP
from ...ipm_options import IPMOptions
from ...result import Status
from ...settings import Settings
from . import compiled
from .continuation import continue_with_global_fixed
from .mehrotra import solve_once
from .solution import Certificate, StagedSolution

__all__ = ["solve_staged"]

log = logging.getLogger(__name__)


def solve_staged(
    slp: StagedLP,
    options: IPMOptions | None = None,
    *,
    certificate: Certificate | None = None,
    callback: Callable[[int, float, float, float], None] | None = None,
    stop: threading.Event | None = None,
) -> StagedSolution:
    r"""Solve a :class:`StagedLP` with a Mehrotra predictor-corrector interior-point method.

    Parameters
    ----------
    slp : StagedLP
    options : IPMOptions, optional
        Every knob of the solve (``docs/banded_ipm.md``); default
        ``Settings().ipm_options(T)``. Build them from a
        :class:`~allocator.settings.Settings` with ``settings.ipm_options(T)`` or, for one
        stage of a whole-trajectory solve, ``settings.stage_options(stage, T, ...)``; change
        a field with ``options.replace(...)``.
    certificate : Certificate, optional
        ``certificate(y, s, lam) -> float``: the iterate's gap as certified by the caller (a
        valid dual bound from ``lam`` against the objective of the forces of ``y``). Asked once
        the relative gap is below ``options.certify_below``; the solve stops once it is at most
        ``options.certificate_tol`` (with the IPM's own test as well unless
        ``options.certificate_alone``), and otherwise returns the iterate with the smallest
        certified gap, running at most ``options.certify_extra`` iterations past the first that
        meets the IPM's own test. See ``certificate_projected`` and ``fix_global`` of
        :class:`~allocator.ipm_options.IPMOptions` for the end game.
    callback : callable, optional
        Called as ``callback(it, gap, pres, dres)`` once per iteration with the relative gap
        and residuals of the iterate (progress reports; it must not raise).
    stop : threading.Event, optional
        Checked before every iteration; once set, the solve raises
        :class:`~allocator.errors.SolveCancelled` (within one iteration).

    If ``slp.form`` marks the global scalar as an exact-penalty slack (stage 2 with a soft
    cap, see :func:`~allocator.formulations.staged.build_penalty_trajectory`) and it does not
    vanish (``s > options.penalty_slack_tol`` relative to the cap), the penalty is raised by
    ``options.penalty_raise_factor`` and the LP re-solved, at most
    ``options.penalty_raises`` times.

    Returns
    -------
    StagedSolution
        Objectives in N (times ``slp.objective_scale``); ``iterations`` and ``solve_time``
        summed over the re-solves.
    """
    o = Settings().ipm_options(slp.n_samples) if options is None else options
    t0 = time.perf_counter()
    its = 0
    form = slp.form
    for _ in range(o.penalty_raises + 1):
        sol = solve_once(slp, o, certificate=certificate, callback=callback, stop=stop)
        its += sol.iterations
        if form is None or not form.exact_penalty or sol.status != Status.OPTIMAL or \
                form.cap is None:
            break
        cap = form.cap / slp.force_scale  # in the LP's scaled units, like its slack s
        if sol.s <= o.penalty_slack_tol * max(abs(cap), 1.0):
            break
        log.info("banded IPM: exact-penalty slack %.3g > 0; raising the penalty", sol.s)
        slp = dataclasses.replace(slp, c_glob=o.penalty_raise_factor * slp.c_glob)
    if o.fix_global and certificate is not None and slp.has_global and \
            sol.status == Status.OPTIMAL and sol.slack is not None:
        sol, more = continue_with_global_fixed(slp, o, sol, its, certificate, callback, stop)
        its += more
    if slp.legs is not None and o.kernels != "numpy" and compiled.AVAILABLE:
        compiled.mark_compiled()
    return dataclasses.replace(sol, iterations=its, solve_time=time.perf_counter() - t0)
