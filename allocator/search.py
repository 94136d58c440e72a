"""Penalty-coefficient search of the paper's Section 4.2 (Steps 1-4), and its exact alternative.

The paper picks the penalty coefficient ``w`` of Eq. (26) by a linear scan: given the largest
tolerable force mutation ``K`` (Step 1), start at ``w = 0`` with step ``Δw`` (Step 2),
optimise the step-horizon penalty allocation for that ``w`` (Step 3, with PSO in the paper)
and, while its trajectory mutation ``U = max_t U_t`` exceeds ``K``, increase ``w`` by ``Δw``
(Step 4). The result is the first ``w`` of the grid ``0, Δw, 2Δw, ...`` with ``U(w) <= K``
and its peak force ``H(w)``. ``U(w)`` need not be monotone in ``w``, so the scan (not a
bisection) is what Step 4 prescribes and what is done here.

The question the scan answers indirectly -- the smallest peak force whose mutation stays
within ``K`` -- is a linear program of its own: minimise ``H`` subject to ``U_t <= K`` for
every sample (docs/conventions.md; mutation-constrained form, trajectory horizon). One solve gives
``H_constrained <= H(w)`` for every ``w`` that meets ``K``; both are reported.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass

from .errors import AllocationError, InfeasibleError, InvalidProblemError
from .problem import AllocationProblem
from .progress import run_progress
from .result import Allocation, Status

__all__ = ["WeightSearchError", "WeightSearchResult", "search_penalty_weight", "penalty_solver"]

log = logging.getLogger(__name__)

Solver = Callable[[AllocationProblem, float], Allocation]


class WeightSearchError(AllocationError):
    """No penalty coefficient on the grid up to ``w_max`` meets the mutation limit ``K``.

    Attributes
    ----------
    max_mutation : float
        The limit ``K`` [N].
    w_max : float
        Largest coefficient tried (or that would have been tried).
    history : tuple of (w, H, U)
        What the scan saw (empty when the exact constrained problem proved ``K`` unreachable
        before the scan).
    best_U : float or None
        Smallest trajectory mutation seen [N].
    """

    def __init__(
        self,
        message: str,
        max_mutation: float,
        w_max: float,
        history: tuple = (),
        best_U: float | None = None,
    ):
        self.max_mutation = max_mutation
        self.w_max = w_max
        self.history = history
        self.best_U = best_U
        super().__init__(message)


@dataclass(frozen=True)
class WeightSearchResult:
    """Outcome of :func:`search_penalty_weight`.

    Attributes
    ----------
    w : float
        First grid coefficient with ``U(w) <= K``.
    H, U : float [N]
        Trajectory peak force and mutation of the allocation at ``w``.
    max_mutation : float [N]
        The limit ``K``.
    dw : float
        Grid step ``Δw``.
    optimizer : str
        ``"exact"``, ``"pso"`` or ``"custom"``.
    n_optimizations : int
        Step-horizon allocations run by the scan (one per grid point visited).
    history : tuple of (w, H, U)
        Every grid point visited, in order.
    allocation : Allocation
        The allocation at ``w``.
    H_constrained, U_constrained : float or None [N]
        Peak force and mutation of the exact mutation-constrained optimum (``None`` when the
        comparison was not run).
    constrained : Allocation or None
        That allocation.
    elapsed : float [s]
        Wall time of the scan and the comparison.
    """

    w: float
    H: float
    U: float
    max_mutation: float
    dw: float
    optimizer: str
    n_optimizations: int
    history: tuple[tuple[float, float, float], ...]
    allocation: Allocation
    H_constrained: float | None = None
    U_constrained: float | None = None
    constrained: Allocation | None = None
    elapsed: float = 0.0

    @property
    def H_excess(self) -> float | None:
        """``H - H_constrained`` [N]: what the penalty route costs in peak force."""
        return None if self.H_constrained is None else self.H - self.H_constrained

    def to_dict(self) -> dict:
        """JSON-ready summary (no force arrays)."""
        return {
            "w": self.w,
            "H": self.H,
            "U": self.U,
            "max_mutation": self.max_mutation,
            "dw": self.dw,
            "optimizer": self.optimizer,
            "n_optimizations": self.n_optimizations,
            "history": [list(h) for h in self.history],
            "H_constrained": self.H_constrained,
            "U_constrained": self.U_constrained,
            "H_excess": self.H_excess,
            "elapsed": self.elapsed,
        }

    def summary(self) -> str:
        """A few lines of text."""
        lines = [
            f"max mutation K     {self.max_mutation:.6g} N",
            f"chosen w           {self.w:g} (grid step {self.dw:g}, optimizer {self.optimizer},"
            f" {self.n_optimizations} optimizations)",
            f"H (penalty, w)     {self.H:.4f} N",
            f"U (penalty, w)     {self.U:.4f} N",
        ]
        if self.H_constrained is not None:
            lines += [
                f"H (constrained)    {self.H_constrained:.4f} N",
                f"U (constrained)    {self.U_constrained:.4f} N",
                f"H excess           {self.H_excess:.4f} N "
                f"({100 * self.H_excess / self.H_constrained:.3f} %)",
            ]
        lines.append(f"time               {self.elapsed:.2f} s")
        return "\n".join(lines)


def penalty_solver(optimizer: str = "exact", pso_options=None, seed: int = 0) -> Solver:
    """The step-horizon penalty allocation ``(problem, w) -> Allocation`` of Step 3.

    Parameters
    ----------
    optimizer : {"exact", "pso"}
        ``"exact"``: ``allocator.allocate(problem, method="penalty", w=w, horizon="step")``;
        ``"pso"``: :func:`allocator.pso.pso_penalty_step` (same ``seed`` for every ``w``).
    pso_options : PSOOptions, optional
    seed : int
    """
    if optimizer == "exact":
        from .api import allocate

        return lambda problem, w: allocate(problem, method="penalty", w=w, horizon="step")
    if optimizer == "pso":
        from .pso import pso_penalty_step

        return lambda problem, w: pso_penalty_step(
            problem, w, pso_options, seed=seed, progress=False
        )
    raise InvalidProblemError("optimizer", f"expected 'exact' or 'pso', got {optimizer!r}")


def _grid(dw: float, w_max: float) -> list[float]:
    """``0, dw, 2 dw, ...`` up to ``w_max`` (products, not sums: no drift)."""
    count = math.floor(w_max / dw * (1 + 1e-12)) + 1
    return [k * dw for k in range(count)]


MAX_GRID = 1_000_000
"""Largest number of grid points ``w_max / dw + 1`` of a search."""


def _check_args(max_mutation: float, dw: float, w_max: float) -> None:
    if not (math.isfinite(max_mutation) and max_mutation > 0):
        raise InvalidProblemError("max_mutation", f"must be finite and > 0, got {max_mutation}")
    if not (math.isfinite(dw) and dw > 0):
        raise InvalidProblemError("dw", f"must be finite and > 0, got {dw}")
    if not (math.isfinite(w_max) and w_max >= 0):
        raise InvalidProblemError("w_max", f"must be finite and >= 0, got {w_max}")
    points = w_max / dw + 1
    if points > MAX_GRID:
        raise InvalidProblemError("dw", f"w_max / dw + 1 = {points:.4g} grid points exceed "
                                  f"{MAX_GRID:,}; take a larger step")


def _constrained(problem: AllocationProblem, K: float, w_max: float) -> Allocation:
    """The exact mutation-constrained optimum; :class:`WeightSearchError` if ``K`` is
    unreachable (then no ``w`` can meet it either)."""
    from .api import allocate

    message = (
        f"max mutation K = {K:g} N is below the least mutation any force history "
        f"achieves on this trajectory: no penalty coefficient can meet it"
    )
    try:
        alloc = allocate(problem, method="constrained", max_mutation=K)
    except InfeasibleError as err:
        raise WeightSearchError(message, K, w_max) from err
    if alloc.status is Status.INFEASIBLE:
        raise WeightSearchError(message, K, w_max)
    return alloc


def _scan(problem, K, grid, solve: Solver, shown) -> tuple[list, Allocation | None]:
    """Steps 3-4: allocations along ``grid`` until the first one with ``U <= K``; each grid
    point is a stage of ``shown`` (a display of :mod:`allocator.progress`)."""
    tol = 1e-9 * max(K, 1.0)
    history = []
    for w in grid:
        shown.stage(f"w = {w:g}")
        alloc = solve(problem, w)
        history.append((float(w), alloc.H, alloc.U))
        log.info("search w: w=%g H=%.6g U=%.6g (K=%g)", w, alloc.H, alloc.U, K)
        if alloc.U <= K + tol:
            return history, alloc
    return history, None


def search_penalty_weight(
    problem: AllocationProblem,
    max_mutation: float,
    dw: float = 1.0,
    w_max: float = 1000.0,
    optimizer: str | Solver = "exact",
    pso_options=None,
    seed: int = 0,
    progress: bool | None = None,
    compare: bool = True,
) -> WeightSearchResult:
    """Smallest grid penalty coefficient whose step-horizon allocation meets ``U <= K``.

    Parameters
    ----------
    problem : AllocationProblem
    max_mutation : float [N]
        ``K`` of Step 1.
    dw : float
        Grid step ``Δw`` of Step 2 (the paper uses 1).
    w_max : float
        Largest coefficient tried (the paper's figures go to 800).
    optimizer : {"exact", "pso"} or callable
        Step 3's optimiser (see :func:`penalty_solver`), or any ``(problem, w) -> Allocation``.
    pso_options : PSOOptions, optional
        For ``optimizer="pso"``.
    seed : int
        PSO seed (the same for every ``w``).
    progress : bool, optional
        Progress over the grid (:func:`allocator.progress.run_progress`; the grid's length
        bounds the work, the ETA is an upper bound): ``None`` a bar on a usable terminal,
        otherwise a log record of ``allocator.progress`` at most every few seconds (none
        for a search shorter than that); ``True`` the bar; ``False`` nothing.
    compare : bool
        Also solve the exact mutation-constrained problem (``allocator.allocate(problem,
        method="constrained", max_mutation=K)``). It runs first: when it is infeasible no
        ``w`` can meet ``K`` and the scan is skipped.

    Returns
    -------
    WeightSearchResult

    Raises
    ------
    WeightSearchError
        If no ``w`` in ``[0, w_max]`` on the grid gives ``U <= K``.
    InvalidProblemError
        On a non-positive ``K`` or ``dw``, a negative ``w_max``, more than :data:`MAX_GRID`
        grid points or an unknown optimizer.
    """
    max_mutation, dw, w_max = float(max_mutation), float(dw), float(w_max)
    _check_args(max_mutation, dw, w_max)
    if callable(optimizer):
        solve, name = optimizer, "custom"
    else:
        solve, name = penalty_solver(optimizer, pso_options, seed), optimizer
    start = time.perf_counter()
    constrained = _constrained(problem, max_mutation, w_max) if compare else None
    grid = _grid(dw, w_max)
    with run_progress(progress, f"search w (K = {max_mutation:g} N)", total=len(grid),
                      stages=len(grid), unit="grid points", bound=True) as shown:
        history, alloc = _scan(problem, max_mutation, grid, solve, shown)
    if alloc is None:
        best = min(u for _, _, u in history)
        raise WeightSearchError(
            f"no penalty coefficient w <= {w_max:g} (step {dw:g}) meets max mutation "
            f"K = {max_mutation:g} N: smallest U seen {best:.6g} N",
            max_mutation,
            w_max,
            tuple(history),
            best,
        )
    return WeightSearchResult(
        w=history[-1][0],
        H=alloc.H,
        U=alloc.U,
        max_mutation=max_mutation,
        dw=dw,
        optimizer=name,
        n_optimizations=len(history),
        history=tuple(history),
        allocation=alloc,
        H_constrained=None if constrained is None else constrained.H,
        U_constrained=None if constrained is None else constrained.U,
        constrained=constrained,
        elapsed=time.perf_counter() - start,
    )
