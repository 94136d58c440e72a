"""The target-gap mode against its targets: certified gap, time and peak memory at long T.

``python -m benchmarks.bench_target_gap [--lengths 10000,100000] [--gaps 1e-3,1e-4]
[--out DIR]`` runs ``allocate(problem, "penalty", w=500, horizon="trajectory", gap=g)`` on the
paper's 2 x 2 trajectory resampled to each length, every case in a fresh process (the growth
study's :func:`~benchmarks.paper.growth.growth_case`: build, solve, peak RSS over the process
after imports), and writes ``target_gap.md`` and ``target_gap.json``: the stride kept, its IPM
iterations, the certified gap, and the growth of the time from the shortest to the longest
trajectory per target. The exact optimum is not solved here; the growth study has it beside
the ``gap=1e-3`` rows.
"""

from __future__ import annotations

import argparse
import sys
import time

from benchmarks.common import (
    Reporter,
    case_outcome,
    machine_info,
    machine_markdown,
    prepare_out_dir,
    run_in_subprocess,
    write_summary,
)
from benchmarks.paper.growth import MEMORY_NOTE, growth_case

W = 500.0


def run(lengths=(10_000, 100_000), gaps=(1e-3, 1e-4), timeout_s: float = 1800.0,
        out_dir=None, progress=True) -> str:
    """Measure every (gap, T) case and return the Markdown report (also written to files)."""
    out = prepare_out_dir(out_dir, "target_gap")
    t0 = time.perf_counter()
    rows = []
    cases = [(gap, T) for gap in gaps for T in lengths]
    with Reporter(progress, total=len(cases)) as rep:
        for gap, T in cases:
            rep(f"target gap {gap:g}, T = {T:,}")
            status, res = run_in_subprocess(growth_case, ("2x2", T, "fast", W, gap), timeout_s)
            rows.append({"gap_target": gap, "status": status,
                         **case_outcome(status, res, timeout_s, T=T)})
        text = _markdown(rows, gaps, time.perf_counter() - t0)
        write_summary(out, "target_gap", {"machine": machine_info(), "rows": rows}, text)
        rep.done(f"results in {out}")
    return text


def _markdown(rows: list, gaps, wall_s: float) -> str:
    lines = ["# Target-gap mode at long T", "", *machine_markdown(machine_info()),
             f"2 x 2, paper trajectory resampled to T samples, penalty w = {W:g}: "
             "`allocate(problem, 'penalty', w=500, horizon='trajectory', gap=g)`, each case in a "
             f"fresh process. Memory: {MEMORY_NOTE}. Command: `python -m "
             f"benchmarks.bench_target_gap`; wall time {wall_s:.0f} s.", "",
             "| target gap | T | solve [s] | build [s] | stride: IPM iterations | peak RSS delta "
             "[MB] | V [N] | certified gap |", "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        if r["status"] != "ok":
            lines.append(f"| {r['gap_target']:g} | {r['T']:,} | {r['status']} | | | | | |")
            continue
        lines.append(f"| {r['gap_target']:g} | {r['T']:,} | {r['solve_s']:.2f} | "
                     f"{r['build_s']:.2f} | {r['iterations']} | {r['peak_rss_delta_mb']:,.0f} | "
                     f"{r['V']:.4f} | {r['gap']:.1e} |")
    lines.append("")
    for gap in gaps:
        done = sorted((r["T"], r["solve_s"]) for r in rows
                      if r["gap_target"] == gap and r["status"] == "ok")
        if len(done) >= 2:
            (T0, s0), (T1, s1) = done[0], done[-1]
            lines.append(f"- target {gap:g}: time from T = {T0:,} to {T1:,} grows "
                         f"{s1 / s0:.1f}x (T grows {T1 / T0:.0f}x).")
    lines.append("")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--lengths", default="10000,100000",
                    help="comma-separated trajectory lengths (default 10000,100000)")
    ap.add_argument("--gaps", default="1e-3,1e-4",
                    help="comma-separated target gaps (default 1e-3,1e-4)")
    ap.add_argument("--timeout", type=float, default=1800.0, help="per case [s]")
    ap.add_argument("--out", default=None, metavar="DIR",
                    help="output folder (default ./mcpm-bench/target_gap)")
    a = ap.parse_args(argv)
    lengths = tuple(int(x) for x in a.lengths.split(","))
    gaps = tuple(float(x) for x in a.gaps.split(","))
    print(run(lengths, gaps, a.timeout, a.out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
