"""Cold start of the command line against the warm call, measured side by side in one run.

``python -m benchmarks.bench_cold_start [--repeats N] [--out DIR]`` times, for one command
(by default the 2 x 2 whole-trajectory allocation of the paper, ``mcpm allocate --modules 2x2
--method penalty --w 500 --horizon trajectory``):

* the wall time of the command in a fresh process (``subprocess``), best and median of N;
* the wall time of an interpreter that only imports numpy, scipy.linalg and numba, of one that
  imports the library and runs one cached kernel (numba's start-up, paid once per process),
  and of ``mcpm --help`` (what a fresh process of the command pays before any work);
* the warm in-process time of the same work done by the library's own functions (the model,
  the trajectory, the inverse dynamics, :func:`allocator.allocate` and the force CSV, as the
  command does them), after one untimed call.

The ratio fresh / warm is the cold-start cost; its target is at most 2.2. The numba kernel
cache must be warm (the command's first run after an install compiles the kernels once and
says so on stderr); the script runs the command once before timing. The command runs only as
a subprocess: the benchmarks do not import the command line (which imports them).
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from benchmarks.common import default_out_dir, machine_info, machine_markdown

LAYOUT, W = "2x2", 500.0
COMMAND = ["allocate", "--modules", LAYOUT, "--method", "penalty", "--w", f"{W:g}", "--horizon",
           "trajectory", "--quiet"]
TARGET = 2.2
_ONE_KERNEL = ("import numpy as np; from allocator.backends.banded_ipm.elementwise import "
               "step_lengths; w = np.ones(4); step_lengths(w, -w, w, -w)")
"""A fresh interpreter that imports the IPM kernels' module (numba, and the ``allocator``
package it belongs to) and runs one cached kernel: numba's own start-up (its import, scipy's
BLAS it loads, and its compiler target, built once per process before any cached kernel runs)
plus the library's imports."""


def _warm(out_csv: str) -> None:
    """The command's work by the library's functions in this process: the paper's model and
    trajectory, the inverse dynamics, the whole-trajectory penalty allocation and the force
    CSV (without progress bars, as the command runs in the fresh-process measurement)."""
    import numpy as np

    from allocator import AllocationProblem, allocate
    from dynamics import inverse_dynamics, paper_model, paper_trajectory
    from dynamics.trajectory import write_csv_atomic

    traj = paper_trajectory()
    dyn = inverse_dynamics(paper_model(LAYOUT), traj)
    problem = AllocationProblem(dyn.J, dyn.b, t=traj.t)
    res = allocate(problem, "penalty", w=W, horizon="trajectory", progress=False)
    write_csv_atomic(out_csv, ["t", *dyn.labels], np.column_stack([problem.t, res.forces]))


def _fresh(argv: list[str]) -> float:
    t0 = time.perf_counter()
    subprocess.run(argv, check=True, capture_output=True)
    return time.perf_counter() - t0


def run(repeats: int = 7, out_dir=None) -> str:
    """Measure and return the Markdown report (also written to ``cold_start.md``).

    The five measurements are interleaved, one of each per round, so that a change in the
    machine's speed during the run (a shared or throttled host) weighs on all of them alike;
    each timed warm call follows an untimed one, so it does not pay for the caches the fresh
    processes of its round evicted.
    """
    py = sys.executable
    with tempfile.TemporaryDirectory() as tmp:
        out_csv = str(Path(tmp) / "f.csv")
        mcpm = [py, "-m", "mcpm_cli.main"]  # the ``mcpm`` command, in this interpreter
        cmd = [*mcpm, *COMMAND, "--out", out_csv]
        _fresh(cmd)  # the kernel cache is warm from here on
        _fresh([py, "-c", _ONE_KERNEL])
        warm_csv = str(Path(tmp) / "warm.csv")
        _warm(warm_csv)
        fresh, base, kernel, imports, warm = [], [], [], [], []
        for _ in range(repeats):
            fresh.append(_fresh(cmd))
            base.append(_fresh([py, "-c", "import numpy, scipy.linalg, numba"]))
            kernel.append(_fresh([py, "-c", _ONE_KERNEL]))
            imports.append(_fresh([*mcpm, "--help"]))
            _warm(warm_csv)
            t0 = time.perf_counter()
            _warm(warm_csv)
            warm.append(time.perf_counter() - t0)
    med = {k: statistics.median(v) for k, v in
           (("fresh", fresh), ("base", base), ("kernel", kernel), ("imports", imports),
            ("warm", warm))}
    ratio = med["fresh"] / med["warm"]
    lines = [
        "# Cold start of the command line", "",
        *machine_markdown(machine_info()),
        f"Command: `mcpm {' '.join(COMMAND)} --out f.csv`; medians of {repeats} rounds, "
        "each round one of every measurement, in one run of "
        "`python -m benchmarks.bench_cold_start`.", "",
        "| what | median [s] | best [s] |", "|---|---|---|",
        f"| fresh process, the whole command | {med['fresh']:.3f} | {min(fresh):.3f} |",
        f"| fresh interpreter importing numpy, scipy.linalg, numba | {med['base']:.3f} | "
        f"{min(base):.3f} |",
        f"| fresh interpreter running one cached kernel (numba's start-up, library imported) | "
        f"{med['kernel']:.3f} | {min(kernel):.3f} |",
        f"| fresh process, `mcpm --help` (the command line's start-up) | "
        f"{med['imports']:.3f} | {min(imports):.3f} |",
        f"| warm in process, the library's functions doing the command's work | "
        f"{med['warm']:.3f} | {min(warm):.3f} |",
        "",
        f"Fresh / warm: **{ratio:.2f}** (target at most {TARGET}).", "",
    ]
    text = "\n".join(lines)
    out = default_out_dir("cold_start") if out_dir is None else Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    (out / "cold_start.md").write_text(text)
    return text


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--out", default=None, metavar="DIR",
                    help="output folder (default ./mcpm-bench/cold_start)")
    a = ap.parse_args(argv)
    print(run(a.repeats, a.out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
