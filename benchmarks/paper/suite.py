"""``run_paper_benchmark``: the per-layout runs, the performance comparisons, the MuJoCo
co-simulation, the closed-loop comparison and the growth study, then every figure and table
(``mcpm bench paper``)."""

from __future__ import annotations

import json
import time
from dataclasses import asdict

from ..common import Progress, Reporter, json_default, machine_info, prepare_out_dir
from .closed_loop import closed_loop_markdown, run_closed_loop
from .config import BenchmarkConfig
from .cosim import cosim_markdown, run_cosim
from .figures import write_figures
from .growth import run_growth
from .performance import run_performance
from .reports import (
    growth_markdown,
    performance_markdown,
    results_markdown,
    write_csv,
    write_findings,
)
from .runs import run_layout
from .stages import FIGURES_WORK, stage_count, stage_work

__all__ = ["OUTPUT_FILES", "run_paper_benchmark", "stage_count"]

OUTPUT_FILES = ("results.md", "results.csv", "performance.md", "growth.md", "cosim.md",
                "closed_loop.md", "summary.json", "findings.md")
"""Files written besides the four figures per layout (``fig_Ht_<layout>.png``, ``fig_Ut_``,
``fig_bars_``, ``fig_pareto_``) and the co-simulation's files per layout
(:func:`~benchmarks.paper.cosim.cosim_files`) and the closed-loop comparison's
(:func:`~benchmarks.paper.closed_loop.closed_loop_files`)."""

_GROWTH_RESERVE_S = 15.0
"""Seconds of the overall budget kept for the figures and tables after the growth study."""


def run_paper_benchmark(out_dir=None, seed: int = 0, quick: bool = False,
                        skip_growth: bool = False, progress: Progress = True,
                        time_budget_s: float = 540.0, config: BenchmarkConfig | None = None
                        ) -> dict:
    """Run the paper benchmark and write every output file into ``out_dir``.

    Parameters
    ----------
    out_dir : path, optional
        Output folder (default ``./mcpm-bench/paper``), created if missing.
    seed : int
        PSO seed; all other parts are deterministic.
    quick : bool
        Small subset (:meth:`BenchmarkConfig.quick`: 1 x 2, w in {0, 500}, a small PSO,
        5 front points, a tiny growth study).
    skip_growth : bool
        Leave out the growth study (``growth.md`` says so).
    progress : bool or callable
        ``True``: timestamped lines on stderr (:class:`benchmarks.common.StageLines`), with
        the stage number, the total (:func:`stage_count`) and an ETA from the work of the
        stages (:mod:`benchmarks.paper.stages`); a callable receives each stage's message
        (see :class:`benchmarks.common.Reporter`).
    time_budget_s : float [s]
        Soft wall-clock budget; the front and the growth study shrink to fit it.
    config : BenchmarkConfig, optional
        Overrides ``quick``.

    Returns
    -------
    dict
        The summary also written to ``summary.json`` (without the per-sample curves).
    """
    cfg = config or (BenchmarkConfig.quick() if quick else BenchmarkConfig.full())
    with Reporter(progress, total=stage_count(cfg, skip_growth),
                  work=stage_work(cfg, skip_growth)) as rep:
        return _run(cfg, seed, quick, skip_growth, rep, out_dir, time_budget_s)


def _run(cfg: BenchmarkConfig, seed: int, quick: bool, skip_growth: bool, rep: Reporter,
         out_dir, time_budget_s: float) -> dict:
    """The run of :func:`run_paper_benchmark`, reporting every stage to ``rep``."""
    out = prepare_out_dir(out_dir, "paper")
    t_start = time.perf_counter()
    deadline = t_start + time_budget_s
    summary = {"seed": seed, "quick": quick, "config": asdict(cfg),
               "pso_options": cfg.pso_options, "machine": machine_info(), "layouts": {}}
    for layout in cfg.layouts:
        summary["layouts"][layout] = run_layout(layout, cfg, seed, rep, deadline)
    summary["performance"] = run_performance(cfg, summary["layouts"], rep, deadline)
    summary["cosim"] = run_cosim(cfg, rep, out)
    summary["closed_loop"] = run_closed_loop(cfg, rep, out)
    if not skip_growth:
        summary["growth"] = run_growth(cfg, rep, deadline - _GROWTH_RESERVE_S)
    rep("writing figures and tables", FIGURES_WORK)
    write_figures(summary["layouts"], cfg.w_values, out)
    summary["wall_time_s"] = time.perf_counter() - t_start
    (out / "results.md").write_text(results_markdown(summary))
    write_csv(out / "results.csv", summary)
    (out / "performance.md").write_text(performance_markdown(summary))
    (out / "growth.md").write_text(growth_markdown(summary))
    (out / "cosim.md").write_text(cosim_markdown(summary))
    (out / "closed_loop.md").write_text(closed_loop_markdown(summary))
    slim = {**summary, "layouts": {k: {kk: vv for kk, vv in v.items() if kk not in ("curves", "t")}
                                   for k, v in summary["layouts"].items()}}
    (out / "summary.json").write_text(json.dumps(slim, indent=1, default=json_default))
    write_findings(json.loads((out / "summary.json").read_text()), out / "findings.md")
    rep.done(f"done in {summary['wall_time_s']:.1f} s; results in {out}")
    return slim
