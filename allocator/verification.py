"""Verification of returned forces: residuals recomputed from the forces, never trusted."""

from __future__ import annotations

import numpy as np

from .errors import NotOptimalError, SolverError
from .problem import AllocationProblem

__all__ = ["verify"]


def verify(problem: AllocationProblem, forces: np.ndarray, solver: str, tol: float = 1e-7) -> None:
    """Raise unless ``forces`` (T, n) [N] satisfy ``problem`` to ``tol`` (relative).

    The dynamics residual ``max_t |J_t tau_t - b_t|`` is relative to ``max |b|``; bound and
    mutation violations are relative to the problem's force scale.

    Raises
    ------
    SolverError
        The forces are not finite.
    NotOptimalError
        A residual exceeds ``tol``; the message names the worst sample or limit.
    """
    if not np.isfinite(forces).all():
        raise SolverError(solver, "returned non-finite forces")
    r = problem.dynamics_residual(forces)
    scale = max(float(np.abs(problem.b).max()), 1.0)
    if r.max() > tol * scale:
        t = int(np.argmax(r))
        raise NotOptimalError(solver, f"dynamics residual {r.max():.3g} at sample {t + 1} exceeds "
                              f"{tol:g} relative")
    fs = problem.force_scale
    bv = problem.bound_violation(forces)
    mv = problem.mutation_violation(forces)
    if bv > tol * fs or mv > tol * fs:
        raise NotOptimalError(solver, f"limits violated by {max(bv, mv):.3g} N (bounds {bv:.3g},"
                              f" mutation {mv:.3g})")
