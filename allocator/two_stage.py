"""The whole-trajectory solve in two stages, and its certificate.

Stage 1 minimises ``V = max_t V_t`` (or ``H`` for the constrained form) and is certified by a
valid dual bound. Stage 2 breaks the ties of stage 1: it minimises ``sum_t V_t`` while holding
``V <= V1 (1 + stage2_tolerance)``, as the exact penalty ``min M S + mean_t V_t``.

* With the banded IPM, stage 2 in its weighted form (which does not need ``V1``) runs in a
  second thread while stage 1 runs, when memory allows (:mod:`allocator.resources`).
* Stage 1 is retried with the dual regularisations of ``settings.ipm_retry_deltas`` until it
  is certified at ``settings.gap_tol``.
* Stage 2 is re-solved with a larger weight while its ``S`` exceeds the cap (unless its forces
  are still certified for stage 1 at ``gap_tol``), and to a tighter primal tolerance when its
  ``S`` held the cap but its forces exceed it (the mutation rows' residual times ``w``).

See ``docs/methods.md`` for the formulation and the certificates.
"""

from __future__ import annotations

import logging
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from contextlib import ExitStack
from dataclasses import dataclass

import numpy as np

from . import stage as _stage
from .errors import InfeasibleError, InvalidProblemError, NotOptimalError
from .problem import AllocationProblem
from .progress import StageProgress
from .resources import blas_controller, parallel_fits
from .result import Allocation, Certificate, StageReport, Status, TrajectoryReport
from .settings import Settings
from .stage import TRAJECTORY_SOLVERS, StageResult, TrajectoryObjective
from .verification import verify

__all__ = ["solve_trajectory"]

_log = logging.getLogger(__name__)


def solve_trajectory(problem: AllocationProblem, objective: TrajectoryObjective,
                     solver: str = "ipm", settings: Settings | None = None,
                     progress: bool | None = None) -> Allocation:
    """Certified whole-trajectory optimum of ``objective``, ties broken by stage 2.

    Parameters
    ----------
    problem : AllocationProblem
    objective : TrajectoryObjective
    solver : {"ipm", "clarabel", "highs", "linprog"}
    settings : Settings, optional
    progress : bool, optional
        The IPM's iterations and gaps on stderr: ``None`` (default) bars on a usable
        terminal (:func:`allocator.progress.usable_terminal`) and log lines of
        ``allocator.progress`` otherwise, ``True`` bars, ``False`` nothing.

    Returns
    -------
    Allocation
        With ``trajectory`` the :class:`~allocator.result.TrajectoryReport` of both stages.

    Raises
    ------
    InfeasibleError
        No forces satisfy the bounds (and the mutation bound) along the trajectory.
    NotOptimalError
        Stage 1 is not certified at ``settings.gap_tol``, or stage 2 broke the stage-1 cap.
    """
    settings = Settings() if settings is None else settings
    if solver not in TRAJECTORY_SOLVERS:
        raise InvalidProblemError("solver", f"unknown trajectory solver {solver!r}; one of "
                                  f"{TRAJECTORY_SOLVERS}")
    bars = StageProgress.for_run(progress, problem.n_samples, settings.progress_interval) \
        if solver == "ipm" else None
    completed = False
    try:
        out = _two_stages(problem, objective, solver, settings, bars)
        completed = True
        return out
    finally:
        if bars is not None:
            bars.close(completed)


@dataclass(frozen=True)
class _StageOne:
    """Stage 1 as kept after its retries."""

    result: StageResult
    value: float  # V1 (or H1) of its forces [N]
    bound: float  # valid lower bound on V [N]
    delta: float | None  # IPM regularisation of the attempt kept
    solve_time: float  # summed over attempts [s]
    build_time: float


def _callback(bars: StageProgress | None, stage: int):
    return None if bars is None else bars.callback(stage)


def _two_stages(problem, objective: TrajectoryObjective, solver: str, settings: Settings,
                bars: StageProgress | None) -> Allocation:
    t_start = time.perf_counter()
    pending = first = None
    T = problem.n_samples
    with ExitStack() as stack:
        if solver == "ipm" and settings.parallel_stages and parallel_fits(problem, settings):
            if settings.single_blas_thread_in_parallel:
                # two stage threads share the cores: one BLAS thread each
                stack.enter_context(blas_controller().limit(limits=1, user_api="blas"))
            # the weighted stage 2 does not depend on the stage-1 value: solve it meanwhile
            pool = ThreadPoolExecutor(1, thread_name_prefix="mcpm-stage2")
            stop = threading.Event()
            pending = pool.submit(_stage.solve_stage, problem, objective, 2, solver, settings,
                                  callback=_callback(bars, 2), stop=stop)
            stack.callback(pool.shutdown, wait=True, cancel_futures=True)
            # runs first on the way out: if stage 1 raises (an error, or Ctrl-C), stage 2 ends
            # at its next iteration instead of running to the end
            stack.callback(stop.set)
        one = _stage_one(problem, objective, solver, settings, bars)
        if pending is not None:
            try:
                first = pending.result()
            except NotOptimalError as err:  # retried below in sequence, with stage 1's delta
                _log.info("stage 2 (in parallel) failed: %s; retrying", err)
    V1 = one.value
    cap = V1 * (1.0 + settings.stage2_tolerance)
    M = settings.stage2_weight(T)
    penalties = [M, *(f * M for f in settings.stage2_penalty_retries)]
    tries: list[tuple[float, int]] = []  # (penalty, iterations) of every stage-2 solve
    tight = None  # stage 2's primal tolerance: by the number of samples, until found too loose
    serial_build = 0.0  # build time of the stage-2 solves made after stage 1 (not overlapped)
    k = 0
    while True:
        penalty = penalties[k]
        if first is not None and not tries:
            res = first
        else:
            res = _stage.solve_stage(problem, objective, 2, solver, settings, cap=cap,
                                     penalty=penalty, delta=one.delta, tight_primal=tight,
                                     callback=_callback(bars, 2))
            serial_build += res.build_time
        if res.forces is None:
            raise NotOptimalError(solver, "stage 2 reported infeasible although stage 1's "
                                  "forces satisfy it", res.status)
        tries.append((penalty, res.iterations))
        V_t = objective.values(res.forces)
        V2 = float(V_t.max())
        if V2 <= cap:
            break
        S2 = res.global_value
        if S2 is not None and S2 <= cap:
            # the LP held S within the cap: the forces exceed it by the primal residual of its
            # rows (times w for the mutation rows), which a larger penalty does not shrink but
            # a tighter primal tolerance does
            excess = (V2 - cap) / cap
            if excess > settings.gap_tol and objective.kind == "penalty" and \
                    solver == "ipm" and not res.tight_primal:
                _log.info("stage 2 held S within the stage-1 cap but its forces exceed it by "
                          "%.2e relative (primal residual): re-solving it to a primal "
                          "tolerance / w", excess)
                tight = True
                continue
            _log.info("stage 2 held S within the stage-1 cap; its forces exceed it by %.2e "
                      "relative (primal residual)", excess)
            break
        if V2 <= cap * (1 + settings.gap_tol) and \
                (V2 - one.bound) / max(abs(V2), 1.0) <= settings.gap_tol:
            # still certified for stage 1 at gap_tol: a larger M cannot do better than that
            # and costs a whole solve (an IPM that stalled short of its tolerance, at a large
            # T, ends a little above the cap whatever M is)
            _log.info("stage 2 let V rise above the stage-1 cap by %.2e relative, within the "
                      "gap tolerance: kept", (V2 - cap) / cap)
            break
        _log.info("stage 2 let V rise above the stage-1 cap by %.2e relative (S %.2e above): "
                  "penalty %g too small", (V2 - cap) / cap,
                  np.nan if S2 is None else (S2 - cap) / cap, penalty)
        k += 1
        if k == len(penalties):
            break
    F = res.forces
    verify(problem, F, solver, settings.gap_tol)
    if V2 > cap * (1 + settings.gap_tol):
        raise _stage2_failed(problem, objective, solver, settings, one, V2, cap, t_start)
    dual1 = one.bound
    gap1 = (V2 - dual1) / max(abs(V2), 1.0)
    sum_V = float(V_t.sum())
    dual2 = res.lower_bound(V2)  # over every force history whose V is at most theirs
    gap2 = (sum_V - dual2) / max(abs(sum_V), 1.0) if dual2 is not None else float("nan")
    _log.info("%s trajectory (%s): V=%.6f bound=%.6f gap=%.2e; stage 2 sum=%.6f gap=%.2e",
              objective.kind, solver, V2, dual1, gap1, sum_V, gap2)
    r1 = one.result
    report = TrajectoryReport(
        stage1=StageReport(1, V1, dual1, (V1 - dual1) / max(abs(V1), 1.0), r1.iterations,
                           r1.status, one.solve_time, one.build_time, r1.global_value,
                           delta=one.delta),
        stage2=StageReport(2, sum_V, dual2, gap2, res.iterations, res.status, res.solve_time,
                           res.build_time, res.global_value, penalty=penalty,
                           tries=tuple(tries), cap_excess=max(0.0, (V2 - cap) / cap),
                           tight_primal=res.tight_primal),
        parallel_stages=pending is not None,
        max_mutation=objective.max_mutation,
    )
    cert = Certificate(V2, float(dual1), max(float(gap1), 0.0), f"{solver} dual (stage 1)")
    # two phases that do not overlap and add up to the wall clock: building the LPs on the
    # critical path (stage 1's, and stage 2's when it runs after stage 1), and the rest
    # (solves, certification, verification; a parallel stage 2 is built during stage 1)
    build_time = one.build_time + serial_build
    solve_time = time.perf_counter() - t_start - build_time
    certified = gap1 <= settings.gap_tol
    result = Allocation(F, objective.kind, solver,
                        Status.OPTIMAL if certified else Status.INACCURATE, objective.w,
                        "trajectory", V2, cert, solve_time, build_time, trajectory=report)
    if not certified:
        raise NotOptimalError(solver, f"relative gap {gap1:.2e} exceeds {settings.gap_tol:g} "
                              f"(V = {V2:.10g} N, dual bound {dual1:.10g} N)",
                              gap=float(gap1), allocation=result)
    return result


def _stage2_failed(problem, objective, solver, settings, one: _StageOne, V2, cap,
                   t_start) -> NotOptimalError:
    """The error when stage 2 cannot hold the stage-1 cap: it carries stage 1's forces, which
    are verified and certified for ``V`` but not tie-broken (``Status.INACCURATE``)."""
    F = one.result.forces
    verify(problem, F, solver, settings.gap_tol)
    gap = max((one.value - one.bound) / max(abs(one.value), 1.0), 0.0)
    cert = Certificate(one.value, float(one.bound), float(gap), f"{solver} dual (stage 1)")
    elapsed = time.perf_counter() - t_start
    result = Allocation(F, objective.kind, solver, Status.INACCURATE, objective.w, "trajectory",
                        one.value, cert, elapsed - one.build_time, one.build_time)
    return NotOptimalError(solver, f"stage 2 broke the stage-1 cap: {V2:.10g} > {cap:.10g}; "
                           f"stage 1 alone is certified to a gap of {gap:.2e}", gap=gap,
                           allocation=result)


def _stage_one(problem, objective: TrajectoryObjective, solver: str, settings: Settings,
               bars: StageProgress | None) -> _StageOne:
    """Stage 1, retried with the IPM regularisations of ``settings.ipm_retry_deltas`` until it
    is certified at ``settings.gap_tol``; the best attempt is kept."""
    best = None
    spent = [0.0, 0.0]  # solve and build time of every stage-1 attempt
    for delta in settings.ipm_retry_deltas if solver == "ipm" else (None,):
        res = _stage.solve_stage(problem, objective, 1, solver, settings, delta=delta,
                                 callback=_callback(bars, 1))
        spent[0] += res.solve_time
        spent[1] += res.build_time
        if res.forces is None:
            raise _trajectory_infeasible(problem, objective)
        V1 = float(objective.values(res.forces).max())
        bound = res.lower_bound()
        gap = (V1 - bound) / max(abs(V1), 1.0) if bound is not None else np.inf
        if best is None or gap < best[0]:
            best = (gap, res, V1, bound, delta)
        if gap <= settings.gap_tol:
            break
        _log.info("stage 1 not certified (gap %.2e) with IPM regularisation %s: retrying",
                  gap, delta)
    _, res, V1, bound, delta = best
    if bound is None:
        raise NotOptimalError(solver, "stage 1: the backend returned no dual bound")
    return _StageOne(res, V1, bound, delta, spent[0], spent[1])


def _trajectory_infeasible(problem: AllocationProblem,
                           objective: TrajectoryObjective) -> InfeasibleError:
    problem.check_bounds()  # raises with the first infeasible sample if the bounds alone fail
    what = (f"mutation bound K = {objective.max_mutation:g} N"
            if objective.kind == "constrained" else "mutation bound")
    return InfeasibleError(f"infeasible: the force bounds hold at every sample alone but not "
                           f"together with the {what}")
