"""Per-sample methods: least norm (closed form) and the step horizon (one LP per sample)."""

from __future__ import annotations

import time

import numpy as np

from .errors import InfeasibleError, InvalidProblemError
from .metrics import penalty_values
from .problem import AllocationProblem, least_norm_solution
from .result import Allocation, Certificate, Status
from .settings import Settings
from .step import DEFAULT_SAMPLE_BACKEND, SAMPLE_BACKENDS, StepAllocator
from .verification import verify

__all__ = ["least_norm_allocation", "step_allocation"]


def least_norm_allocation(problem: AllocationProblem, settings: Settings) -> Allocation:
    """Moore--Penrose forces ``tau_t = J_t^+ b_t``, the unique minimisers of ``|tau_t|_2``.

    Without bounds this is closed form; certified with gap 0. (With bounds the caller solves
    the ``sq2``/``sum`` member of the family instead.)
    """
    t0 = time.perf_counter()
    F = least_norm_solution(problem.J, problem.b)  # batched 6 x 6 solves, no SVD
    elapsed = time.perf_counter() - t0
    verify(problem, F, "svd", settings.gap_tol)
    obj = float(_row_norms(F).max())
    return Allocation(F, "least_norm", "svd", Status.OPTIMAL, 0.0, "step", obj,
                      Certificate(obj, obj, 0.0, "closed form J^+ b"), elapsed, 0.0,
                      {"note": "Moore-Penrose: the unique minimiser of |tau_t|_2"})


def _row_norms(F: np.ndarray) -> np.ndarray:
    """Euclidean norm of every row, scaled so that no square overflows."""
    scale = np.abs(F).max(axis=1)
    safe = np.where(scale > 0, scale, 1.0)
    return scale * np.sqrt(((F / safe[:, None]) ** 2).sum(axis=1))


def step_allocation(problem: AllocationProblem, w: float, solver: str | None,
                    settings: Settings, method: str) -> Allocation:
    """Greedy step horizon: at each sample ``min V_t`` given the previous sample's forces.

    ``w = 0`` is the per-sample min-max. Every sample's LP is certified by its multipliers;
    the result's gap is the worst sample's. The samples run through
    :meth:`StepAllocator.allocate_batch` (with the active set, the default, in one compiled
    loop); ``info`` counts the samples the active set left to DAQP (``fallbacks``).
    """
    solver = solver or DEFAULT_SAMPLE_BACKEND
    if solver not in SAMPLE_BACKENDS:
        raise InvalidProblemError("solver", f"unknown step-horizon solver {solver!r}; one of "
                                  f"{', '.join(SAMPLE_BACKENDS)}")
    T, _, n = problem.J.shape
    mm = problem.max_mutation
    if mm is not None and not np.all(mm == mm[0]):
        raise InvalidProblemError("max_mutation", "the step horizon takes one bound per leg "
                                  "(constant over time)")
    t0 = time.perf_counter()
    alloc = StepAllocator(n, w, max_mutation=None if mm is None else mm[0],
                          force_scale=problem.force_scale, backend=solver, tol=settings.gap_tol)
    try:
        batch = alloc.allocate_batch(problem.J, problem.b, problem.lower, problem.upper)
    except InfeasibleError as err:
        raise _explain_infeasible(problem, err.sample, err) from err
    F, bounds, gaps, iters = batch.forces, batch.bound, batch.gap, int(batch.iterations.sum())
    elapsed = time.perf_counter() - t0
    verify(problem, F, solver, settings.gap_tol)
    V_t = penalty_values(F, w)
    cert = Certificate(float(V_t.max()), float(bounds.max()), float(gaps.max()),
                       f"{solver} multipliers, per sample (gap = worst sample)")
    return Allocation(F, method, solver, Status.OPTIMAL, w, "step", float(V_t.max()), cert,
                      elapsed, 0.0, {"iterations": iters, "sample_gaps": gaps,
                                     "sample_bounds": bounds, "fallbacks": alloc.fallbacks})


def _explain_infeasible(problem, t, err) -> InfeasibleError:
    problem.check_bounds()  # raises with the first infeasible sample if the bounds alone fail
    if t == 0:
        return InfeasibleError(str(err), sample=0, violation=err.violation)
    return InfeasibleError(f"sample {t + 1}: no force satisfies the dynamics, the bounds and "
                           f"the per-leg mutation bound after the forces chosen at sample {t} "
                           f"(the step horizon does not look ahead; the trajectory horizon "
                           f"may find forces)", sample=t)
