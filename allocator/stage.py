"""One stage of a whole-trajectory LP: build it, solve it with one backend, return its forces.

The banded IPM solves the block-banded null-space form
(:mod:`allocator.formulations.staged`); the general LP backends (Clarabel, HiGHS, linprog)
solve the sparse direct form (:mod:`allocator.formulations.direct`). Both return a
:class:`StageResult`; its :meth:`StageResult.lower_bound` is the valid dual bound, computed once
the stage-1 cap is known (stage 2 may be solved before it, in parallel with stage 1).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .backends.banded_ipm import StagedSolution, solve_staged
from .errors import InvalidProblemError, NotOptimalError
from .formulations.staged import (
    StagedLP,
    build_constrained_trajectory,
    build_penalty_trajectory,
    staged_forces,
    trajectory_dual_bound,
)
from .metrics import mutation, penalty_values
from .problem import AllocationProblem
from .result import Status
from .settings import TRAJECTORY_SOLVERS, Settings

__all__ = ["TRAJECTORY_SOLVERS", "TrajectoryObjective", "StageResult", "StageCertificate",
           "solve_stage", "certified_gap"]


@dataclass(frozen=True)
class TrajectoryObjective:
    """What a whole-trajectory solve minimises.

    Attributes
    ----------
    kind : {"penalty", "constrained"}
        ``penalty``: ``max_t V_t`` with ``V_t = H_t + w U_t``; ``constrained``: ``H`` subject
        to ``U_t <= max_mutation``.
    w : float
        Penalty coefficient (0 for ``constrained``).
    max_mutation : float or None [N]
        ``K`` of the constrained form.
    """

    kind: str
    w: float = 0.0
    max_mutation: float | None = None

    def __post_init__(self):
        if self.kind not in ("penalty", "constrained"):
            raise InvalidProblemError("method", f"no trajectory form {self.kind!r}")
        if self.kind == "constrained" and self.max_mutation is None:
            raise InvalidProblemError("max_mutation", "the constrained form needs K > 0")

    def values(self, forces: np.ndarray) -> np.ndarray:
        """Per-sample objective ``V_t = H_t + w U_t`` (``H_t`` for constrained), (T,) [N]."""
        return penalty_values(forces, self.w)


@dataclass(frozen=True)
class StageResult:
    """Forces and evidence of one stage.

    Attributes
    ----------
    forces : (T, n) [N] or None
        ``None`` when the backend proved the stage infeasible.
    status : Status
        The backend's status (``OPTIMAL`` or ``INFEASIBLE``; others raise).
    iterations : int
    solve_time, build_time : float [s]
    global_value : float or None [N]
        The LP's global scalar ``S`` (stage 1: the value; stage 2: the capped value).
    tight_primal : bool
        IPM stage 2 of the penalty form ran to the primal tolerance ``ipm_tol / w``.
    penalty : float
        Weight ``M`` of the stage-2 cap slack (per unit of the mean objective).
    """

    forces: np.ndarray | None
    status: Status
    iterations: int
    solve_time: float
    build_time: float
    global_value: float | None = None
    tight_primal: bool = False
    penalty: float = 0.0
    _problem: AllocationProblem | None = None
    _staged: tuple[StagedLP, StagedSolution] | None = None
    _dual: float | None = None

    def lower_bound(self, cap: float | None = None) -> float | None:
        """Valid lower bound [N] on the stage's objective, or ``None`` if the backend gave none.

        Stage 1 (``cap=None``): on ``max_t V_t`` (or ``H``). Stage 2: on ``sum_t V_t`` under
        ``V <= cap``; the exact-penalty dual ``T (d - M cap)``.

        With the banded IPM it is the larger of the weak-duality bound built from the
        multipliers (:func:`~allocator.formulations.staged.trajectory_dual_bound`, valid
        whatever their accuracy) and the IPM's own dual objective when its projection reached
        exact dual feasibility; both are valid.
        """
        T = None if self._problem is None else self._problem.n_samples
        if self._staged is None:
            if self._dual is None:
                return None
            return self._dual if cap is None else self._dual - T * self.penalty * cap
        slp, sol = self._staged
        bounds = []
        if sol.lam is not None and slp.legs is not None:
            V_t = penalty_values(self.forces, slp.form.w)
            bounds.append(trajectory_dual_bound(self._problem, slp, sol.lam, cap,
                                                price=float(V_t.max())))
        if sol.certified:
            d = float(sol.dual_objective)
            bounds.append(d if cap is None else d - T * self.penalty * cap)
        bounds = [b for b in bounds if np.isfinite(b)]
        return max(bounds) if bounds else None


def solve_stage(problem: AllocationProblem, objective: TrajectoryObjective, stage: int,
                solver: str, settings: Settings, *, cap: float | None = None,
                penalty: float | None = None, delta: float | None = None,
                tight_primal: bool | None = None,
                callback: Callable[[int, float, float, float], None] | None = None,
                stop: threading.Event | None = None) -> StageResult:
    """Solve stage 1 (``cap=None``) or stage 2 (the tie-break under ``cap``) of ``objective``.

    Stage 2 is the exact-penalty form ``min M S + mean_t V_t`` (``M = penalty``, default
    ``settings.stage2_weight(T)``); with ``cap=None`` it is the weighted form, which does not
    need the stage-1 value. ``delta`` (IPM): the dual regularisation (``None``:
    ``settings.ipm_delta``; for stage 2 of the penalty form from
    ``settings.stage2_primal_samples`` samples on, ``settings.ipm_stage2_delta``).
    ``tight_primal`` (IPM, penalty stage 2): run to a primal tolerance ``ipm_tol / w``;
    ``None`` means from ``settings.stage2_primal_samples`` samples on. ``callback`` (IPM) is
    told of every iteration; ``stop`` (IPM), once set, ends the solve with
    :class:`~allocator.errors.SolveCancelled` within one iteration.

    Raises
    ------
    NotOptimalError
        The backend stopped short of optimal with no usable iterate.
    """
    if stage not in (1, 2):
        raise ValueError(f"stage must be 1 or 2, got {stage!r}")
    penalty = settings.stage2_weight(problem.n_samples) if penalty is None else penalty
    if solver == "ipm":
        return _solve_ipm(problem, objective, stage, settings, cap, penalty, delta,
                          tight_primal, callback, stop)
    if solver not in TRAJECTORY_SOLVERS:
        raise InvalidProblemError("solver", f"unknown trajectory solver {solver!r}; one of "
                                  f"{TRAJECTORY_SOLVERS}")
    return _solve_direct(problem, objective, stage, solver, settings, cap, penalty)


def _solve_ipm(problem, objective, stage, settings, cap, penalty, delta, tight_primal,
               callback, stop=None) -> StageResult:
    t0 = time.perf_counter()
    if objective.kind == "penalty":
        slp = build_penalty_trajectory(problem, objective.w, stage=stage, cap=cap,
                                       cap_penalty=penalty, stage2="weighted")
    else:
        slp = build_constrained_trajectory(problem, objective.max_mutation, stage=stage,
                                           cap=cap, cap_penalty=penalty, stage2="weighted")
    build_time = time.perf_counter() - t0
    T = problem.n_samples
    tight_primal = settings.tight_primal(stage, objective.kind, T, tight_primal)
    options = settings.stage_options(stage, T, kind=objective.kind, w=objective.w, delta=delta,
                                     tight_primal=tight_primal)
    # stage 2's bound only informs (the certificate is stage 1's): weak duality from the
    # multipliers suffices, without the IPM's projection to exact dual feasibility
    check = StageCertificate(problem, objective, slp, stage, settings.gap_tol) \
        if settings.ipm_certified_stop else None
    sol = solve_staged(slp, options, certificate=check, callback=callback, stop=stop)
    common = dict(status=sol.status, iterations=sol.iterations, solve_time=sol.solve_time,
                  build_time=build_time, tight_primal=tight_primal, penalty=penalty)
    if sol.status == Status.INFEASIBLE:
        return StageResult(None, **common)
    if not np.isfinite(sol.y).all():
        raise NotOptimalError("ipm", f"stage {stage} stopped with status {sol.status.value!r} "
                              f"after {sol.iterations} iterations and no usable iterate",
                              sol.status)
    forces = staged_forces(problem, slp, sol.y)
    return StageResult(forces, global_value=float(sol.s) * slp.force_scale, _problem=problem,
                       _staged=(slp, sol), **common)


def certified_gap(problem: AllocationProblem, objective: TrajectoryObjective, slp: StagedLP,
                  stage: int, y: np.ndarray, lam: np.ndarray, tol: float) -> float:
    """Certified relative gap of an IPM iterate ``(y, lam)`` of one stage (``inf`` if its
    forces break a limit by more than ``tol`` times the force scale).

    Stage 1: ``V`` of the forces against the bound from ``lam``. Stage 2: ``sum_t V_t`` against
    the least ``sum_t V_t`` of all forces whose ``V`` is at most theirs.
    """
    F = staged_forces(problem, slp, y)
    fs = problem.force_scale
    excess = max(problem.bound_violation(F), problem.mutation_violation(F))
    if objective.kind == "constrained" and F.shape[0] > 1:
        excess = max(excess, float(mutation(F).max()) - objective.max_mutation)
    if not excess <= tol * fs:
        return np.inf
    V_t = objective.values(F)
    if stage == 1:
        V = float(V_t.max())
        lb = trajectory_dual_bound(problem, slp, lam, price=V)
    else:
        V = float(V_t.sum())
        lb = trajectory_dual_bound(problem, slp, lam, cap=float(V_t.max()),
                                   price=float(V_t.max()))
    return (V - lb) / max(abs(V), 1.0)


@dataclass(frozen=True)
class StageCertificate:
    """The IPM's stop test of one stage: :func:`certified_gap` of an iterate at ``tol``
    (a :class:`~allocator.backends.banded_ipm.Certificate`)."""

    problem: AllocationProblem
    objective: TrajectoryObjective
    slp: StagedLP
    stage: int
    tol: float

    def __call__(self, y: np.ndarray, s: float, lam: np.ndarray) -> float:
        return certified_gap(self.problem, self.objective, self.slp, self.stage, y, lam,
                             self.tol)


def _solve_direct(problem, objective, stage, solver, settings, cap, penalty) -> StageResult:
    from .backends import solve_lp
    from .formulations.direct import build_direct_trajectory, direct_forces

    t0 = time.perf_counter()
    lp = build_direct_trajectory(problem, objective.kind, w=objective.w,
                                 max_mutation=objective.max_mutation, stage=stage, cap=cap,
                                 penalty=penalty)
    build_time = time.perf_counter() - t0
    raw = solve_lp(lp, solver, tol=min(settings.gap_tol, settings.lp_tol))
    common = dict(status=raw.status, iterations=raw.iterations, solve_time=raw.solve_time,
                  build_time=build_time, penalty=penalty)
    if raw.status == Status.INFEASIBLE:
        return StageResult(None, **common)
    if raw.status != Status.OPTIMAL:
        raise NotOptimalError(solver, f"stage {stage}: status {raw.native_status}",
                              raw.native_status)
    forces, glob = direct_forces(lp, raw.x)
    dual = None if raw.dual_objective is None else raw.dual_objective * lp.objective_scale
    return StageResult(forces, global_value=glob, _problem=problem, _dual=dual, **common)
