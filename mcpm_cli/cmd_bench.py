"""``mcpm bench``: benchmark suites (paper, growth, coupling, robustness).

* ``paper``: the paper benchmark (Section 5.2, Figs. 8-13) on layouts 1 x 2 and 2 x 2: every
  allocation method over the paper's weights, PSO's gap to the exact optimum, the exact
  mutation-constrained front, solver ratios and a budgeted growth study; PNG figures,
  Markdown tables, ``results.csv``, ``summary.json`` and ``findings.md``
  (:func:`benchmarks.paper.run_paper_benchmark`).
* ``growth``: the whole growth study, every case measured in a fresh process
  (:func:`benchmarks.paper.run_growth_benchmark`).
* ``coupling``: how far the whole-trajectory optimum couples the samples, and stage-1
  iterations of the banded IPM and Clarabel against T (:mod:`benchmarks.coupling`).
* ``robustness``: the whole-trajectory allocation over a sweep of w, K, lengths and windows
  (:mod:`benchmarks.robustness`).
* ``layouts``: stage 1 of the whole trajectory from 1 x 2 to 6 x 6 by the banded IPM (exact
  and to a target gap), PIQP and OR-Tools PDLP side by side, with peak memory and the exponent
  of time in the number of legs (:mod:`benchmarks.bench_anchors`).
* ``study``: the fault study on Dask, 2 workers against 1 and against a plain loop, and an
  estimate of a full 6 x 6 fault study (:mod:`benchmarks.bench_study`).

Each suite writes into ``--out DIR``, by default ``./mcpm-bench/<suite>`` in the current
directory. Progress goes to stderr: on a terminal a bar with the number of stages, the ETA and
the running stage's time, redrawn every second; otherwise (not a terminal, or one of size
0 x 0) timestamped lines, at most one every 3 s and one at least every 8 s while a stage
runs (:func:`benchmarks.common.stage_display`).
"""

from __future__ import annotations

import argparse

from .common import OPTION_TYPES, count, number

__all__ = ["add_parser", "run", "run_growth", "run_coupling", "run_layouts", "run_robustness",
           "run_study"]

_OUT_HELP = "output folder (default: ./mcpm-bench/{suite})"
MIN_COUPLING_LENGTH = 2
"""Shortest trajectory of ``bench coupling`` (a resampled trajectory has at least 2 samples)."""


def _add_out(parser: argparse.ArgumentParser, suite: str) -> None:
    parser.add_argument("--out", default=None, metavar="DIR", help=_OUT_HELP.format(suite=suite))


def _layout(text: str) -> str:
    """``argparse`` type of a layout: ``"MxN"`` normalised (``"2X2"`` -> ``"2x2"``)."""
    from dynamics.errors import ConfigError
    from dynamics.model import parse_layout

    try:
        return "{}x{}".format(*parse_layout(text))
    except ConfigError as err:
        raise argparse.ArgumentTypeError(str(err).split(": ", 1)[-1]) from None


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Register ``bench`` and its suites on an ``argparse`` sub-parser collection."""
    p = subparsers.add_parser("bench", help="benchmark suites (the paper's Section 5.2 and more)",
                              description="Benchmark suites: the paper benchmark, the "
                              "growth study, the coupling study, the robustness sweep, the "
                              "layout study and the fault-study benchmark. "
                              "Each writes into --out DIR (default ./mcpm-bench/<suite>).")
    suites = p.add_subparsers(dest="suite", required=True, parser_class=type(p))

    q = suites.add_parser(
        "paper", help="the paper benchmark: figures, tables, solver ratios, findings",
        description="Least norm, min-max, the penalty form by PSO and exactly (step and whole "
        "trajectory) over w = 0..800, and the exact mutation-constrained front, on the paper "
        "layouts 1 x 2 and 2 x 2 (628 samples); PSO's gap to the exact per-sample optimum; "
        "solver ratios (PSO, banded IPM, linprog, Clarabel, DAQP, HiGHS); a growth study "
        "under a time budget. Writes PNG figures, results.md, results.csv, performance.md, "
        "growth.md, summary.json and findings.md.")
    _add_out(q, "paper")
    q.add_argument("--seed", type=count(0), default=0, help="PSO seed (default 0)")
    q.add_argument("--quick", action="store_true",
                   help="small subset for smoke tests: 1 x 2, w in {0, 500}, a small PSO")
    q.add_argument("--skip-growth", action="store_true", help="leave out the growth study")
    q.set_defaults(func=run)

    g = suites.add_parser(
        "growth", help="time and peak memory for T up to 100,000 and layouts up to 6 x 6, "
        "every case measured",
        description="Time, peak memory and certified gap of the penalty allocation (step "
        "horizon, exact whole trajectory, the target-gap mode at gap 1e-3, and one coarse "
        "problem of 4000 samples) for T up to 100,000 and layouts up to 6 x 6, each case in a "
        "fresh process, every case measured. Writes growth_full.md and growth_full.json after "
        "every case.")
    _add_out(g, "growth")
    g.add_argument("--case-timeout", type=number(0.0, strict=True), default=3600.0, metavar="S",
                   help="timeout per case [s] (default 3600)")
    g.set_defaults(func=run_growth)

    c = suites.add_parser(
        "coupling", help="how the optimum couples the samples; IPM iterations against T",
        description="Pinned samples, window relaxations (lower bounds on the optimum) and "
        "stage-1 iterations (banded IPM and Clarabel) of the 2 x 2 whole-trajectory penalty "
        "allocation at each length. Writes coupling.md and coupling.json.")
    _add_out(c, "coupling")
    c.add_argument("--lengths", type=count(MIN_COUPLING_LENGTH), nargs="+", metavar="T",
                   help="trajectory lengths (default: 628 3000 10000)")
    c.set_defaults(func=run_coupling)

    r = suites.add_parser(
        "robustness", help="the trajectory allocation over many w, K, lengths and windows; "
        "exit 1 if a case is not certified",
        description="Certified or not, gap, iterations and time of the whole-trajectory "
        "allocation over a sweep of penalty weights, mutation bounds, lengths and windows. "
        "Writes robustness.md and robustness.json; exit status 1 if a case is not certified.")
    _add_out(r, "robustness")
    r.set_defaults(func=run_robustness)

    lay = suites.add_parser(
        "layouts", help="stage 1 of the whole trajectory from 1 x 2 to 6 x 6: banded IPM, "
        "PIQP, OR-Tools PDLP; the exponent of time in n",
        description="Time, iterations, certified gap and peak memory of stage 1 of the "
        "whole-trajectory penalty allocation (paper trajectory, w = 500) on each layout, each "
        "case in a fresh process: the banded IPM exact and to a target gap of 1e-4, PIQP's "
        "sparse LDL^T and OR-Tools PDLP (with a time limit) on the same LP, every answer "
        "certified the same way; the measured exponent of the banded IPM's time in the "
        "number of legs. Writes anchors.md and anchors.json after every case.")
    _add_out(lay, "layouts")
    lay.add_argument("--layouts", nargs="+", metavar="MxN", type=_layout,
                     help="layouts (default: 1x2 2x2 3x3 4x4 6x6)")
    lay.add_argument("--samples", type=OPTION_TYPES["--samples"], default=628, metavar="T",
                     help="samples of the paper trajectory (default 628, its own sampling)")
    lay.add_argument("--pdlp-time", type=number(0.0, strict=True), default=120.0, metavar="S",
                     help="PDLP's time limit [s] (default 120)")
    lay.add_argument("--case-timeout", type=number(0.0, strict=True), default=900.0,
                     metavar="S", help="timeout per case [s] (default 900)")
    lay.set_defaults(func=run_layouts)

    s = suites.add_parser(
        "study", help="fault studies on Dask: speed-up of 2 workers, per-case overhead, 6 x 6 "
        "estimate", description="The 2 x 2 fault study as a plain loop and on 1 and 2 Dask "
        "workers, and an estimate of a full 6 x 6 fault study on one machine and on N "
        "(benchmarks.bench_study). Writes results.md, results.csv, results.json and "
        "fig_study_speedup.png.")
    _add_out(s, "study")
    s.set_defaults(func=run_study)
    return p


def run_study(args) -> int:
    """``mcpm bench study``."""
    from benchmarks import bench_study

    _run_suite(args, "bench study", lambda progress: bench_study.run_study_benchmark(
        args.out, progress=progress))
    return 0


def _progress(desc: str):
    """The suite's progress display on stderr (:func:`benchmarks.common.stage_display`)."""
    from benchmarks.common import stage_display

    return stage_display(desc)


def _run_suite(args, desc: str, func):
    """Run ``func(progress)`` with the display of ``desc``; always close the display."""
    from .common import check_output_dir

    check_output_dir(args.out)
    display = _progress(desc)
    try:
        return func(display)
    finally:
        display.close()


def run(args) -> int:
    """``mcpm bench paper``."""
    from benchmarks import paper

    _run_suite(args, "bench paper", lambda progress: paper.run_paper_benchmark(
        args.out, seed=args.seed, quick=args.quick, skip_growth=args.skip_growth,
        progress=progress))
    return 0


def run_growth(args) -> int:
    """``mcpm bench growth``."""
    from benchmarks import paper

    _run_suite(args, "bench growth", lambda progress: paper.run_growth_benchmark(
        args.out, case_timeout_s=args.case_timeout, progress=progress))
    return 0


def run_coupling(args) -> int:
    """``mcpm bench coupling``."""
    from benchmarks import coupling

    lengths = tuple(args.lengths) if args.lengths else coupling.LENGTHS
    _run_suite(args, "bench coupling", lambda progress: coupling.run_coupling_benchmark(
        args.out, lengths=lengths, progress=progress))
    return 0


def run_layouts(args) -> int:
    """``mcpm bench layouts``."""
    from benchmarks import bench_anchors

    layouts = tuple(args.layouts or bench_anchors.LAYOUTS)
    _run_suite(args, "bench layouts", lambda progress: bench_anchors.run(
        (args.samples,), args.case_timeout, args.out, progress=progress, layouts=layouts,
        solvers=bench_anchors.LAYOUT_SOLVERS, pdlp_time_s=args.pdlp_time, suite="layouts"))
    return 0


def run_robustness(args) -> int:
    """``mcpm bench robustness``; 1 if a case is not certified."""
    from benchmarks import robustness

    cases = robustness.DEFAULT_CASES
    summary = _run_suite(args, "bench robustness", lambda progress:
                         robustness.run_robustness_benchmark(args.out, cases,
                                                             progress=progress))
    return 0 if all(r["status"] == "certified" for r in summary["cases"]) else 1
