r"""Exact allocation: every method of SPEC §4 solved to a certified optimum.

``allocate(problem, method, ...)`` is the single entry point:

=============== ======================================================= ==================
method          objective                                               solved by
=============== ======================================================= ==================
``least_norm``  :math:`\min \|\tau_t\|_2` per sample (Moore--Penrose)   closed form (SVD);
                                                                        QP with bounds
``minmax``      :math:`\min H_t` per sample                             step LP (DAQP)
``penalty``     horizon ``step``: :math:`\min V_t` given                step LP (DAQP,
                :math:`\tau_{t-1}`; horizon ``trajectory``:             HiGHS, Clarabel);
                :math:`\min \max_t V_t`, then :math:`\min\sum_t V_t`    banded IPM,
                with :math:`V \le V^*(1 + 10^{-8})`                     Clarabel, HiGHS
``constrained`` :math:`\min H` s.t. :math:`U_t \le K`, then             banded IPM,
                :math:`\min \sum_t H_t` with :math:`H \le H^*(1+10^{-8})` Clarabel, HiGHS
``family``      see :func:`allocator.formulations.family.solve_family`  cvxpy / OSQP
=============== ======================================================= ==================

Every result is verified from the returned forces (dynamics residual, bounds, mutation) and
carries a :class:`~allocator.result.Certificate` (dual bound and relative gap). A gap above
``gap_tol`` (default ``1e-7``) or a backend status short of optimal raises
:class:`~allocator.errors.NotOptimalError`.
"""

from __future__ import annotations

import functools
import logging
import os
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from contextlib import ExitStack

import numpy as np
from threadpoolctl import ThreadpoolController

from .errors import InfeasibleError, InvalidProblemError, NotOptimalError, SolverError
from .formulations.staged import CAP_PENALTY
from .metrics import mutation, peak_force
from .problem import AllocationProblem
from .result import Allocation, Certificate, Status
from .step import StepAllocator

__all__ = [
    "allocate",
    "METHODS",
    "TRAJECTORY_SOLVERS",
    "STAGE2_TOLERANCE",
    "ipm_max_iter",
    "stage2_penalty",
    "stage_memory",
]

_log = logging.getLogger(__name__)

METHODS = ("least_norm", "minmax", "penalty", "constrained", "family")
TRAJECTORY_SOLVERS = ("ipm", "clarabel", "highs", "linprog")
STAGE2_TOLERANCE = 1e-8
"""Stage 2 keeps the stage-1 objective within this relative tolerance."""
IPM_TOLERANCE = 1e-9
"""Target tolerance of the banded IPM. Its normal equations floor near 1e-8 at T ~ 1e3, so it
may stop short on its own test; the result is then certified from the forces against a valid
dual bound at ``gap_tol`` (see :class:`_IPMBound`)."""
IPM_MAX_ITER = 300
"""Iteration limit of the banded IPM per stage, plus one per ``IPM_MAX_ITER_SAMPLES`` samples
(:func:`ipm_max_iter`)."""
IPM_MAX_ITER_SAMPLES = 200
IPM_RETRY_DELTAS = (None, 1e-8, 1e-12)
"""Dual regularisations of the banded IPM tried in turn until stage 1 is certified (``None``:
its default). The IPM's end game is sensitive to it; each retry costs one stage-1 solve."""
STAGE2_PENALTY = CAP_PENALTY
"""Weight ``M`` of the stage-1 objective in the exact-penalty stage 2 per
``STAGE2_PENALTY_SAMPLES`` samples (see :func:`stage2_penalty`)."""
STAGE2_PENALTY_SAMPLES = 600
STAGE2_PENALTY_RETRIES = (10.0, 100.0)
"""Factors by which ``M`` is raised, in turn, while stage 2 lets ``V`` rise above the cap."""
STAGE2_PRIMAL_SAMPLES = 5000
"""From this many samples on, stage 2 of the penalty form runs its IPM to a primal tolerance
divided by ``w``: a residual ``r`` of a mutation row lets the forces' ``V`` exceed the LP's by
``w r``. Measured on 2x2, w = 500: at T = 30,000 the forces exceeded the stage-1 cap by 1.1e-8
without it (certificate 3.7e-8) and held it with it (2.5e-9, 104 s instead of 95 s). Not below:
on 4x4 at T = 628 it cost stage 2's dual accuracy and doubled the time (21 s to 39 s). Below,
stage 2 is re-solved with it when its forces exceed the cap by more than the gap tolerance
although the LP's ``S`` held it (a window of 3,001 samples of the trajectory resampled to
30,000: 1.9e-7 without it; with it, 32 iterations instead of 36 and no excess)."""
PARALLEL_STAGES = True
"""With the banded IPM, solve the weighted stage 2 (``min M S + mean_t V_t``, which does not need
the stage-1 value) in a second thread while stage 1 runs. Its compiled kernels release the GIL,
so on two cores the stages overlap; the result is the same as in sequence."""
PARALLEL_MEMORY_FRACTION = 0.5
"""Both stages are solved at once only if their estimated memory (:func:`stage_memory`, twice)
fits in this fraction of the physical memory; otherwise in sequence, which halves the peak."""


def stage2_penalty(n_samples: int) -> float:
    r"""Weight ``M`` of ``S`` in the exact-penalty stage 2 :math:`\min M S + \frac1T\sum_t V_t`.

    The penalty is exact once ``M`` exceeds the multiplier ``y`` of the cap in the hard-cap
    stage 2 (how much :math:`\frac1T\sum_t V_t` falls per unit the cap rises); below it stage 2
    trades ``V`` for the mean and stops above the cap. ``y`` grows with the number of samples
    (measured on 2x2, w = 500: between 300 and 1,000 at T = 1,500, 2,000 and 4,000 at 3,000,
    1,000 and 10,000 at 10,000; 1x2 at T = 628, w = 30: 1,000 to 3,000), hence
    ``M = STAGE2_PENALTY max(1, T / STAGE2_PENALTY_SAMPLES)``. A larger ``M`` costs accuracy of
    the mean (the IPM's relative gap applies to ``M S``), so it is raised only on demand
    (``STAGE2_PENALTY_RETRIES``).
    """
    return STAGE2_PENALTY * max(1.0, n_samples / STAGE2_PENALTY_SAMPLES)


def ipm_max_iter(n_samples: int) -> int:
    """Iteration limit of one banded-IPM stage: ``IPM_MAX_ITER + T // IPM_MAX_ITER_SAMPLES``.

    The iteration count grows with the horizon. On long trajectories the central path carries
    fronts (the edge of a region where one leg's force or mutation row is active) that the
    Newton steps move only a few samples per iteration, so the steps shorten in the middle
    phase (measured on 2x2, w = 500: typical steps 0.4-0.6 at T = 3,000, 0.3-0.5 at 10,000 and
    0.13-0.2 at 100,000; stage 1 converged in 30, 37 and 102 iterations, stage 2 at T = 100,000
    in 92), so the former fixed limit of 100 was too tight there. The weight matters as much:
    at T = 6,000 and w = 100 a front walked one sample per iteration and stage 1 needed 165
    iterations (Clarabel: 129, against 43 at w = 500), so the limit of 112 (``100 + T // 500``)
    raised NotOptimalError at a gap of 6e-7. An iterate that stops improving ends the solve
    earlier (the IPM's stall test), so a generous limit costs only runs still converging.
    """
    return IPM_MAX_ITER + int(n_samples) // IPM_MAX_ITER_SAMPLES


def _check_w(w) -> float:
    try:
        w = float(w)
    except (TypeError, ValueError) as err:
        raise InvalidProblemError("w", f"must be a number, got {w!r}") from err
    if not np.isfinite(w) or w < 0:
        raise InvalidProblemError("w", f"must be finite and >= 0, got {w}")
    return w


def _check_K(K) -> float:
    try:
        K = float(K)
    except (TypeError, ValueError) as err:
        raise InvalidProblemError("max_mutation", f"must be a number, got {K!r}") from err
    if not (K > 0) or np.isnan(K):
        raise InvalidProblemError("max_mutation", f"K must be > 0, got {K}")
    return K


def allocate(problem: AllocationProblem, method: str = "penalty", *, w: float = 0.0,
             horizon: str = "step", max_mutation: float | None = None, solver: str | None = None,
             optimizer: str = "exact", seed: int = 0, pso_options=None, gap_tol: float = 1e-7,
             progress: bool | None = None, **family) -> Allocation:
    """Allocate leg forces along a trajectory.

    Parameters
    ----------
    problem : AllocationProblem
    method : {"least_norm", "mp", "minmax", "penalty", "constrained", "family"}
    w : float
        Penalty coefficient (``penalty``, ``family``), ``>= 0``.
    horizon : {"step", "trajectory"}
        For ``penalty`` (and ``family``): greedy sample by sample, or whole trajectory.
    max_mutation : float [N]
        ``K`` for ``constrained`` (``> 0``).
    solver : str, optional
        Step horizon: ``"daqp"`` (default), ``"highs"``, ``"clarabel"``; trajectory horizon:
        ``"ipm"`` (default; block-banded interior point), ``"clarabel"``, ``"highs"``,
        ``"linprog"``; family: a cvxpy solver name or ``"osqp"``.
    optimizer : {"exact", "pso"}
        ``"pso"`` runs the paper's particle swarm (penalty, horizon step only).
    seed, pso_options
        For ``optimizer="pso"``.
    gap_tol : float
        Largest accepted relative optimality gap.
    progress : bool, optional
        Show progress bars on stderr (default: when stderr is a terminal): the PSO's samples,
        or, for the trajectory horizon with ``"ipm"``, each stage's interior-point iterations
        with their relative gap (a 2 x 2 case of 100,000 samples takes minutes).
    **family
        ``aggregate``, ``force_norm``, ``mutation_norm`` for ``method="family"``.

    Returns
    -------
    Allocation
    """
    if not isinstance(problem, AllocationProblem):
        raise InvalidProblemError("problem", "expected an AllocationProblem")
    method = {"mp": "least_norm", "moore_penrose": "least_norm"}.get(method, method)
    if method not in METHODS:
        raise InvalidProblemError("method", f"unknown {method!r}; one of {METHODS}")
    if horizon not in ("step", "trajectory"):
        raise InvalidProblemError("horizon", f"must be 'step' or 'trajectory', got {horizon!r}")
    if optimizer not in ("exact", "pso"):
        raise InvalidProblemError("optimizer", f"must be 'exact' or 'pso', got {optimizer!r}")
    if family and method != "family":
        raise InvalidProblemError(next(iter(family)), "only valid with method='family'")
    w = _check_w(w)
    if optimizer == "pso":
        if method != "penalty" or horizon != "step":
            raise InvalidProblemError("optimizer", "PSO is available for method='penalty' with "
                                      "horizon='step' (as the paper runs it)")
        from .pso import pso_penalty_step

        return pso_penalty_step(problem, w, pso_options, seed=seed, progress=progress)
    if method == "least_norm":
        return _least_norm(problem, solver)
    if method == "minmax":
        return _step(problem, 0.0, solver, gap_tol, "minmax")
    if method == "penalty":
        if horizon == "step":
            return _step(problem, w, solver, gap_tol, "penalty")
        return _trajectory(problem, "penalty", w, solver, gap_tol, progress)
    if method == "constrained":
        if max_mutation is None:
            raise InvalidProblemError("max_mutation", "method='constrained' needs K > 0")
        return _trajectory(problem, "constrained", _check_K(max_mutation), solver, gap_tol,
                           progress)
    from .formulations.family import solve_family

    return solve_family(problem, w=w, solver=solver, gap_tol=gap_tol, **family)


# ------------------------------------------------------------------ verification
def verify(problem: AllocationProblem, forces: np.ndarray, solver: str, tol: float = 1e-7):
    """Recompute the residuals from ``forces`` and raise if any exceeds ``tol`` (relative)."""
    if not np.isfinite(forces).all():
        raise SolverError(solver, "returned non-finite forces")
    r = problem.dynamics_residual(forces)
    scale = max(float(np.abs(problem.b).max()), 1.0)
    if r.max() > tol * scale:
        t = int(np.argmax(r))
        raise NotOptimalError(solver, f"dynamics residual {r.max():.3g} at sample {t} exceeds "
                              f"{tol:g} relative")
    fs = problem.force_scale
    bv = problem.bound_violation(forces)
    mv = problem.mutation_violation(forces)
    if bv > tol * fs or mv > tol * fs:
        raise NotOptimalError(solver, f"limits violated by {max(bv, mv):.3g} N (bounds {bv:.3g},"
                              f" mutation {mv:.3g})")


# ------------------------------------------------------------------ least norm
def _least_norm(problem: AllocationProblem, solver) -> Allocation:
    if problem.has_bounds or problem.max_mutation is not None:
        from .formulations.family import solve_family

        res = solve_family(problem, w=0.0, solver=solver or "osqp",
                           aggregate="sum", force_norm="sq2", mutation_norm="sq2")
        return Allocation(**{**res.__dict__, "method": "least_norm"})
    t0 = time.perf_counter()
    F = problem.least_norm
    elapsed = time.perf_counter() - t0
    verify(problem, F, "svd")
    obj = float(np.sqrt((F**2).sum(axis=1)).max())
    return Allocation(F, "least_norm", "svd", Status.OPTIMAL, 0.0, "step", obj,
                      Certificate(obj, obj, 0.0, "closed form J^+ b"), elapsed, 0.0,
                      {"note": "Moore-Penrose: the unique minimiser of |tau_t|_2"})


# ------------------------------------------------------------------ step horizon
def _step(problem: AllocationProblem, w: float, solver, gap_tol, method) -> Allocation:
    solver = solver or "daqp"
    T, _, n = problem.J.shape
    t0 = time.perf_counter()
    alloc = StepAllocator(n, w, max_mutation=None if problem.max_mutation is None
                          else problem.max_mutation[0], force_scale=problem.force_scale,
                          backend=solver, tol=gap_tol)
    mm = problem.max_mutation
    if mm is not None and not np.all(mm == mm[0]):
        raise InvalidProblemError("max_mutation", "the step horizon takes one bound per leg "
                                  "(constant over time)")
    F = np.empty((T, n))
    bounds = np.empty(T)
    gaps = np.empty(T)
    iters = 0
    lo, up = problem.lower, problem.upper
    for t in range(T):
        try:
            r = alloc.step(problem.J[t], problem.b[t], None if lo is None else lo[t],
                           None if up is None else up[t])
        except InfeasibleError as err:
            raise _explain_infeasible(problem, t, err) from err
        F[t] = r.forces
        bounds[t] = r.bound
        gaps[t] = r.gap
        iters += r.iterations
    elapsed = time.perf_counter() - t0
    verify(problem, F, solver, gap_tol)
    V_t = peak_force(F) + w * mutation(F)
    cert = Certificate(float(V_t.max()), float(bounds.max()), float(gaps.max()),
                       f"{solver} multipliers, per sample (gap = worst sample)")
    return Allocation(F, method, solver, Status.OPTIMAL, w, "step", float(V_t.max()), cert,
                      elapsed, 0.0, {"iterations": iters, "sample_gaps": gaps,
                                     "sample_bounds": bounds, "fallbacks": alloc.fallbacks})


def _explain_infeasible(problem, t, err) -> InfeasibleError:
    problem.check_bounds()  # raises with the first infeasible sample if the bounds alone fail
    return InfeasibleError(f"sample {t}: infeasible given the forces chosen at sample {t - 1} "
                           f"and the mutation bound ({err})", sample=t)


# ------------------------------------------------------------------ trajectory horizon
def _solve_stage(problem, kind: str, param: float, stage: int, cap, solver: str, tol: float,
                 penalty: float = STAGE2_PENALTY, delta: float | None = None,
                 progress: _StageProgress | None = None, tight_primal: bool | None = None):
    """One stage of a trajectory LP -> ``(forces or None, dual bound [N], info)``.

    ``ipm`` solves the block-banded null-space form (:mod:`allocator.formulations.staged`);
    the general LP backends solve the sparse direct form (:mod:`allocator.formulations.direct`).
    Stage 2 is the exact-penalty form ``min M S + mean_t V_t``; the returned bound is then on
    ``sum_t V_t`` under ``V <= cap``: ``T (d - M cap)``. ``progress`` (ipm only) is told of
    every iteration. ``tight_primal`` (ipm, penalty stage 2): run to a primal tolerance divided
    by ``w``; ``None`` means from ``STAGE2_PRIMAL_SAMPLES`` samples on.
    """
    t0 = time.perf_counter()
    if solver == "ipm":
        from .backends.banded_ipm import solve_staged
        from .formulations.staged import (
            build_constrained_trajectory,
            build_penalty_trajectory,
            staged_forces,
        )

        build = build_penalty_trajectory if kind == "penalty" else build_constrained_trajectory
        slp = build(problem, param, stage=stage, cap=cap, cap_penalty=penalty,
                    stage2="weighted")
        tb = time.perf_counter() - t0
        kw = {} if delta is None else {"delta": delta}
        if stage == 1:
            # stage 1 carries the certificate: refine every direction, for accurate multipliers
            # (with the lighter default, 2x2 at w = 50 and 800 missed 1e-7: 1.7e-7, 8.6e-6)
            kw.update(refine=3, refine_gap=np.inf)
        # stage 2's bound only informs (the certificate is stage 1's): weak duality from the
        # multipliers suffices, without the IPM's projection to exact dual feasibility
        if tight_primal is None:
            tight_primal = problem.n_samples >= STAGE2_PRIMAL_SAMPLES
        if stage == 2 and kind == "penalty" and tight_primal:
            # a residual r of a mutation row lets the forces' V exceed the LP's by w r, and
            # stage 2 must hold V within STAGE2_TOLERANCE of the stage-1 value
            kw["primal_tol"] = min(tol, IPM_TOLERANCE) / max(1.0, param)
        if progress is not None:
            kw["callback"] = progress.callback(stage)
        sol = solve_staged(slp, tol=min(tol, IPM_TOLERANCE), certify=stage == 1,
                           max_iter=ipm_max_iter(problem.n_samples), **kw)
        info = {"iterations": sol.iterations, "status": sol.status,
                "solve_time": sol.solve_time, "build_time": tb,
                "tight_primal": "primal_tol" in kw}
        if sol.status == "infeasible":
            return None, None, info
        if not np.isfinite(sol.y).all():
            raise NotOptimalError("ipm", f"stage {stage} stopped with status {sol.status!r} "
                                  f"after {sol.iterations} iterations and no usable iterate",
                                  sol.status)
        F = staged_forces(problem, slp, sol.y)
        info["global"] = float(sol.s) * slp.force_scale  # S [N] (stage 2: weighted form)
        # the bound is computed by the caller (it needs a feasible value for the box)
        info["bound"] = _IPMBound(problem, slp, sol, stage, penalty)
        return F, None, info
    from .backends import solve_lp
    from .formulations.direct import build_direct_trajectory, direct_forces

    lp = build_direct_trajectory(problem, kind, param, stage=stage, cap=cap, penalty=penalty)
    tb = time.perf_counter() - t0
    raw = solve_lp(lp, solver, tol=min(tol, 1e-9))
    info = {"iterations": raw.iterations, "status": raw.native_status,
            "solve_time": raw.solve_time, "build_time": tb}
    if raw.status == Status.INFEASIBLE:
        return None, None, info
    if raw.status != Status.OPTIMAL:
        raise NotOptimalError(solver, f"stage {stage}: status {raw.native_status}",
                              raw.native_status)
    F, glob = direct_forces(lp, raw.x)
    info["global"] = glob
    dual = None if raw.dual_objective is None else raw.dual_objective * lp.objective_scale
    if dual is not None and stage == 2:
        dual -= problem.n_samples * penalty * cap
    return F, dual, info


def _trajectory(problem: AllocationProblem, kind: str, param: float, solver, gap_tol,
                progress: bool | None = None):
    solver = solver or "ipm"
    if solver not in TRAJECTORY_SOLVERS:
        raise InvalidProblemError("solver", f"unknown trajectory solver {solver!r}; one of "
                                  f"{TRAJECTORY_SOLVERS}")
    show = solver == "ipm" and (sys.stderr.isatty() if progress is None else bool(progress))
    bars = _StageProgress(problem.n_samples) if show else None
    try:
        return _two_stages(problem, kind, param, solver, gap_tol, bars)
    finally:
        if bars is not None:
            bars.close()


def _two_stages(problem, kind, param, solver, gap_tol, bars):
    """Stage 1 (certified optimum of V or H), then stage 2 (the tie-break) held at its value."""
    w = param if kind == "penalty" else 0.0

    def values(F):
        return peak_force(F) + w * mutation(F)

    t_start = time.perf_counter()
    pending = first = None
    with ExitStack() as stack:
        if solver == "ipm" and PARALLEL_STAGES and _parallel_fits(problem):
            # two stage threads share the cores: one BLAS thread each (6x6 at T = 628, whose
            # blocks go through LAPACK, took 932 s with two OpenBLAS threads per stage thread
            # and 395-423 s with one; 4x4 took 21 s either way)
            stack.enter_context(_blas_controller().limit(limits=1, user_api="blas"))
            # the weighted stage 2 does not depend on the stage-1 value: solve it meanwhile
            pool = ThreadPoolExecutor(1, thread_name_prefix="mcpm-stage2")
            pending = pool.submit(_solve_stage, problem, kind, param, 2, None, solver, gap_tol,
                                  stage2_penalty(problem.n_samples), None, bars)
            stack.callback(pool.shutdown, wait=True, cancel_futures=True)
        F1, dual1, info1, V1, delta = _stage_one(problem, kind, param, solver, gap_tol, values,
                                                 bars)
        if pending is not None:
            try:
                first = pending.result()
            except NotOptimalError as err:  # retried below in sequence, with stage 1's delta
                _log.info("stage 2 (in parallel) failed: %s; retrying", err)
    cap = V1 * (1.0 + STAGE2_TOLERANCE)
    M = stage2_penalty(problem.n_samples)
    tries = []  # (penalty, iterations) of every stage-2 solve
    penalties = [M, *(f * M for f in STAGE2_PENALTY_RETRIES)]
    tight = None  # stage 2's primal tolerance: by the number of samples, until found too loose
    k = 0
    while True:
        penalty = penalties[k]
        if first is not None and not tries:
            F, dual2, info2 = first
        else:
            F, dual2, info2 = _solve_stage(problem, kind, param, 2, cap, solver, gap_tol,
                                           penalty, delta, bars, tight)
        if F is None:
            raise NotOptimalError(solver, "stage 2 reported infeasible although stage 1's "
                                  "forces satisfy it", info2["status"])
        if "bound" in info2:
            dual2 = info2.pop("bound")(V1, cap)
        tries.append((penalty, info2["iterations"]))
        V_t = values(F)
        V2 = float(V_t.max())
        if V2 <= cap:
            break
        S2 = info2.get("global")
        if S2 is not None and S2 <= cap:
            # the LP held S within the cap: the forces exceed it by the primal residual of its
            # rows (times w for the mutation rows), which a larger penalty does not shrink but
            # a tighter primal tolerance does
            excess = (V2 - cap) / cap
            if excess > gap_tol and kind == "penalty" and not info2.get("tight_primal", True):
                _log.info("stage 2 held S within the stage-1 cap but its forces exceed it by "
                          "%.2e relative (primal residual): re-solving it to a primal "
                          "tolerance / w", excess)
                tight = True
                continue
            _log.info("stage 2 held S within the stage-1 cap; its forces exceed it by %.2e "
                      "relative (primal residual)", excess)
            break
        _log.info("stage 2 let V rise above the stage-1 cap by %.2e relative (S %.2e above): "
                  "penalty %g too small", (V2 - cap) / cap,
                  np.nan if S2 is None else (S2 - cap) / cap, penalty)
        k += 1
        if k == len(penalties):
            break
    info2["penalty"] = penalty
    info2["tries"] = tries
    info2["cap_excess"] = max(0.0, (V2 - cap) / cap)
    verify(problem, F, solver, gap_tol)
    V = V2
    if V > cap * (1 + gap_tol):
        raise NotOptimalError(solver, f"stage 2 broke the stage-1 cap: {V:.10g} > {cap:.10g}")
    gap1 = (V - dual1) / max(abs(V), 1.0)
    sum_V = float(V_t.sum())
    gap2 = (sum_V - dual2) / max(abs(sum_V), 1.0) if dual2 is not None else float("nan")
    _log.info("%s trajectory (%s): V=%.6f bound=%.6f gap=%.2e; stage 2 sum=%.6f gap=%.2e",
              kind, solver, V, dual1, gap1, sum_V, gap2)
    if not gap1 <= gap_tol:
        raise NotOptimalError(solver, f"relative gap {gap1:.2e} exceeds {gap_tol:g} (V = "
                              f"{V:.10g} N, dual bound {dual1:.10g} N)")
    cert = Certificate(V, float(dual1), max(float(gap1), 0.0), f"{solver} dual (stage 1)")
    info = {"stage1": {"V": V1, "bound": dual1, **info1},
            "stage2": {"sum_V": sum_V, "bound": dual2, "gap": gap2, **info2},
            "max_mutation": param if kind == "constrained" else None}
    build_time = info1["build_time"] + info2["build_time"]
    # wall clock of both stages (they may overlap), builds and retries included
    solve_time = time.perf_counter() - t_start
    info["parallel_stages"] = pending is not None
    return Allocation(F, kind, solver, Status.OPTIMAL, w, "trajectory", V, cert, solve_time,
                      build_time, info)


class _StageProgress:
    """Progress bars (tqdm, on stderr) of the banded IPM's iterations, one per stage.

    :meth:`callback` gives the function :func:`~allocator.backends.banded_ipm.solve_staged`
    calls once per iteration; a stage solved again (a retry) continues its bar. Safe from the
    stage threads (tqdm serialises the writes)."""

    mininterval = 0.5
    """Seconds between redraws of a bar."""

    def __init__(self, n_samples: int):
        self.n_samples = n_samples
        self.bars: dict[int, object] = {}

    def callback(self, stage: int):
        from tqdm.auto import tqdm

        if stage not in self.bars:
            self.bars[stage] = tqdm(desc=f"stage {stage} (T = {self.n_samples:,})", unit="it",
                                    leave=False, position=stage - 1, file=sys.stderr,
                                    mininterval=self.mininterval)
        bar = self.bars[stage]

        def report(it, gap, pres, dres):
            bar.set_postfix_str(f"gap {gap:.1e}", refresh=False)
            bar.update(1)

        return report

    def close(self):
        for bar in self.bars.values():
            bar.close()
        self.bars.clear()


def stage_memory(problem: AllocationProblem) -> float:
    """Estimated peak memory [bytes] of one banded-IPM stage: per sample about ``8 p^2`` floats of
    normal-matrix blocks and factors, ``3 n m`` of null-space bases and ``30 r`` of row vectors
    (``n`` legs, ``m = n - 6``, ``p = m + 2`` variables, ``r ~ (4 + bounds) n + 2`` rows).
    Measured on 2x2 at T = 10,000: 54 kB per sample and stage; the estimate gives 59 kB."""
    n, T = problem.n_forces, problem.n_samples
    m = n - 6
    p = m + 2
    r = (4 + sum(lim is not None for lim in (problem.lower, problem.upper))) * n + 2
    return 8.0 * T * (8 * p * p + 3 * n * m + 30 * r)


def _physical_memory() -> float | None:
    try:
        return float(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))
    except (AttributeError, ValueError, OSError):  # not POSIX, or not reported
        return None


@functools.cache
def _blas_controller() -> ThreadpoolController:
    """The process's BLAS/OpenMP thread pools (found once: the scan of loaded libraries costs
    milliseconds)."""
    return ThreadpoolController()


def _parallel_fits(problem: AllocationProblem) -> bool:
    total = _physical_memory() or 8e9
    return 2.0 * stage_memory(problem) <= PARALLEL_MEMORY_FRACTION * total


def _stage_one(problem, kind, param, solver, gap_tol, values, bars=None):
    """Stage 1, retried with the IPM regularisations of ``IPM_RETRY_DELTAS`` until it is
    certified at ``gap_tol``: ``(forces, bound [N], info, V1 [N], delta)``."""
    best = None
    spent = [0.0, 0.0]  # solve and build time of every stage-1 attempt
    for delta in IPM_RETRY_DELTAS if solver == "ipm" else (None,):
        F1, dual1, info1 = _solve_stage(problem, kind, param, 1, None, solver, gap_tol,
                                        delta=delta, progress=bars)
        spent[0] += info1["solve_time"]
        spent[1] += info1["build_time"]
        if F1 is None:
            raise _trajectory_infeasible(problem, kind, param)
        V1 = float(values(F1).max())
        if "bound" in info1:
            dual1 = info1.pop("bound")(V1)
        gap = (V1 - dual1) / max(abs(V1), 1.0) if dual1 is not None else np.inf
        if best is None or gap < best[0]:
            best = (gap, F1, dual1, info1, V1, delta)
        if gap <= gap_tol:
            break
        _log.info("stage 1 not certified (gap %.2e) with IPM regularisation %s: retrying",
                  gap, delta)
    _, F1, dual1, info1, V1, delta = best
    info1.update(delta=delta, solve_time=spent[0], build_time=spent[1])
    if dual1 is None:
        raise NotOptimalError(solver, "stage 1: the backend returned no dual bound")
    return F1, dual1, info1, V1, delta


class _IPMBound:
    """Valid lower bound from the banded IPM's multipliers.

    Stage 1: the bound on ``max_t V_t`` (or ``H``); stage 2: on ``sum_t V_t`` under
    ``V <= cap``. The larger of the weak-duality bound built from the multipliers
    (:func:`~allocator.formulations.staged.trajectory_dual_bound`, valid whatever their
    accuracy) and the IPM's own dual objective when its projection reached dual feasibility
    (stage 2: ``T (d - M cap)``) is used; both are valid.
    """

    def __init__(self, problem, slp, sol, stage, penalty):
        self.args = (problem, slp, sol, stage, penalty)

    def __call__(self, V1: float, cap: float | None = None) -> float | None:
        from .formulations.staged import trajectory_dual_bound

        problem, slp, sol, stage, penalty = self.args
        bounds = []
        if sol.lam is not None and slp.legs is not None:
            bounds.append(trajectory_dual_bound(problem, slp, sol.lam,
                                                None if stage == 1 else cap))
        if sol.certified:
            d = float(sol.dual_objective)
            bounds.append(d if stage == 1 else d - problem.n_samples * penalty * cap)
        bounds = [b for b in bounds if np.isfinite(b)]
        return max(bounds) if bounds else None


def _trajectory_infeasible(problem, kind, param) -> InfeasibleError:
    problem.check_bounds()  # raises with the first infeasible sample if the bounds alone fail
    what = f"mutation bound K = {param:g} N" if kind == "constrained" else "mutation bound"
    return InfeasibleError(f"infeasible: the force bounds hold at every sample alone but not "
                           f"together with the {what}")
