"""Memory and thread policy of the whole-trajectory solve: may the two stages run at once?"""

from __future__ import annotations

import os

from threadpoolctl import ThreadpoolController

from .problem import AllocationProblem
from .settings import Settings

__all__ = ["stage_memory", "physical_memory", "parallel_fits", "blas_controller"]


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
