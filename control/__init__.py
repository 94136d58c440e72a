"""The allocator inside the machine's controller: closed-loop co-simulation with every
allocation method, and the fastest move the actuators allow.

* :mod:`control.policies` -- the allocation methods as per-tick policies of
  :func:`dynamics.closed_loop.closed_loop`: least norm, min-max, the paper's penalty step, the
  step with a mutation bound (all on :class:`allocator.StepAllocator`, except least norm), and
  a whole-trajectory plan from :func:`allocator.allocate` as feedforward
  (:func:`make_policy`);
* :mod:`control.compare` -- the comparison over methods and actuator conditions (ideal, lag,
  lag with spread, a leg failure) and the spread sweep (:func:`run_comparison`);
* :mod:`control.report` -- its table, data and figures (:func:`write_comparison`);
* :mod:`control.fastest` -- the fastest move along a trajectory's path within the force
  bounds (TOPP-RA with the leg forces as LP variables) and its checks.

The package uses :mod:`allocator` and :mod:`dynamics` (MuJoCo, imported on first use) and never
the command line; ``docs/validation.md`` ("Closed loop") describes what it measures.
"""

from .compare import CONDITIONS, Comparison, ComparisonRow, failure_leg, run_comparison
from .policies import POLICIES, StepPolicy, make_policy, tick_weights
from .report import COMPARE_FILES, comparison_markdown, write_comparison

__all__ = [
    "COMPARE_FILES",
    "CONDITIONS",
    "POLICIES",
    "Comparison",
    "ComparisonRow",
    "StepPolicy",
    "comparison_markdown",
    "failure_leg",
    "make_policy",
    "run_comparison",
    "tick_weights",
    "write_comparison",
]
