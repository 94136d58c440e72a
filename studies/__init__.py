"""Studies over many independent exact allocations, run on Dask.

* :mod:`studies.faults` -- every single-leg and every module failure of a layout on one
  trajectory: is the case feasible within the force bounds, and what peak force do the
  remaining legs need (:func:`run_fault_study`);
* :mod:`studies.sizing` -- a grid over layouts, payload mass, trajectory speed and the mutation
  bound ``K``: the min-max and the constrained peak force against an actuator rating
  (:func:`run_sizing_study`);
* :mod:`studies.engine` -- one Dask task per case, results gathered as they complete and kept
  in an on-disk cache under a content key, so that a rerun resumes (:func:`run_cases`);
* :mod:`studies.cases` -- the content key; :mod:`studies.report` -- tables and figures;
  :mod:`studies.studyfile` -- the TOML study file.

The package uses :mod:`allocator` and :mod:`dynamics` and never the command line; it logs and
never prints. Dask is imported only when a study runs. docs/studies.md describes it.
"""

from .cases import canonical_json, case_key
from .engine import CaseOutcome, EngineReport, Task, run_cases
from .faults import (
    FaultCase,
    FaultStudy,
    FaultStudyResult,
    fault_cases,
    run_fault_study,
    solve_fault_case,
)
from .sizing import (
    SizingCell,
    SizingStudy,
    SizingStudyResult,
    run_sizing_study,
    sizing_cells,
    solve_sizing_cell,
)

__all__ = [
    "CaseOutcome",
    "EngineReport",
    "FaultCase",
    "FaultStudy",
    "FaultStudyResult",
    "SizingCell",
    "SizingStudy",
    "SizingStudyResult",
    "Task",
    "canonical_json",
    "case_key",
    "fault_cases",
    "run_cases",
    "run_fault_study",
    "run_sizing_study",
    "sizing_cells",
    "solve_fault_case",
    "solve_sizing_cell",
]
