"""Exception hierarchy of the allocator.

Every error raised on purpose by :mod:`allocator` derives from :class:`AllocationError`, so a
caller can catch one root. Subclasses say what went wrong and carry where (argument, sample).
Messages count samples and legs from 1 (sample ``k`` is data row ``k`` of a trajectory or
force CSV); attributes such as :attr:`InfeasibleError.sample` are 0-based indices.
"""

from __future__ import annotations

__all__ = [
    "AllocationError",
    "InvalidProblemError",
    "MemoryLimitError",
    "InfeasibleError",
    "SolverError",
    "NotOptimalError",
    "NumericalError",
    "SolveCancelled",
]


class AllocationError(Exception):
    """Root of every error raised by :mod:`allocator`."""


class InvalidProblemError(AllocationError, ValueError):
    """Malformed input: wrong shape, NaN/inf, negative weight, ...

    Attributes
    ----------
    argument : str
        Name of the offending argument.
    """

    def __init__(self, argument: str, message: str):
        self.argument = argument
        super().__init__(f"{argument}: {message}")


class MemoryLimitError(InvalidProblemError):
    """A solve whose estimated peak memory exceeds the limit (``Settings.memory_limit``, by
    default the machine's physical memory), refused before it starts.

    Attributes
    ----------
    estimate, limit : float [bytes]
    """

    def __init__(self, estimate: float, limit: float, what: str):
        self.estimate = float(estimate)
        self.limit = float(limit)
        super().__init__("memory", f"{what} needs an estimated {_gb(estimate)}, more than the "
                         f"{_gb(limit)} allowed (Settings.memory_limit)")


def _gb(size: float) -> str:
    return f"{size / 1e9:.3g} GB"


class InfeasibleError(AllocationError):
    """No force vector satisfies the dynamics together with the bounds.

    Attributes
    ----------
    sample : int or None
        Index (0-based) of the first sample found infeasible, if known; the message counts
        samples from 1 (sample ``sample + 1``).
    violation : float or None
        Least achievable violation of the bounds at that sample [N], if known.
    """

    def __init__(self, message: str, sample: int | None = None, violation: float | None = None):
        self.sample = sample
        self.violation = violation
        super().__init__(message)


class SolverError(AllocationError):
    """A backend failed, crashed or returned something unusable.

    Attributes
    ----------
    solver : str
        Backend name.
    status : object
        The backend's native status, when there is one.
    """

    def __init__(self, solver: str, message: str, status: object = None):
        self.solver = solver
        self.status = status
        super().__init__(f"{solver}: {message}")


class NotOptimalError(SolverError):
    """The backend stopped short of a certified optimum (gap or residuals too large).

    Attributes
    ----------
    gap : float or None
        The relative gap that was certified, when forces that satisfy the problem were found.
    allocation : Allocation or None
        Those forces, verified, with ``Status.INACCURATE`` and their certificate (the
        whole-trajectory solve sets it when only the gap misses ``gap_tol``).
    """

    def __init__(self, solver: str, message: str, status: object = None, *,
                 gap: float | None = None, allocation: object = None):
        self.gap = gap
        self.allocation = allocation
        super().__init__(solver, message, status)


class NumericalError(SolverError):
    """A backend's linear algebra broke down: a non-finite iterate or a failed factorisation.

    The banded interior-point method catches it and ends with ``Status.NUMERICAL_ERROR``, so
    a caller of :func:`~allocator.allocate` sees it as a :class:`NotOptimalError`.
    """


class SolveCancelled(AllocationError):
    """A solve stopped at a cancellation request (its stop event was set), between two
    iterations. The whole-trajectory solve uses it to end its second stage when the first is
    interrupted (Ctrl-C)."""
