"""What a banded IPM solve returns, and the caller's certificate test it consults."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from ...result import Status

__all__ = ["StagedSolution", "Certificate", "IterateRecord"]


class Certificate(Protocol):
    """A caller's certified gap of an IPM iterate.

    ``certificate(y, s, lam)`` returns the relative gap between the objective of the iterate's
    primal point (``y`` (T, p), global scalar ``s``) and a valid lower bound built from its row
    multipliers ``lam`` (T, r), ``inf`` where it cannot certify. It must not modify its
    arguments.
    """

    def __call__(self, y: np.ndarray, s: float, lam: np.ndarray) -> float: ...


@dataclass(frozen=True)
class StagedSolution:
    r"""Result of :func:`~allocator.backends.banded_ipm.solve_staged`.

    Attributes
    ----------
    y : (T, p)
        Per-sample variables (scaled units of the :class:`StagedLP`).
    s : float
        Global scalar (0 if the LP has none).
    objective : float [N]
        Primal objective times ``objective_scale``.
    dual_objective : float [N]
        Lower bound on the optimum from a dual-feasible multiplier (see ``certified``).
    iterations : int
    status : Status
        ``OPTIMAL``, ``MAX_ITER``, ``NUMERICAL_ERROR``, ``INFEASIBLE`` or ``UNBOUNDED``.
    solve_time : float [s]
    primal_residual, dual_residual, gap : float
        Final relative primal/dual residuals and relative gap.
    certified : bool
        Whether ``dual_objective`` comes from a multiplier projected to exact dual feasibility
        (to rounding; a valid lower bound). Otherwise it is the raw LP dual objective of the
        iterate, which is only approximately a bound.
    lam : (T, r) or None
        Row multipliers (``>= 0``) of the best iterate, projected towards dual feasibility
        (:math:`A^\top\lambda + c \approx 0`) and clipped at zero; for a leg-structured LP
        :func:`allocator.formulations.staged.trajectory_dual_bound` turns them into a valid
        lower bound whatever their residual (weak duality by summation by parts).
    slack : (T, r) or None
        Row slacks ``w = e - A z`` of the best iterate (what a continuation starts with).
    """

    y: np.ndarray
    s: float
    objective: float
    dual_objective: float
    iterations: int
    status: Status
    solve_time: float
    primal_residual: float = np.nan
    dual_residual: float = np.nan
    gap: float = np.nan
    certified: bool = False
    lam: np.ndarray | None = None
    slack: np.ndarray | None = None

    @property
    def relative_gap(self) -> float:
        """``(objective - dual_objective) / max(|objective|, |dual_objective|)``."""
        den = max(abs(self.objective), abs(self.dual_objective), 1e-300)
        return (self.objective - self.dual_objective) / den


@dataclass(slots=True)
class IterateRecord:
    """One iterate kept by the IPM: the best by merit, or the best certified.

    ``merit`` is ``max(gap, pres / primal_tol * tol, dres / dual_tol * tol)``; ``cgap`` the
    caller's certified gap (``inf`` when not asked). Mutable: the end game replaces ``lam`` and
    ``cgap`` when purified multipliers certify better.
    """

    merit: float
    y: np.ndarray
    s: float
    w: np.ndarray
    lam: np.ndarray
    gap: float
    pres: float
    dres: float
    it: int
    cgap: float = np.inf

    def converged(self, tol: float, primal_tol: float, dual_tol: float) -> bool:
        """Whether the IPM's own test holds at this iterate."""
        return self.gap <= tol and self.pres <= primal_tol and self.dres <= dual_tol
