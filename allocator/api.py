r"""``allocate``: every allocation method behind one entry point.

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
``family``      see :func:`allocator.family_solve.solve_family`         cvxpy / qpsolvers
=============== ======================================================= ==================

Every result is verified from the returned forces (dynamics residual, bounds, mutation) and
carries a :class:`~allocator.result.Certificate` (dual bound and relative gap). A gap above
``settings.gap_tol`` (default ``1e-7``) or a backend status short of optimal raises
:class:`~allocator.errors.NotOptimalError`. The definitions are in ``docs/conventions.md``,
the formulations in ``docs/methods.md``.
"""

from __future__ import annotations

import numpy as np

from .errors import InvalidProblemError
from .family_solve import solve_family
from .per_sample import least_norm_allocation, step_allocation
from .problem import AllocationProblem
from .result import Allocation
from .settings import Settings
from .stage import TrajectoryObjective
from .two_stage import solve_trajectory

__all__ = ["allocate", "METHODS"]

METHODS = ("least_norm", "minmax", "penalty", "constrained", "family")
_ALIASES = {"mp": "least_norm", "moore_penrose": "least_norm"}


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
             optimizer: str = "exact", seed: int = 0, pso_options=None,
             settings: Settings | None = None, progress: bool | None = None,
             **family) -> Allocation:
    """Allocate leg forces along a trajectory.

    Parameters
    ----------
    problem : AllocationProblem
        ``J: (T, 6, n)`` [m/m, m/rad], ``b: (T, 6)`` [N, N·m] and optional limits.
    method : {"least_norm", "mp", "minmax", "penalty", "constrained", "family"}
    w : float
        Penalty coefficient (``penalty``, ``family``), ``>= 0``.
    horizon : {"step", "trajectory"}
        For ``penalty``: greedy sample by sample, or the whole trajectory.
    max_mutation : float [N]
        ``K`` for ``constrained`` (``> 0``).
    solver : str, optional
        Step horizon: ``"daqp"`` (default), ``"highs"``, ``"clarabel"``; trajectory horizon:
        ``"ipm"`` (default; block-banded interior point), ``"clarabel"``, ``"highs"``,
        ``"linprog"``; family: a cvxpy solver name or a lower-case qpsolvers name.
    optimizer : {"exact", "pso"}
        ``"pso"`` runs the paper's particle swarm (penalty, horizon step only).
    seed, pso_options
        For ``optimizer="pso"``.
    settings : Settings, optional
        Tolerances, iteration limits and policies of the exact solvers (default
        ``Settings()``).
    progress : bool, optional
        Show progress bars on stderr (default: when stderr is a terminal): the PSO's samples,
        or, for the trajectory horizon with ``"ipm"``, each stage's interior-point iterations
        with their relative gap.
    **family
        ``aggregate``, ``force_norm``, ``mutation_norm`` for ``method="family"``.

    Returns
    -------
    Allocation

    Raises
    ------
    InvalidProblemError
        An argument is invalid; its name is the error's ``argument``.
    InfeasibleError
        No forces satisfy the dynamics and the limits.
    NotOptimalError
        The solver stopped short of a certified optimum.
    """
    if not isinstance(problem, AllocationProblem):
        raise InvalidProblemError("problem", "expected an AllocationProblem")
    if settings is None:
        settings = Settings()
    elif not isinstance(settings, Settings):
        raise InvalidProblemError("settings", "expected an allocator.Settings")
    method = _ALIASES.get(method, method)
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
        if problem.has_bounds or problem.max_mutation is not None:
            res = solve_family(problem, w=0.0, solver=solver or "osqp", aggregate="sum",
                               force_norm="sq2", mutation_norm="sq2", settings=settings)
            return Allocation(**{**res.__dict__, "method": "least_norm"})
        return least_norm_allocation(problem, settings)
    if method == "minmax":
        return step_allocation(problem, 0.0, solver, settings, "minmax")
    if method == "penalty":
        if horizon == "step":
            return step_allocation(problem, w, solver, settings, "penalty")
        return solve_trajectory(problem, TrajectoryObjective("penalty", w=w),
                                solver or "ipm", settings, progress)
    if method == "constrained":
        if max_mutation is None:
            raise InvalidProblemError("max_mutation", "method='constrained' needs K > 0")
        objective = TrajectoryObjective("constrained", max_mutation=_check_K(max_mutation))
        return solve_trajectory(problem, objective, solver or "ipm", settings, progress)
    return solve_family(problem, w=w, solver=solver, settings=settings, **family)
