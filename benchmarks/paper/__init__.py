r"""The paper benchmark (Jiang et al. 2023, Section 5.2, Figs. 8-13), reproduced and extended.

On the built-in paper models (layouts 1 x 2 and 2 x 2, trajectory Eq. (27), 628 samples) and
``w`` in {0, 30, 50, 100, 200, 300, 500, 800} it runs

* least norm (Moore-Penrose, the paper's "M-P") and min-max (``min H_t`` per sample);
* the penalty form ``V_t = H_t + w U_t``: by PSO (horizon step, as the paper), exactly with
  horizon step (one LP per sample) and exactly with horizon trajectory (``min max_t V_t``);
* the exact mutation-constrained front ``H*(K) = min H s.t. U_t <= K``;
* the paper's co-simulation (Figs 5-7) in MuJoCo: the penalty allocation at w = 500 drives
  every module but the last, whose legs follow the motion (``cosim.md`` and its figures);
* the closed loop in MuJoCo on 2 x 2: every method inside the machine's controller under ideal
  actuators, a lag, a lag with spread and a leg failure, and a sweep of the spread
  (``closed_loop.md`` and its figures);

and writes figures, Markdown tables, a CSV, ``summary.json`` and ``findings.md`` (generated
from ``summary.json``) into the output folder (default ``./mcpm-bench/paper``).
``performance.md`` holds solver ratios measured side by side and ``growth.md`` the scaling
study (T up to 100,000, layouts up to 6 x 6; each case in a fresh spawned process, peak
memory as the ``ru_maxrss`` delta over the process's post-import baseline).

Modules: :mod:`.config` (what a run covers), :mod:`.runs` (the per-layout runs),
:mod:`.performance` (solver ratios and the trajectory target), :mod:`.cosim` (the MuJoCo
co-simulation), :mod:`.closed_loop` (the closed-loop comparison), :mod:`.growth` (the growth
study), :mod:`.figures`, :mod:`.reports` (tables, CSV, findings), :mod:`.stages` (the stages a
run reports and the work of each, behind the progress total and ETA) and :mod:`.suite` (the
entry point). Only the public API of ``dynamics``, ``allocator`` and ``control`` is used.

Entry points: :func:`run_paper_benchmark` (``mcpm bench paper [--quick] [--skip-growth]``,
``python -m benchmarks.paper``) and :func:`run_growth_benchmark` (``mcpm bench growth``).
"""

from ..common import load_problem
from .config import (
    FAST_GAP,
    GROWTH_GAP_TOL,
    LAYOUTS,
    METHOD_LABELS,
    PSO_OPTIONS,
    QUICK_PSO_OPTIONS,
    W_VALUES,
    BenchmarkConfig,
)
from .growth import estimate, run_growth_benchmark
from .performance import trajectory_target
from .reports import write_findings
from .runs import exact_step_given_previous
from .stages import stage_work
from .suite import OUTPUT_FILES, run_paper_benchmark, stage_count

__all__ = [
    "W_VALUES",
    "LAYOUTS",
    "PSO_OPTIONS",
    "QUICK_PSO_OPTIONS",
    "METHOD_LABELS",
    "GROWTH_GAP_TOL",
    "FAST_GAP",
    "OUTPUT_FILES",
    "BenchmarkConfig",
    "run_paper_benchmark",
    "run_growth_benchmark",
    "stage_count",
    "stage_work",
    "estimate",
    "trajectory_target",
    "exact_step_given_previous",
    "load_problem",
    "write_findings",
]
