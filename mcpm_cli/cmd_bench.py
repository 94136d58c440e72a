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

Each suite writes into ``--out DIR``, by default ``./mcpm-bench/<suite>`` in the current
directory. Progress goes to stderr: a tqdm bar on a terminal, otherwise one line per stage.
"""

from __future__ import annotations

import argparse
import sys

__all__ = ["add_parser", "run", "run_growth", "run_coupling", "run_robustness"]

_OUT_HELP = "output folder (default: ./mcpm-bench/{suite})"


def _add_out(parser: argparse.ArgumentParser, suite: str) -> None:
    parser.add_argument("--out", default=None, metavar="DIR", help=_OUT_HELP.format(suite=suite))


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Register ``bench`` and its suites on an ``argparse`` sub-parser collection."""
    p = subparsers.add_parser("bench", help="benchmark suites (the paper's Section 5.2 and more)",
                              description="Benchmark suites: the paper benchmark, the "
                              "growth study, the coupling study and the robustness sweep. "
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
    q.add_argument("--seed", type=int, default=0, help="PSO seed (default 0)")
    q.add_argument("--quick", action="store_true",
                   help="small subset for smoke tests: 1 x 2, w in {0, 500}, a small PSO")
    q.add_argument("--skip-growth", action="store_true", help="leave out the growth study")
    q.set_defaults(func=run)

    g = suites.add_parser(
        "growth", help="time and peak memory for T up to 100,000 and layouts up to 6 x 6, "
        "every case measured",
        description="Time and peak memory of the exact penalty allocation (step and "
        "trajectory horizon) for T up to 100,000 and layouts up to 6 x 6, each case in a "
        "fresh process, every case measured. Writes growth_full.md and growth_full.json.")
    _add_out(g, "growth")
    g.add_argument("--case-timeout", type=float, default=3600.0, metavar="S",
                   help="timeout per case [s] (default 3600)")
    g.set_defaults(func=run_growth)

    c = suites.add_parser(
        "coupling", help="how the optimum couples the samples; IPM iterations against T",
        description="Pinned samples, window relaxations (lower bounds on the optimum) and "
        "stage-1 iterations (banded IPM and Clarabel) of the 2 x 2 whole-trajectory penalty "
        "allocation at each length. Writes coupling.md and coupling.json.")
    _add_out(c, "coupling")
    c.add_argument("--lengths", type=int, nargs="+", metavar="T",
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
    return p


def _progress(desc: str, total: int | None = None):
    """The suite's progress argument: on a terminal a tqdm bar (one step per finished stage,
    with an ETA when the number of stages is known), otherwise ``True`` (a timestamped line
    per stage on stderr)."""
    if not sys.stderr.isatty():
        return True
    try:
        from tqdm.auto import tqdm
    except ImportError:
        return True
    bar = tqdm(desc=desc, total=total, unit="stage", file=sys.stderr, leave=True)
    started = False

    def cb(msg: str) -> None:
        nonlocal started
        if started:
            bar.update(1)  # the stage before this message has finished
        started = True
        if msg.startswith("done"):
            bar.close()
            print(msg, file=sys.stderr)
        else:
            bar.set_postfix_str(msg[:70])

    return cb


def run(args) -> int:
    """``mcpm bench paper``."""
    from benchmarks import paper

    paper.run_paper_benchmark(args.out, seed=args.seed, quick=args.quick,
                              skip_growth=args.skip_growth, progress=_progress("bench paper"))
    return 0


def run_growth(args) -> int:
    """``mcpm bench growth``."""
    from benchmarks import paper
    from benchmarks.paper.growth import growth_cases

    total = len(growth_cases(paper.BenchmarkConfig.full()))
    paper.run_growth_benchmark(args.out, case_timeout_s=args.case_timeout,
                               progress=_progress("bench growth", total))
    return 0


def run_coupling(args) -> int:
    """``mcpm bench coupling``."""
    from benchmarks import coupling

    lengths = tuple(args.lengths) if args.lengths else coupling.LENGTHS
    coupling.run_coupling_benchmark(args.out, lengths=lengths,
                                    progress=_progress("bench coupling", len(lengths)))
    return 0


def run_robustness(args) -> int:
    """``mcpm bench robustness``; 1 if a case is not certified."""
    from benchmarks import robustness

    cases = robustness.DEFAULT_CASES
    summary = robustness.run_robustness_benchmark(
        args.out, cases, progress=_progress("bench robustness", len(cases)))
    return 0 if all(r["status"] == "certified" for r in summary["cases"]) else 1
