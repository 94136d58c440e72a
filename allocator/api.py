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

``"mp"`` and ``"moore_penrose"`` are other names of ``least_norm`` (:data:`ALIASES`).

``w`` and ``K`` are per sample: ``U_t`` is the change of a force over one sample period. With
the problem's ``sample_period`` ``dt`` [s] known they can be given per second instead,
``w_rate = w dt`` [N per N/s] and ``max_rate = K / dt`` [N/s], so that the same numbers mean
the same machine behaviour at any sampling rate; the result states both (``docs/conventions.md``,
"Per-sample values and rates").

Every result is verified from the returned forces (dynamics residual, bounds, mutation) and
carries a :class:`~allocator.result.Certificate` (dual bound and relative gap). A gap above
``settings.gap_tol`` (default ``1e-7``) or a backend status short of optimal raises
:class:`~allocator.errors.NotOptimalError`. The definitions are in ``docs/conventions.md``,
the formulations in ``docs/methods.md``.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from .errors import InvalidProblemError
from .per_sample import least_norm_allocation, step_allocation
from .problem import AllocationProblem
from .resources import check_allocation_memory
from .result import Allocation
from .settings import TRAJECTORY_SOLVERS, Settings

# The family (cvxpy, scipy.sparse) and the whole-trajectory solve (numba kernels) are imported
# when a call needs them, so that a process that never uses them does not pay for the imports.



def _family():
    from . import family_solve

    return family_solve


def _trajectory(problem, kind: str, solver, settings, progress, **objective) -> Allocation:
    from .stage import TrajectoryObjective
    from .two_stage import solve_trajectory

    return solve_trajectory(problem, TrajectoryObjective(kind, **objective), solver, settings,
                            progress)

__all__ = ["allocate", "METHODS", "ALIASES", "W_MAX"]

METHODS = ("least_norm", "minmax", "penalty", "constrained", "family")
ALIASES = {"mp": "least_norm", "moore_penrose": "least_norm"}
"""Other names :func:`allocate` accepts for a method."""
W_MAX = 1e5
"""Largest penalty coefficient. Beyond it the peak force ``H`` is a share of ``V = H + w U``
below what the certificates resolve: the whole-trajectory stage 2 and the per-sample
multipliers of HiGHS miss the gap tolerance. To bound the mutation, use
``method="constrained"``."""
K_MAX_SCALE = 1e12
"""Largest ``max_mutation`` of the constrained form, in units of the problem's force scale."""
_PER_SAMPLE = ("least_norm", "minmax")


def _method_names() -> str:
    """Every accepted method name, aliases included, for messages."""
    alias = {m: [a for a, t in ALIASES.items() if t == m] for m in METHODS}
    return ", ".join(m + (f" (also {', '.join(alias[m])})" if alias[m] else "")
                     for m in METHODS)


def _check_method(method) -> str:
    """The canonical method name; raises naming every accepted one."""
    name = ALIASES.get(method, method) if isinstance(method, str) else None
    if name not in METHODS:
        raise InvalidProblemError("method", f"unknown {method!r}; one of {_method_names()}")
    return name


def _check_w(w) -> float:
    try:
        w = float(w)
    except (TypeError, ValueError) as err:
        raise InvalidProblemError("w", f"must be a number, got {w!r}") from err
    if not np.isfinite(w) or w < 0:
        raise InvalidProblemError("w", f"must be finite and >= 0, got {w}")
    if w > W_MAX:
        raise InvalidProblemError("w", f"must be <= {W_MAX:g}, got {w:g}: beyond it the peak "
                                  f"force falls below the solvers' tolerance in V = H + w U "
                                  f"(method='constrained' bounds the mutation)")
    return w


def _check_K(K, problem: AllocationProblem, name: str = "max_mutation",
             origin: str = "") -> float:
    """``K`` [N per sample] checked; errors name ``name`` and add ``origin`` (how ``K`` was
    obtained from a rate)."""
    try:
        K = float(K)
    except (TypeError, ValueError) as err:
        raise InvalidProblemError(name, f"must be a number, got {K!r}") from err
    if not (K > 0) or np.isnan(K):
        raise InvalidProblemError(name, f"K{origin} must be > 0, got {K}")
    limit = K_MAX_SCALE * problem.force_scale
    if K > limit:
        free = 2.0 * float(np.abs(problem.least_norm).max())
        raise InvalidProblemError(name, f"K{origin} = {K:g} N exceeds {limit:.3g} N "
                                  f"({K_MAX_SCALE:g} times the force scale); any K >= "
                                  f"{free:.6g} N (twice the peak least-norm force) already "
                                  f"leaves the forces unconstrained")
    return K


def _check_rate(name: str, value, positive: bool) -> float:
    """A rate argument as a finite float, ``> 0`` (``positive``) or ``>= 0``."""
    if isinstance(value, bool):
        raise InvalidProblemError(name, f"must be a number, got {value!r}")
    try:
        value = float(value)
    except (TypeError, ValueError) as err:
        raise InvalidProblemError(name, f"must be a number, got {value!r}") from err
    if not np.isfinite(value) or (value <= 0 if positive else value < 0):
        raise InvalidProblemError(name, f"must be finite and {'>' if positive else '>='} 0, "
                                  f"got {value}")
    return value


def _sample_period(problem: AllocationProblem, name: str) -> float:
    """The problem's sample period; raises naming ``name`` when it is unknown."""
    if problem.sample_period is None:
        raise InvalidProblemError(name, "a rate needs the sample period: give "
                                  "AllocationProblem(..., sample_period=dt) [s] "
                                  "(allocator.problem.uniform_sample_period(t) computes it "
                                  "from uniformly spaced times)")
    return problem.sample_period


def _from_rates(problem: AllocationProblem, method: str, w, w_rate, max_mutation, max_rate):
    """``(w, w_rate, max_mutation, max_rate)`` with the per-sample values of the rates
    given: ``w = w_rate / dt``, ``K = max_rate * dt``. Raises naming a rate given with its
    per-sample value, to a method it does not apply to, or without a sample period."""
    if w_rate is not None:
        if w is not None:
            raise InvalidProblemError("w_rate", "give w (per sample) or w_rate (per second), "
                                      "not both")
        if method not in ("penalty", "family"):
            raise InvalidProblemError("w_rate", f"applies to method='penalty' or 'family', "
                                      f"not {method!r}")
        w_rate = _check_rate("w_rate", w_rate, positive=False)
        dt = _sample_period(problem, "w_rate")
        w = w_rate / dt
        if w > W_MAX:
            raise InvalidProblemError("w_rate", f"w_rate = {w_rate:g} N per N/s at the sample "
                                      f"period {dt:g} s is w = {w:g} per sample, above "
                                      f"{W_MAX:g}: beyond it the peak force falls below the "
                                      f"solvers' tolerance in V = H + w U (method="
                                      f"'constrained' bounds the mutation)")
    if max_rate is not None:
        if max_mutation is not None:
            raise InvalidProblemError("max_rate", "give max_mutation (per sample) or max_rate "
                                      "(per second), not both")
        if method != "constrained":
            raise InvalidProblemError("max_rate", f"applies to method='constrained', not "
                                      f"{method!r}")
        max_rate = _check_rate("max_rate", max_rate, positive=True)
        dt = _sample_period(problem, "max_rate")
        max_mutation = _check_K(max_rate * dt, problem, "max_rate",
                                f" = max_rate * sample period = {max_rate:g} N/s * {dt:g} s")
    return w, w_rate, max_mutation, max_rate


def _stated(res: Allocation, problem: AllocationProblem, method: str, w: float, w_rate,
            max_mutation, max_rate) -> Allocation:
    """``res`` with the sample period and the per-sample values and rates it was solved
    with."""
    dt = problem.sample_period
    changes = {"sample_period": dt}
    if method in ("penalty", "family"):
        changes["w_rate"] = w_rate if w_rate is not None else (None if dt is None else w * dt)
    if method == "constrained":
        changes["max_mutation"] = max_mutation
        changes["max_rate"] = (max_rate if max_rate is not None else
                               None if dt is None else max_mutation / dt)
    return dataclasses.replace(res, **changes)


def _check_seed(seed) -> int:
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise InvalidProblemError("seed", f"must be an integer >= 0, got {seed!r}")
    return int(seed)


def _check_applicable(method: str, w: float, horizon: str, max_mutation, solver, optimizer,
                      seed, pso_options, settings, family: dict) -> None:
    """Raise :class:`InvalidProblemError` naming an argument given to a method it does not
    apply to (no argument is silently ignored)."""
    if family and method != "family":
        raise InvalidProblemError(next(iter(family)), "only valid with method='family'")
    if w != 0 and method not in ("penalty", "family"):
        raise InvalidProblemError("w", f"applies to method='penalty' or 'family', not "
                                  f"{method!r}")
    if horizon == "trajectory" and method in _PER_SAMPLE:
        raise InvalidProblemError("horizon", f"'trajectory' applies to method='penalty' "
                                  f"({method!r} is solved per sample)")
    if max_mutation is not None and method != "constrained":
        raise InvalidProblemError("max_mutation", f"applies to method='constrained', not "
                                  f"{method!r} (a per-leg bound goes into "
                                  f"AllocationProblem(max_mutation=...))")
    if optimizer == "pso":
        if method != "penalty" or horizon != "step":
            raise InvalidProblemError("optimizer", "PSO is available for method='penalty' "
                                      "with horizon='step' (as the paper runs it)")
        for name, value in (("solver", solver), ("settings", settings)):
            if value is not None:
                raise InvalidProblemError(name, "applies to the exact solvers, not "
                                          "optimizer='pso'")
        return
    for name, value in (("seed", seed), ("pso_options", pso_options)):
        if value is not None:
            raise InvalidProblemError(name, "applies to optimizer='pso' only")


def _trajectory_solver(solver) -> str:
    """The trajectory-horizon solver (default ``"ipm"``); raises listing the valid names."""
    if solver is None:
        return "ipm"
    if solver not in TRAJECTORY_SOLVERS:
        raise InvalidProblemError("solver", f"unknown trajectory solver {solver!r}; one of "
                                  f"{', '.join(TRAJECTORY_SOLVERS)}")
    return solver


def _least_norm(problem: AllocationProblem, solver, settings: Settings) -> Allocation:
    """Closed form without limits (``solver`` ``None`` or ``"svd"``); with limits, or with a
    QP solver named, the ``sq2``/``sum`` member of the family."""
    limited = problem.has_bounds or problem.max_mutation is not None
    if solver in (None, "svd") and not limited:
        return least_norm_allocation(problem, settings)
    if solver == "svd" or (solver is not None and not isinstance(solver, str)):
        raise InvalidProblemError("solver", f"{solver!r} cannot take bounds or a mutation "
                                  f"bound; with them one of "
                                  f"{', '.join(_family().family_solvers(qp=True))}")
    if solver is not None:
        try:
            _family().check_solver(solver, qp=True)
        except InvalidProblemError as err:
            raise InvalidProblemError("solver", f"unknown solver {solver!r}; one of svd "
                                      f"(closed form, no limits), "
                                      f"{', '.join(_family().family_solvers(qp=True))}") from err
    problem.check_bounds()  # InfeasibleError naming the first sample
    res = _family().solve_family(problem, w=0.0, solver=solver or "osqp", aggregate="sum",
                                 force_norm="sq2", mutation_norm="sq2", settings=settings)
    return Allocation(**{**res.__dict__, "method": "least_norm"})


def _to_gap(problem, method, horizon, w, solver, settings, gap) -> Allocation:
    if method != "penalty" or horizon != "trajectory" or solver not in (None, "ipm"):
        raise InvalidProblemError("gap", "applies to method='penalty' with "
                                  "horizon='trajectory' and the banded IPM only")
    if isinstance(gap, bool) or not isinstance(gap, int | float) or \
            not settings.gap_tol <= gap < 1:
        raise InvalidProblemError("gap", f"must be a number in [{settings.gap_tol:g}, 1), "
                                  f"got {gap!r}")
    from .coarse import solve_to_gap

    return solve_to_gap(problem, w, float(gap), settings)


def allocate(problem: AllocationProblem, method: str = "penalty", *, w: float | None = None,
             w_rate: float | None = None, horizon: str = "step",
             max_mutation: float | None = None, max_rate: float | None = None,
             solver: str | None = None, optimizer: str = "exact", seed: int | None = None,
             pso_options=None, settings: Settings | None = None, progress: bool | None = None,
             gap: float | None = None, **family) -> Allocation:
    """Allocate leg forces along a trajectory.

    Every argument applies to some methods only; one given to a method it does not apply to
    raises :class:`InvalidProblemError` naming it (none is silently ignored).

    Parameters
    ----------
    problem : AllocationProblem
        ``J: (T, 6, n)`` [m/m, m/rad], ``b: (T, 6)`` [N, N·m] and optional limits.
    method : {"least_norm", "mp", "moore_penrose", "minmax", "penalty", "constrained", \
"family"}
        ``"mp"`` and ``"moore_penrose"`` are other names of ``"least_norm"``.
    w : float
        Penalty coefficient per sample (``penalty``, ``family``), ``0 <= w <=``
        :data:`W_MAX` (default 0).
    w_rate : float [N per N/s]
        The penalty coefficient per second instead of ``w`` (not both): ``w = w_rate / dt``
        with ``dt = problem.sample_period``, so that ``w U_t = w_rate U_t / dt`` weighs the
        mutation rate [N/s]. Needs a sample period.
    horizon : {"step", "trajectory"}
        For ``penalty``: greedy sample by sample, or the whole trajectory. ``"trajectory"``
        is refused for the per-sample methods ``least_norm`` and ``minmax``; ``constrained``
        and ``family`` always cover the whole trajectory.
    max_mutation : float [N]
        ``K`` per sample for ``constrained`` (``> 0``, at most :data:`K_MAX_SCALE` times the
        force scale); a per-leg bound for any method is ``AllocationProblem(max_mutation=...)``.
    max_rate : float [N/s]
        ``K`` per second instead of ``max_mutation`` (not both): ``K = max_rate * dt`` with
        ``dt = problem.sample_period``. Needs a sample period.
    solver : str, optional
        ``least_norm``: ``"svd"`` (default without limits; closed form) or a QP solver of
        :func:`~allocator.family_solve.family_solvers` (default ``"osqp"`` with limits);
        step horizon (``minmax``, ``penalty``): ``"daqp"`` (default), ``"highs"``,
        ``"clarabel"``; trajectory horizon (``penalty``, ``constrained``): ``"ipm"``
        (default; block-banded interior point), ``"clarabel"``, ``"highs"``, ``"linprog"``;
        ``family``: a cvxpy solver name or a lower-case qpsolvers name. Another name raises
        :class:`InvalidProblemError` listing the valid ones.
    optimizer : {"exact", "pso"}
        ``"pso"`` runs the paper's particle swarm (penalty, horizon step only).
    seed, pso_options
        For ``optimizer="pso"`` only (``seed``: an integer >= 0, default 0).
    settings : Settings, optional
        Tolerances, iteration limits and policies of the exact solvers (default
        ``Settings()``).
    progress : bool, optional
        Show progress bars on stderr (default: when stderr is a terminal with a usable size,
        :func:`allocator.progress.usable_terminal`) where there are
        any: the PSO's samples, or, for the trajectory horizon with ``"ipm"``, each stage's
        interior-point iterations with their relative gap.
    gap : float, optional
        ``penalty`` with horizon ``trajectory`` and the banded IPM: a target relative gap
        (``gap_tol <= gap < 1``) for long trajectories. Returns exactly feasible forces with a
        certified gap at most ``gap`` (stage 1 only, no tie-break), from coarse problems on
        every ``k``-th sample, their stride reduced until the gap holds
        (:mod:`allocator.coarse`; ``docs/methods.md`` gives what it costs).
    **family
        ``aggregate``, ``force_norm``, ``mutation_norm`` for ``method="family"``.

    Returns
    -------
    Allocation
        With the problem's ``sample_period`` and, where they apply, ``w`` and ``w_rate``, or
        ``max_mutation`` and ``max_rate`` (a rate is ``None`` without a sample period).

    Raises
    ------
    InvalidProblemError
        An argument is invalid or does not apply to the method, a rate is given with its
        per-sample value or without a sample period; its name is the error's ``argument``.
    InfeasibleError
        No forces satisfy the dynamics and the limits (the message names the first
        infeasible sample, counted from 1, when the bounds alone fail).
    NotOptimalError
        The solver stopped short of a certified optimum.
    """
    if not isinstance(problem, AllocationProblem):
        raise InvalidProblemError("problem", "expected an AllocationProblem")
    if settings is not None and not isinstance(settings, Settings):
        raise InvalidProblemError("settings", "expected an allocator.Settings")
    method = _check_method(method)
    if horizon not in ("step", "trajectory"):
        raise InvalidProblemError("horizon", f"must be 'step' or 'trajectory', got {horizon!r}")
    if optimizer not in ("exact", "pso"):
        raise InvalidProblemError("optimizer", f"must be 'exact' or 'pso', got {optimizer!r}")
    w, w_rate, max_mutation, max_rate = _from_rates(problem, method, w, w_rate, max_mutation,
                                                    max_rate)
    w = _check_w(0.0 if w is None else w)
    _check_applicable(method, w, horizon, max_mutation, solver, optimizer, seed, pso_options,
                      settings, family)
    if gap is not None and optimizer == "pso":
        raise InvalidProblemError("gap", "applies to the exact trajectory solve, not "
                                  "optimizer='pso'")
    if method == "constrained" and max_rate is None:
        if max_mutation is None:
            raise InvalidProblemError("max_mutation", "method='constrained' needs K > 0 "
                                      "(max_mutation per sample, or max_rate per second)")
        max_mutation = _check_K(max_mutation, problem)
    check_allocation_memory(problem, method, horizon, solver, settings, gap=gap,
                            optimizer=optimizer)  # MemoryLimitError before any large array
    res = _dispatch(problem, method, w, horizon, max_mutation, solver, optimizer, seed,
                    pso_options, settings, progress, gap, family)
    return _stated(res, problem, method, w, w_rate, max_mutation, max_rate)


def _dispatch(problem, method, w, horizon, max_mutation, solver, optimizer, seed, pso_options,
              settings, progress, gap, family) -> Allocation:
    """The solve of :func:`allocate` with its arguments checked."""
    if optimizer == "pso":
        from .pso import pso_penalty_step

        seed = 0 if seed is None else _check_seed(seed)
        return pso_penalty_step(problem, w, pso_options, seed=seed, progress=progress)
    settings = Settings() if settings is None else settings
    if gap is not None:
        return _to_gap(problem, method, horizon, w, solver, settings, gap)
    if method == "least_norm":
        return _least_norm(problem, solver, settings)
    if method == "minmax":
        return step_allocation(problem, 0.0, solver, settings, "minmax")
    if method == "penalty":
        if horizon == "step":
            return step_allocation(problem, w, solver, settings, "penalty")
        return _trajectory(problem, "penalty", _trajectory_solver(solver), settings, progress,
                           w=w)
    if method == "constrained":
        return _trajectory(problem, "constrained", _trajectory_solver(solver), settings,
                           progress, max_mutation=max_mutation)
    return _family().solve_family(problem, w=w, solver=solver, settings=settings, **family)
