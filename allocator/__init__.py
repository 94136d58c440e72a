"""Exact redundant force allocation for ``J_t tau_t = b_t`` along a trajectory.

Data flow: arrays ``J (T, 6, n)``, ``b (T, 6)`` -> :class:`AllocationProblem` ->
formulation (:mod:`allocator.formulations`) -> backend (:mod:`allocator.backends`) ->
:class:`Allocation`. The allocator does not know the mechanism.
"""

from .errors import (
    AllocationError,
    InfeasibleError,
    InvalidProblemError,
    NotOptimalError,
    SolverError,
)
from .exact import allocate
from .metrics import mutation, peak_force, penalty_values, trajectory_metrics
from .problem import AllocationProblem, null_space_split
from .result import Allocation, Certificate, Status
from .step import StepAllocator, StepResult

__all__ = [
    "Allocation",
    "AllocationError",
    "AllocationProblem",
    "Certificate",
    "InfeasibleError",
    "InvalidProblemError",
    "NotOptimalError",
    "SolverError",
    "Status",
    "StepAllocator",
    "StepResult",
    "allocate",
    "mutation",
    "null_space_split",
    "peak_force",
    "penalty_values",
    "trajectory_metrics",
]
