"""Cold start of the command line against the warm call, measured side by side in one run.

``python -m benchmarks.bench_cold_start [--repeats N] [--out DIR]`` times, for one command
(by default the 2 x 2 whole-trajectory allocation of the paper, ``mcpm allocate --modules 2x2
--method penalty --w 500 --horizon trajectory``):

* the wall time of the command in a fresh process (``subprocess``), best and median of N;
* the wall time of an interpreter that only imports numpy, scipy.linalg and numba, and of one
  that imports the command line (what a fresh process pays before any work);
* the warm in-process time of the same call (``mcpm_cli.main.main(argv)`` after one call).

The ratio fresh / warm is the cold-start cost; its target is at most 2.2. The numba kernel
cache must be warm (the command's first run after an install compiles the kernels once and
says so on stderr); the script runs the command once before timing.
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

COMMAND = ["allocate", "--modules", "2x2", "--method", "penalty", "--w", "500", "--horizon",
           "trajectory", "--quiet"]
TARGET = 2.2


def _fresh(argv: list[str]) -> float:
    t0 = time.perf_counter()
    subprocess.run(argv, check=True, capture_output=True)
    return time.perf_counter() - t0


def _times(argv: list[str], repeats: int) -> list[float]:
    return [_fresh(argv) for _ in range(repeats)]


def run(repeats: int = 7, out_dir=None) -> str:
    """Measure and return the Markdown report (also written to ``cold_start.md``)."""
    py = sys.executable
    with tempfile.TemporaryDirectory() as tmp:
        out_csv = str(Path(tmp) / "f.csv")
        cmd = [py, "-m", "mcpm_cli.main", *COMMAND, "--out", out_csv]
        _fresh(cmd)  # the kernel cache is warm from here on
        fresh = _times(cmd, repeats)
        base = _times([py, "-c", "import numpy, scipy.linalg, numba"], repeats)
        imports = _times([py, "-c", "import mcpm_cli.main as m; m.build_parser()"], repeats)
        from mcpm_cli.main import main

        argv = [*COMMAND, "--out", out_csv]
        main(argv)
        warm = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            main(argv)
            warm.append(time.perf_counter() - t0)
    med = {k: statistics.median(v) for k, v in
           (("fresh", fresh), ("base", base), ("imports", imports), ("warm", warm))}
    ratio = med["fresh"] / med["warm"]
    lines = [
        "# Cold start of the command line", "",
        *machine_markdown(machine_info()),
        f"Command: `mcpm {' '.join(COMMAND)} --out f.csv`; medians of {repeats} runs, "
        "measured in one run of `python -m benchmarks.bench_cold_start`.", "",
        "| what | median [s] | best [s] |", "|---|---|---|",
        f"| fresh process, the whole command | {med['fresh']:.3f} | {min(fresh):.3f} |",
        f"| fresh interpreter importing numpy, scipy.linalg, numba | {med['base']:.3f} | "
        f"{min(base):.3f} |",
        f"| fresh interpreter importing the command line | {med['imports']:.3f} | "
        f"{min(imports):.3f} |",
        f"| warm call in process (`main(argv)`) | {med['warm']:.3f} | {min(warm):.3f} |",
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
