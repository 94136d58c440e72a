"""The general LP backends by name: a static table, imported on first use.

Each built-in backend is a module with one solve function ``func(lp, tol) -> RawSolution``
(:class:`~allocator.backends.raw.RawSolution`); :func:`solve_lp` imports it only when a
program is solved with it, so a process that never solves a general LP does not pay for
Clarabel's or HiGHS's imports. A backend is available when its package is installed.
:func:`register_lp_backend` adds a backend of your own under a new name.
"""

from __future__ import annotations

import importlib
import importlib.util
import logging
from collections.abc import Callable

from ..errors import InvalidProblemError
from .raw import RawSolution

__all__ = ["RawSolution", "register_lp_backend", "available_lp_backends", "solve_lp"]

_log = logging.getLogger(__name__)

_BUILTIN: dict[str, tuple[str, str, str]] = {
    # name: (module, solve function, package it needs)
    "clarabel": ("allocator.backends._clarabel", "solve_clarabel", "clarabel"),
    "highs": ("allocator.backends._highs", "solve_highs", "highspy"),
    "linprog": ("allocator.backends._scipy", "solve_linprog", "scipy"),
}
_REGISTERED: dict[str, Callable] = {}


def register_lp_backend(name: str, func: Callable) -> None:
    """Register ``func(lp, tol) -> RawSolution`` under ``name`` (a built-in name is
    replaced for this process)."""
    _REGISTERED[name] = func


def available_lp_backends() -> list[str]:
    """Names of the LP backends that can run here (built-ins whose package is installed,
    and registered ones)."""
    names = {name for name, (_, _, pkg) in _BUILTIN.items()
             if importlib.util.find_spec(pkg) is not None}
    return sorted(names | set(_REGISTERED))


def _backend(solver: str) -> Callable:
    if solver in _REGISTERED:
        return _REGISTERED[solver]
    if solver not in _BUILTIN:
        raise InvalidProblemError("solver", f"unknown LP backend {solver!r}; available: "
                                  f"{available_lp_backends()}")
    module, func, pkg = _BUILTIN[solver]
    if importlib.util.find_spec(pkg) is None:
        raise InvalidProblemError("solver", f"LP backend {solver!r} needs the package {pkg!r}, "
                                  f"which is not installed; available: "
                                  f"{available_lp_backends()}")
    return getattr(importlib.import_module(module), func)


def solve_lp(lp, solver: str = "clarabel", tol: float = 1e-9) -> RawSolution:
    """Solve a :class:`~allocator.formulations.program.LinearProgram` with a backend."""
    func = _backend(solver)
    _log.debug("solving LP (%d vars, %d ineq, %d eq, %d nnz) with %s", lp.n_variables,
               lp.n_inequalities, lp.n_equalities, lp.nnz, solver)
    return func(lp, tol)
