r"""Long trajectories to a target gap: a coarse solve, interpolated, projected, certified.

The penalty form over ``T`` samples is solved on every ``k``-th sample (stride ``k``), with
the penalty ``w / k`` and the per-leg mutation bound ``k D``: a coarse sample's change is the
sum of ``k`` fine changes, so this *coarse* problem is a relaxation of the fine one. For every
fine force history ``F``, its subsample is feasible for the coarse problem with
``H_c + (w / k) U_c <= H + w U`` sample by sample, hence

.. math::  V^*_{coarse} \le V^*_{fine},

and the coarse stage's certified dual bound is a valid lower bound on the fine optimum. The
coarse forces, linearly interpolated onto the fine samples and projected onto
:math:`J_t \tau_t = b_t` (least-norm correction, per sample), are fine forces whose ``V`` is an
upper bound. Their relative difference is the certified gap. It shrinks with the stride, so
:func:`solve_to_gap` halves the stride until the gap meets the target; at stride 1 it is the
exact stage 1 with the IPM stopped at that gap. The cost of a stride is the coarse solve on
``T / k`` samples plus :math:`O(T)` for the fine forces and the check (``docs/methods.md``).
"""

from __future__ import annotations

import logging
import math
import time

import numpy as np

from .errors import InfeasibleError, NotOptimalError
from .metrics import penalty_values
from .problem import AllocationProblem
from .result import Allocation, Certificate, Status
from .settings import Settings
from .stage import TrajectoryObjective, solve_stage

__all__ = ["coarse_problem", "interpolate_forces", "solve_coarse", "solve_to_gap"]

_log = logging.getLogger(__name__)


def _samples(T: int, stride: int) -> np.ndarray:
    idx = np.arange(0, T, stride)
    return idx if idx[-1] == T - 1 else np.append(idx, T - 1)


def coarse_problem(problem: AllocationProblem, stride: int) -> tuple[AllocationProblem,
                                                                      np.ndarray]:
    """The relaxation on every ``stride``-th sample (and the last): ``(problem, samples)``.

    Force bounds are those of the kept samples; a per-leg mutation bound ``D`` becomes
    ``stride D`` (the largest sum of ``stride`` fine changes).
    """
    idx = _samples(problem.n_samples, stride)

    def sub(a):
        return None if a is None else a[idx]

    mm = problem.max_mutation
    return AllocationProblem(problem.J[idx], problem.b[idx], lower=sub(problem.lower),
                             upper=sub(problem.upper),
                             max_mutation=None if mm is None else stride * mm[idx]), idx


def interpolate_forces(problem: AllocationProblem, samples: np.ndarray,
                       coarse: np.ndarray) -> np.ndarray:
    r"""Forces (T, n) [N] on every sample: ``coarse`` (len(samples), n) linearly interpolated,
    then projected onto :math:`J_t \tau_t = b_t` by the least-norm correction
    :math:`\tau_t \leftarrow \tau_t - J_t^+ (J_t \tau_t - b_t)`."""
    T, n = problem.n_samples, problem.n_forces
    t = np.arange(T, dtype=float)
    F = np.empty((T, n))
    for k in range(n):
        F[:, k] = np.interp(t, samples, coarse[:, k])
    # J_t^+ = C2-like: the least-norm force of the residual, from the null-space split
    res = np.einsum("tin,tn->ti", problem.J, F) - problem.b
    JJt = np.einsum("tin,tjn->tij", problem.J, problem.J)
    F -= np.einsum("tin,ti->tn", problem.J, np.linalg.solve(JJt, res[..., None])[..., 0])
    return F


def solve_coarse(problem: AllocationProblem, w: float, stride: int,
                 settings: Settings | None = None) -> Allocation:
    """Fine forces from the coarse relaxation at ``stride``, with their certified gap.

    Returns an :class:`Allocation` with ``status`` ``OPTIMAL`` when the gap is within
    ``settings.gap_tol``, else ``INACCURATE``; the certificate's bound is the coarse problem's
    dual bound, valid for the fine problem.
    """
    settings = Settings() if settings is None else settings
    t0 = time.perf_counter()
    if stride <= 1:
        return _exact_stage1(problem, w, settings, t0)
    coarse, idx = coarse_problem(problem, stride)
    build = time.perf_counter() - t0
    # the coarse gap is a small part of the target
    inner = Settings(**{**settings.__dict__, "gap_tol": settings.gap_tol / 10})
    res = solve_stage(coarse, TrajectoryObjective("penalty", w / stride), 1, "ipm", inner)
    if res.forces is None:
        raise _infeasible(problem)
    bound = res.lower_bound()
    F = interpolate_forces(problem, idx, res.forces)
    return _certified(problem, F, w, bound, settings, f"coarse relaxation, stride {stride}",
                      res.iterations, build, time.perf_counter() - t0 - build)


def _infeasible(problem: AllocationProblem) -> InfeasibleError:
    problem.check_bounds()  # raises with the first infeasible sample if the bounds alone fail
    return InfeasibleError("infeasible: the force bounds hold at every sample alone but not "
                           "together with the mutation bound")


def _exact_stage1(problem, w, settings, t0) -> Allocation:
    res = solve_stage(problem, TrajectoryObjective("penalty", w), 1, "ipm", settings)
    if res.forces is None:
        raise _infeasible(problem)
    return _certified(problem, res.forces, w, res.lower_bound(), settings,
                      "ipm dual (stage 1)", res.iterations, res.build_time,
                      time.perf_counter() - t0 - res.build_time)


def _certified(problem, F, w, bound, settings, source, iterations, build, solve) -> Allocation:
    fs = problem.force_scale
    excess = max(problem.bound_violation(F), problem.mutation_violation(F))
    V = float(penalty_values(F, w).max())
    if bound is None or not np.isfinite(bound):
        bound = -np.inf
    gap = (V - bound) / max(abs(V), 1.0)
    status = Status.OPTIMAL if gap <= settings.gap_tol else Status.INACCURATE
    if not excess <= settings.gap_tol * fs:
        status = Status.INACCURATE
        gap = np.inf  # not feasible: no certificate
    _log.info("%s: V=%.6f bound=%.6f gap=%.2e (%d IPM iterations)", source, V, bound, gap,
              iterations)
    cert = Certificate(V, float(bound), float(max(gap, 0.0)), source)
    return Allocation(F, "penalty", "ipm", status, w, "trajectory", V, cert, solve, build,
                      info={"iterations": iterations, "limit_excess": excess})


def solve_to_gap(problem: AllocationProblem, w: float, gap: float,
                 settings: Settings | None = None) -> Allocation:
    """Forces with a certified gap at most ``gap``: coarse relaxations, stride halved until the
    gap holds (stride 1: the exact stage 1 stopped at ``gap``).

    The first stride is ``ceil(T / settings.coarse_samples)``.

    Raises
    ------
    NotOptimalError
        No stride, down to the exact stage, certifies ``gap``.
    """
    settings = Settings() if settings is None else settings
    target = Settings(**{**settings.__dict__, "gap_tol": gap})
    stride = max(1, math.ceil(problem.n_samples / settings.coarse_samples))
    t0 = time.perf_counter()
    while True:
        a = solve_coarse(problem, w, stride, target)
        _log.info("stride %d: certified gap %.2e (target %.1e)", stride, a.gap, gap)
        if a.status == Status.OPTIMAL:
            elapsed = time.perf_counter() - t0
            info = {**a.info, "stride": stride}
            return Allocation(a.forces, a.method, a.solver, a.status, a.w, a.horizon,
                              a.objective, a.certificate, elapsed - a.build_time,
                              a.build_time, info=info)
        if stride == 1:
            raise NotOptimalError("ipm", f"certified gap {a.gap:.2e} exceeds the target "
                                  f"{gap:g} at stride 1")
        stride = max(1, stride // 2)
