"""Seeded random allocation problems shaped like ours (smooth J_t, weight-like b_t)."""

from __future__ import annotations

import numpy as np

from allocator import AllocationProblem


def random_problem(T=12, n=12, seed=0, **limits) -> AllocationProblem:
    """``J_t = J0 + sin(0.3 t) J1 + cos(0.3 t) J2`` (full row rank) and smooth ``b_t`` [N]."""
    rng = np.random.default_rng(seed)
    J0 = rng.normal(size=(6, n))
    J1, J2 = 0.2 * rng.normal(size=(2, 6, n))
    t = np.arange(T)
    J = J0 + np.sin(0.3 * t)[:, None, None] * J1 + np.cos(0.3 * t)[:, None, None] * J2
    b0 = np.array([0.0, 0.0, 1e4, 0.0, 0.0, 0.0])
    b = b0 + 300.0 * np.sin(0.2 * t[:, None] + rng.uniform(0, 6, 6)) * rng.uniform(0.5, 1, 6)
    return AllocationProblem(J, b, **limits)
