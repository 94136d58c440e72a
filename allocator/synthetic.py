"""Seeded synthetic allocation problems, for tests, benchmarks and trying the allocator out.

They are shaped like a parallel manipulator's: ``J_t`` varies smoothly and periodically along
the trajectory with unit-norm columns (like leg directions), ``b_t`` is a weight plus a smooth
wrench. The same ``seed`` gives the same problem on every machine.
"""

from __future__ import annotations

import numpy as np

from .problem import AllocationProblem

__all__ = ["synthetic_problem"]


def synthetic_problem(T: int, n: int, seed: int = 0, *, variation: float = 0.3,
                      weight: float = 1e4, wrench: float = 1e3, limits: bool = False,
                      **bounds) -> AllocationProblem:
    """A random full-row-rank problem ``J_t tau_t = b_t`` over ``T`` samples and ``n`` forces.

    ``J_t = J0 + sin(th_t) J1 + cos(th_t) J2`` over one period ``th`` in ``[0, 2 pi)``,
    columns normalised; ``J0`` standard normal, ``J1, J2`` scaled by ``variation``.
    ``b_t = wrench * sin(th_t + k)`` in component ``k`` plus ``weight`` [N] along z.

    Parameters
    ----------
    T, n : int
        Samples and forces (``n > 6`` for redundancy).
    seed : int
    variation, weight, wrench : float
    limits : bool
        Add force bounds at 1.05 times the least-norm peak of each force (one of them, force 1,
        one-sided) and a mutation bound of 1.5 times its largest least-norm step plus 1 N:
        feasible, and active along the trajectory.
    **bounds
        ``lower``, ``upper``, ``max_mutation`` passed to :class:`AllocationProblem`.

    Returns
    -------
    AllocationProblem
        ``J: (T, 6, n)``, ``b: (T, 6)`` [N, N·m].
    """
    rng = np.random.default_rng(seed)
    J0, J1, J2 = (s * rng.standard_normal((6, n)) for s in (1.0, variation, variation))
    th = np.linspace(0.0, 2.0 * np.pi, T, endpoint=False)
    J = J0 + np.sin(th)[:, None, None] * J1 + np.cos(th)[:, None, None] * J2
    J /= np.linalg.norm(J, axis=1, keepdims=True)
    b = wrench * np.stack([np.sin(th + k) for k in range(6)], axis=1)
    b[:, 2] += weight
    if not limits:
        return AllocationProblem(J, b, **bounds)
    free = AllocationProblem(J, b)
    peak = np.abs(free.least_norm).max(axis=0)
    lower, upper = -1.05 * peak, 1.05 * peak
    lower[1] = -np.inf  # one force with a one-sided bound
    step = np.abs(np.diff(free.least_norm, axis=0)).max(axis=0)
    return AllocationProblem(J, b, lower=lower, upper=upper, max_mutation=1.5 * step + 1.0)
