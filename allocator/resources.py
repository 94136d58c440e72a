"""Memory and thread policy: the estimated peak memory of a solve, checked before it starts,
and whether the two stages of a whole-trajectory solve may run at once."""

from __future__ import annotations

import os

from threadpoolctl import ThreadpoolController

from .errors import MemoryLimitError
from .problem import AllocationProblem
from .settings import Settings

__all__ = ["stage_memory", "physical_memory", "parallel_fits", "blas_controller",
           "allocation_memory", "check_allocation_memory"]

_F = 8.0  # bytes per float
_DIRECT_FLOATS_PER_LEG_SAMPLE = 200.0
"""Upper estimate of a general sparse LP or QP solver's memory per leg and sample (the direct
trajectory LP's or the family's nonzeros and their factorisation)."""


def stage_memory(problem: AllocationProblem) -> float:
    """Estimated peak memory [bytes] of one banded-IPM stage.

    Per sample about ``8 p^2`` floats of normal-matrix blocks and factors, ``3 n m`` of
    null-space bases and ``30 r`` of row vectors (``n`` legs, ``m = n - 6``, ``p = m + 2``
    variables, ``r ~ (4 + bounds) n + 2`` rows). ``mcpm bench growth`` reports the measured
    peak beside it.
    """
    n, T = problem.n_forces, problem.n_samples
    m = n - 6
    p = m + 2
    r = (4 + sum(lim is not None for lim in (problem.lower, problem.upper))) * n + 2
    return 8.0 * T * (8 * p * p + 3 * n * m + 30 * r)


def physical_memory() -> float | None:
    """Physical memory of the machine [bytes], or ``None`` where it is not reported."""
    try:
        return float(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))
    except (AttributeError, ValueError, OSError):  # not POSIX, or not reported
        return None


def parallel_fits(problem: AllocationProblem, settings: Settings) -> bool:
    """Whether twice the stage memory fits in ``settings.parallel_memory_fraction`` of RAM."""
    total = physical_memory() or 8e9
    return 2.0 * stage_memory(problem) <= settings.parallel_memory_fraction * total


def blas_controller() -> ThreadpoolController:
    """The process's BLAS/OpenMP thread pools, scipy's BLAS included.

    numba's compiled kernels load ``scipy.linalg.cython_blas`` when they first run; it is
    loaded here first so that a limit set before the solve covers its pool too.
    """
    import scipy.linalg.cython_blas  # noqa: F401

    return ThreadpoolController()


def _problem_memory(problem: AllocationProblem, split: bool) -> float:
    """``J``, ``b``, the least-norm and the returned forces and their metrics; with ``split``
    the null-space split as well (an SVD per sample: ``V^T`` and the bases, ``2 T n^2``)."""
    T, n = problem.n_samples, problem.n_forces
    out = _F * T * n * 12
    if split:
        out += _F * T * n * n * 2
    return out


def allocation_memory(problem: AllocationProblem, method: str, horizon: str = "step",
                      solver: str | None = None, settings: Settings | None = None, *,
                      gap: float | None = None, optimizer: str = "exact") -> float:
    """Estimated peak memory [bytes] of ``allocate(problem, method, ...)`` with these arguments.

    Per-sample methods: the problem's arrays and one sample's dense LP (the DAQP model,
    ``O(n^2)``). Whole trajectory with the banded IPM: the null-space split and one or two
    stages (:func:`stage_memory`; two when they run at once); with a target gap, the coarse
    problems' stages instead. General sparse solvers and the family: an upper estimate per
    leg and sample.
    """
    settings = Settings() if settings is None else settings
    T, n = problem.n_samples, problem.n_forces
    trajectory = method == "constrained" or (method == "penalty" and horizon == "trajectory")
    if optimizer == "pso" or (method in ("minmax", "penalty") and not trajectory):
        return _problem_memory(problem, False) + _F * 3 * (5 * n + 8) * (n + 2)
    if method == "least_norm" and not (problem.has_bounds or problem.max_mutation is not None):
        return _problem_memory(problem, False)
    if trajectory and solver in (None, "ipm"):
        if gap is not None:
            Tc = min(T, settings.coarse_samples)
            return _problem_memory(problem, False) + 2 * stage_memory(problem) * Tc / max(T, 1)
        stages = 2 if settings.parallel_stages and parallel_fits(problem, settings) else 1
        return _problem_memory(problem, True) + stages * stage_memory(problem)
    return _problem_memory(problem, False) + _F * _DIRECT_FLOATS_PER_LEG_SAMPLE * T * n


def check_allocation_memory(problem: AllocationProblem, method: str, horizon: str = "step",
                            solver: str | None = None, settings: Settings | None = None, *,
                            gap: float | None = None, optimizer: str = "exact") -> float:
    """:func:`allocation_memory`, refused with :class:`MemoryLimitError` above
    ``settings.memory_limit`` (default: the machine's physical memory). Returns the estimate."""
    settings = Settings() if settings is None else settings
    estimate = allocation_memory(problem, method, horizon, solver, settings, gap=gap,
                                 optimizer=optimizer)
    limit = settings.memory_limit if settings.memory_limit is not None else physical_memory()
    if limit is not None and estimate > limit:
        raise MemoryLimitError(estimate, limit, f"method={method!r}, horizon={horizon!r}, "
                               f"{problem.n_samples} samples, {problem.n_forces} legs")
    return estimate
