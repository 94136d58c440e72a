"""Exact redundant force allocation for ``J_t tau_t = b_t`` along a trajectory.

Data flow: arrays ``J (T, 6, n)``, ``b (T, 6)`` -> :class:`AllocationProblem` ->
formulation (:mod:`allocator.formulations`) -> backend (:mod:`allocator.backends`) ->
:class:`Allocation`. The allocator does not know the mechanism.

Layers, each importing only those below it (checked by import-linter, ``pyproject.toml``):

* :mod:`allocator.search` -- the paper's weight search, on top of :func:`allocate`;
* :mod:`allocator.api` -- :func:`allocate`, argument checks and dispatch;
* orchestration -- :mod:`~allocator.two_stage` (whole trajectory), :mod:`~allocator.per_sample`
  (least norm, step horizon), :mod:`~allocator.family_solve`, :mod:`~allocator.pso`;
* :mod:`~allocator.stage`, :mod:`~allocator.step`, :mod:`~allocator.progress`,
  :mod:`~allocator.resources` -- one stage, one sample, bars, thread and memory policy;
* :mod:`allocator.backends` -- LP solvers and the banded IPM;
* :mod:`allocator.formulations` -- programs built from a problem;
* :mod:`~allocator.problem`, :mod:`~allocator.verification`, :mod:`~allocator.result`,
  :mod:`~allocator.settings`, :mod:`~allocator.metrics`, :mod:`~allocator.errors`.
"""

from .api import ALIASES, METHODS, allocate
from .errors import (
    AllocationError,
    InfeasibleError,
    InvalidProblemError,
    MemoryLimitError,
    NotOptimalError,
    NumericalError,
    SolveCancelled,
    SolverError,
)
from .metrics import mutation, peak_force, penalty_values, trajectory_metrics
from .problem import AllocationProblem, null_space_split
from .result import Allocation, Certificate, StageReport, Status, TrajectoryReport
from .settings import Settings
from .step import StepAllocator, StepResult

__all__ = [
    "Allocation",
    "AllocationError",
    "AllocationProblem",
    "Certificate",
    "InfeasibleError",
    "InvalidProblemError",
    "MemoryLimitError",
    "NotOptimalError",
    "NumericalError",
    "SolveCancelled",
    "ALIASES",
    "METHODS",
    "Settings",
    "StageReport",
    "TrajectoryReport",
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
