"""A compiled active-set (simplex) solver for the per-sample LPs of the step horizon.

Each sample's LP has six equality rows, whatever the number of legs: at a vertex at most eight
unknowns are not tied to a bound, so the method works on a reduced KKT system of order 6 to 8
and one pass over the legs per pivot (:mod:`.kkt`, :mod:`.simplex`). Consecutive samples start
from the previous working set; every answer is certified by a dual bound computed from the
returned multipliers (:mod:`.certify`). docs/methods.md tells the method in full.
"""

from __future__ import annotations

from ._compiled import AVAILABLE
from .sample import (
           NOT_CERTIFIED,
           NOT_FINITE,
           STATS,
           allocate_batch,
           allocate_sample,
           sample_workspace,
)
from .simplex import (
           INFEASIBLE,
           ITERATION_LIMIT,
           OPTIMAL,
           SINGULAR,
           TOO_FEW_LEGS,
           UNBOUNDED,
           workspace_sizes,
)

__all__ = ["AVAILABLE", "STATS", "OPTIMAL", "INFEASIBLE", "ITERATION_LIMIT", "SINGULAR",
           "UNBOUNDED", "TOO_FEW_LEGS", "NOT_CERTIFIED", "NOT_FINITE", "allocate_sample",
           "allocate_batch", "workspace_sizes", "sample_workspace"]
