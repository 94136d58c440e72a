"""Backend registry and the raw solution record."""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..errors import InvalidProblemError
from ..result import Status

__all__ = ["RawSolution", "register_lp_backend", "available_lp_backends", "solve_lp"]

_log = logging.getLogger(__name__)
_LP_BACKENDS: dict[str, Callable] = {}
_BUILTINS_LOADED = False


def _load_builtins() -> None:
    """Import the built-in backend modules once (they register themselves)."""
    global _BUILTINS_LOADED
    if not _BUILTINS_LOADED:
        _BUILTINS_LOADED = True
        from . import _clarabel, _highs, _scipy  # noqa: F401  (registration side effects)


@dataclass(frozen=True)
class RawSolution:
    """What a backend returns, before any physical interpretation.

    Attributes
    ----------
    x : (N,) or None
        Primal solution in the program's variables.
    objective : float
        Primal objective in program units.
    dual_objective : float or None
        Dual objective (lower bound for a minimisation) in program units.
    status : Status
    native_status : str
    iterations : int
    solve_time : float [s]
    solver : str
    """

    x: np.ndarray | None
    objective: float
    dual_objective: float | None
    status: Status
    native_status: str
    iterations: int
    solve_time: float
    solver: str


def register_lp_backend(name: str, func: Callable) -> None:
    """Register ``func(lp, tol) -> RawSolution`` under ``name``."""
    _LP_BACKENDS[name] = func


def available_lp_backends() -> list[str]:
    """Names of the registered LP backends."""
    _load_builtins()
    return sorted(_LP_BACKENDS)


def solve_lp(lp, solver: str = "clarabel", tol: float = 1e-9) -> RawSolution:
    """Solve a :class:`LinearProgram` with a registered backend."""
    _load_builtins()
    try:
        func = _LP_BACKENDS[solver]
    except KeyError as err:
        raise InvalidProblemError("solver", f"unknown LP backend {solver!r}; available: "
                                  f"{available_lp_backends()}") from err
    _log.debug("solving LP (%d vars, %d ineq, %d eq, %d nnz) with %s", lp.n_variables,
               lp.n_inequalities, lp.n_equalities, lp.nnz, solver)
    return func(lp, tol)
