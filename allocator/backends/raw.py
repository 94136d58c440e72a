"""The raw solution record every general LP backend returns."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..result import Status

__all__ = ["RawSolution"]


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
