r"""Whole-trajectory allocation LPs in block-banded ("staged") form.

With the null-space split :math:`\tau_t = C_{2,t} + C_{1,t} x_t` (``problem.least_norm``,
``problem.null_basis``) the dynamics hold exactly and the trajectory LPs (docs/methods.md)
couple a sample only to its predecessor and to one optional global scalar ``s``:

.. math::
    \min_{y, s}\; \sum_t c_t^\top y_t + c_{glob}\, s \quad\text{s.t.}\quad
    G_t y_t + F_t y_{t-1} + g_t s \le e_t \quad (t = 0, \dots, T-1,\; F_0 = 0).

Everything is in scaled units: forces are divided by ``problem.force_scale`` (so the solver
sees O(1) numbers); :attr:`StagedLP.objective_scale` converts the objective back to N.

Per-sample variables ``y_t = (x_t, h_t[, u_t])`` with ``x_t`` in :math:`R^m` (``m = n - 6``),
``h_t`` the peak-force epigraph and ``u_t`` the mutation epigraph (penalty form, ``w > 0``).

The LP type is :mod:`.staged_lp`, its builders :mod:`.trajectory_lps`; this module gathers them
with the maps from a solution back to forces, multipliers and a valid bound.
"""

from __future__ import annotations

import numpy as np

from ..bound import Multipliers, trajectory_bound
from ..problem import AllocationProblem
from .staged_lp import ROLES, LegStructure, StagedLP, TrajectoryForm
from .trajectory_lps import build_constrained_trajectory, build_penalty_trajectory

__all__ = [
    "LegStructure",
    "TrajectoryForm",
    "StagedLP",
    "build_penalty_trajectory",
    "build_constrained_trajectory",
    "staged_forces",
    "staged_multipliers",
    "trajectory_dual_bound",
    "ROLES",
]


def staged_forces(problem: AllocationProblem, slp: StagedLP, y: np.ndarray) -> np.ndarray:
    r"""Forces :math:`\tau_t = C_{2,t} + C_{1,t} x_t` from a solution ``y`` (T, p).

    Returns ``(T, n)`` [N]; the dynamics hold to rounding by construction.
    """
    y = np.asarray(y, dtype=float)
    x = y[:, : slp.n_null]
    return problem.least_norm + slp.force_scale * np.einsum("tnm,tm->tn", problem.null_basis, x)


def staged_multipliers(problem: AllocationProblem, slp: StagedLP,
                       lam: np.ndarray) -> Multipliers:
    """Force-space weights (:class:`~allocator.bound.Multipliers`) of row multipliers ``lam``
    (T, r) of a leg-structured :class:`StagedLP`, sorted by row role (:data:`ROLES`).

    Negative entries of ``lam`` are clipped at 0 (the rows are inequalities).
    """
    legs = slp.legs
    roles = None if slp.form is None else slp.form.roles
    if legs is None or roles is None:
        raise ValueError("the StagedLP carries no leg structure")
    lam = np.maximum(np.asarray(lam, dtype=float), 0.0)
    T, n = problem.n_samples, problem.n_forces
    leg = np.asarray(legs.leg)
    out = {}
    for name, code in ROLES.items():
        sel = np.flatnonzero((roles == code) & (leg >= 0))
        if sel.size == 0:
            out[name] = None
            continue
        acc = np.zeros((T, n))
        vals = lam[:, sel] * legs.a[:, sel]
        for j, k in enumerate(leg[sel]):  # a few rows per leg and role: a loop over rows
            acc[:, k] += vals[:, j]
        out[name] = acc
    force = out.pop("force")
    return Multipliers(np.zeros((T, n)) if force is None else force, **out)


def trajectory_dual_bound(problem: AllocationProblem, slp: StagedLP, lam: np.ndarray,
                          cap: float | None = None,
                          price: float | np.ndarray | None = None) -> float:
    r"""A valid lower bound [N] from (any) row multipliers ``lam`` of ``slp``, by weak duality.

    Stage 1 (``cap=None``): on ``V`` (penalty form) or ``H`` (constrained form); stage 2: on
    :math:`\sum_t V_t` (or :math:`\sum_t H_t`) with every ``V_t <= cap`` [N]. See
    :func:`allocator.bound.trajectory_bound` (also for ``price`` [N]: ``V``, or ``V_t`` in
    stage 2, of the forces being certified); costs :math:`O(T n m)`.
    """
    mult = staged_multipliers(problem, slp, lam)
    f = slp.form
    return trajectory_bound(problem, f.kind, mult, w=f.w, max_mutation=f.K, cap=cap,
                            price=price)
