"""Formulations: each turns an :class:`~allocator.problem.AllocationProblem` into a plain,
inspectable program that any backend can solve.

* :mod:`.sample` -- the one-sample penalty LP of the step horizon (dense).
* :mod:`.staged` -- whole-trajectory LPs in block-banded form (null-space coordinates).
* :mod:`.direct` -- the same LPs in sparse direct form, for general LP backends.
* :mod:`.family` -- the cvxpy family (LP, SOCP, QP) behind every method.
"""

from .program import LinearProgram
from .sample import SampleLP
from .staged import (
    StagedLP,
    build_constrained_trajectory,
    build_penalty_trajectory,
    staged_forces,
    trajectory_dual_bound,
)

__all__ = [
    "LinearProgram",
    "SampleLP",
    "StagedLP",
    "build_constrained_trajectory",
    "build_direct_trajectory",
    "build_penalty_trajectory",
    "direct_forces",
    "staged_forces",
    "trajectory_dual_bound",
]

_LAZY = {"build_direct_trajectory": ".direct", "direct_forces": ".direct"}
"""Names whose module imports scipy.sparse: loaded on first use."""


def __getattr__(name: str):
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name], __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
