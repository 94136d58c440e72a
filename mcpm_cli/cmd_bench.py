"""``mcpm bench paper``: the paper benchmark (Section 5.2, Figs. 8-13), tables and figures;
``mcpm bench growth``: the whole growth study (every case measured); ``mcpm bench coupling``:
how the whole-trajectory optimum couples the samples (:mod:`benchmarks.coupling`);
``mcpm bench robustness``: a sweep of trajectory allocations (:mod:`benchmarks.robustness`).

Runs :func:`benchmarks.paper.run_paper_benchmark` and writes PNG figures, Markdown tables,
``results.csv``, ``summary.json`` and ``findings.md`` to ``--out`` (default
``benchmarks/results``). Progress goes to stderr: a tqdm bar on a terminal, otherwise one
line per stage.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

__all__ = ["add_parser", "run"]

_ROOT = Path(__file__).resolve().parents[1]


def _benchmarks():
    """Import ``benchmarks.paper`` (the repository folder, not an installed package)."""
    try:
        from benchmarks import paper
    except ImportError:
        if str(_ROOT) not in sys.path:
            sys.path.insert(0, str(_ROOT))
        from benchmarks import paper
    return paper


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Register ``bench`` (with the ``paper`` suite) on an ``argparse`` sub-parser collection."""
    p = subparsers.add_parser("bench", help="benchmarks (the paper's Section 5.2)",
                              description=__doc__.splitlines()[0])
    suites = p.add_subparsers(dest="suite", required=True, parser_class=type(p))
    q = suites.add_parser("paper", help="the paper benchmark: figures, tables, findings",
                          description=__doc__.splitlines()[0])
    q.add_argument("--out", default=str(_ROOT / "benchmarks" / "results"), metavar="DIR",
                   help="output folder (default: benchmarks/results)")
    q.add_argument("--seed", type=int, default=0, help="PSO seed (default 0)")
    q.add_argument("--quick", action="store_true",
                   help="small subset for smoke tests (< 60 s)")
    q.add_argument("--skip-growth", action="store_true", help="skip the growth study")
    q.set_defaults(func=run)
    g = suites.add_parser("growth", help="the whole growth study, every case measured (~20-25 min)",
                          description="Time and peak memory of the exact allocation for T up "
                          "to 100,000 and layouts up to 6 x 6, each case in a fresh process.")
    g.add_argument("--out", default=str(_ROOT / "benchmarks" / "results"), metavar="DIR",
                   help="output folder (default: benchmarks/results)")
    g.add_argument("--case-timeout", type=float, default=3600.0, metavar="S",
                   help="timeout per case [s] (default 3600)")
    g.set_defaults(func=run_growth)
    c = suites.add_parser("coupling", help="how the optimum couples the samples; IPM iterations "
                          "against T (~3 min)",
                          description="Pinned samples, window relaxations and stage-1 "
                          "iterations (banded IPM and Clarabel) of the 2 x 2 trajectory at "
                          "T = 628, 3,000 and 10,000.")
    c.add_argument("--out", default=str(_ROOT / "benchmarks" / "results"), metavar="DIR",
                   help="output folder (default: benchmarks/results)")
    c.add_argument("--lengths", type=int, nargs="+", metavar="T",
                   help="trajectory lengths (default: 628 3000 10000)")
    c.set_defaults(func=run_coupling)
    r = suites.add_parser("robustness", help="the trajectory allocation over many w, K, lengths "
                          "and windows (~8 min); exit 1 if a case is not certified",
                          description="Certified or not, gap, iterations and time of the "
                          "whole-trajectory allocation over a sweep of cases.")
    r.add_argument("--out", default=str(_ROOT / "benchmarks" / "results"), metavar="DIR",
                   help="output folder (default: benchmarks/results)")
    r.set_defaults(func=run_robustness)
    return p


def _progress(desc: str = "bench paper"):
    """A stage callback: tqdm on a terminal, else a timestamped line per stage on stderr."""
    t0 = time.perf_counter()
    if sys.stderr.isatty():
        try:
            from tqdm.auto import tqdm
        except ImportError:
            tqdm = None
        if tqdm is not None:
            bar = tqdm(desc=desc, unit="stage", file=sys.stderr, leave=True)

            def cb(msg: str) -> None:
                bar.set_postfix_str(msg[:70], refresh=False)
                bar.update(1)
                if msg.startswith("done"):
                    bar.close()
                    print(msg, file=sys.stderr)

            return cb

    def line(msg: str) -> None:
        print(f"[{time.perf_counter() - t0:7.1f} s] {msg}", file=sys.stderr, flush=True)

    return line


def run_growth(args) -> int:
    paper = _benchmarks()
    paper.run_growth_benchmark(args.out, case_timeout_s=args.case_timeout,
                               progress=_progress("bench growth"))
    return 0


def run_coupling(args) -> int:
    _benchmarks()  # puts the repository on sys.path if needed
    from benchmarks import coupling

    kw = {"lengths": args.lengths} if args.lengths else {}
    coupling.run_coupling_benchmark(args.out, progress=_progress("bench coupling"), **kw)
    return 0


def run_robustness(args) -> int:
    _benchmarks()
    from benchmarks import robustness

    summary = robustness.run_robustness_benchmark(args.out,
                                                 progress=_progress("bench robustness"))
    return 0 if all(r["status"] == "certified" for r in summary["cases"]) else 1


def run(args) -> int:
    paper = _benchmarks()
    paper.run_paper_benchmark(args.out, seed=args.seed, quick=args.quick,
                              skip_growth=args.skip_growth, progress=_progress())
    return 0
