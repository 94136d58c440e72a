"""``python -m benchmarks.paper [--out DIR] [--seed N] [--quick] [--skip-growth]``."""

from __future__ import annotations

import argparse

from ..common import stage_display
from . import __doc__ as _doc
from .suite import run_paper_benchmark


def main(argv=None) -> int:
    """Parse the options and run :func:`~benchmarks.paper.run_paper_benchmark`."""
    ap = argparse.ArgumentParser(prog="python -m benchmarks.paper",
                                 description=_doc.splitlines()[0])
    ap.add_argument("--out", default=None, metavar="DIR",
                    help="output folder (default: ./mcpm-bench/paper)")
    ap.add_argument("--seed", type=int, default=0, help="PSO seed (default 0)")
    ap.add_argument("--quick", action="store_true", help="small subset for smoke tests")
    ap.add_argument("--skip-growth", action="store_true", help="leave out the growth study")
    a = ap.parse_args(argv)
    run_paper_benchmark(a.out, a.seed, a.quick, a.skip_growth,
                        progress=stage_display("bench paper"))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
