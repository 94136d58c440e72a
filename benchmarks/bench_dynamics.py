"""Speed of ``inverse_dynamics`` (kinematics + J + b, with the stroke and conditioning checks).

Layouts 1x2, 2x2 and 6x6 on the paper trajectory (628 samples) and on it resampled to
100,000 samples (``traj.resample``). Reports wall-clock times and writes ``dynamics_speed.md``
into the output folder (default ``./mcpm-bench/dynamics``). The 100,000-sample runs are also
timed in chunks of 4096 samples (memory traffic of the (T, n, 3, 3) temporaries makes one big
call super-linear).

Run: ``python -m benchmarks.bench_dynamics [--full] [--out DIR]`` (``--full`` adds 6x6 with
100,000 samples in one call: minutes and several GB).
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time

import numpy as np

from benchmarks.common import prepare_out_dir
from dynamics import (
    DynamicsError,
    Trajectory,
    inverse_dynamics,
    paper_model,
    paper_trajectory,
)

LAYOUTS = ["1x2", "2x2", "6x6"]
BIG = 100_000
CHUNK = 4096


def best_time(fn, repeats: int) -> float:
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def chunks(traj: Trajectory, size: int):
    for i in range(0, len(traj), size):
        sl = slice(i, i + size)
        yield Trajectory(traj.t[sl], traj.q[sl], traj.qd[sl], traj.qdd[sl])


def admissible(model, traj) -> bool:
    try:
        inverse_dynamics(model, traj, check=True)
    except DynamicsError as err:
        print(f"note: {model.rows}x{model.cols}: {err}", file=sys.stderr)
        return False
    return True


def main(full: bool = False, out_dir=None) -> str:
    """Time every case, write ``dynamics_speed.md`` into ``out_dir`` and return its text."""
    paper = paper_trajectory()
    big = paper.resample(BIG)
    big_parts = list(chunks(big, CHUNK))
    rows, notes = [], []
    for layout in LAYOUTS:
        model = paper_model(layout)
        ok = admissible(model, paper)
        if not ok:
            notes.append(
                f"{layout}: the paper trajectory leaves the leg stroke "
                f"[{model.module.leg.min_length}, {model.module.leg.max_length}] m "
                "(checks raise PoseError), so it is timed with check=False only."
            )
        checks = (True, False) if ok else (False,)
        for check in checks:
            cases = [
                ("paper", 7, lambda m=model, c=check: inverse_dynamics(m, paper, c), 628),
                (
                    f"resampled, chunks of {CHUNK}",
                    1,
                    lambda m=model, c=check: [inverse_dynamics(m, tr, c) for tr in big_parts],
                    BIG,
                ),
            ]
            if model.n_legs <= 24 or full:
                cases.append(
                    (
                        "resampled, one call",
                        1,
                        lambda m=model, c=check: inverse_dynamics(m, big, c),
                        BIG,
                    )
                )
            for name, reps, fn, T in cases:
                dt = best_time(fn, reps)
                rows.append((layout, model.n_legs, name, check, T, dt, T / dt))
                print(f"{layout} {name} check={check}: {dt:.4f} s", file=sys.stderr)
    t22 = next(r[5] for r in rows if r[0] == "2x2" and r[2] == "paper" and r[3])
    lines = [
        "# inverse_dynamics speed",
        "",
        f"Machine: {platform.machine()}, {os.cpu_count()} CPUs, Python "
        f"{platform.python_version()}, numpy {np.__version__}. Wall clock; best of 7 for the "
        "628-sample paper trajectory, one run for 100,000 samples. `check` = stroke and "
        'condition-number checks (an SVD per sample). "chunks": the same 100,000 samples '
        f"passed as consecutive slices of {CHUNK}.",
        "",
        "| layout | legs | trajectory | check | samples | time (s) | samples/s |",
        "|---|---|---|---|---|---|---|",
    ]
    for layout, n, name, check, T, dt, sps in rows:
        lines.append(
            f"| {layout} | {n} | {name} | {'yes' if check else 'no'} | {T:,} | "
            f"{dt:.4f} | {sps:,.0f} |"
        )
    lines += [
        "",
        f"2x2 on the paper trajectory (with checks): {t22 * 1e3:.1f} ms "
        f"(target < 100 ms): {'OK' if t22 < 0.1 else 'TOO SLOW'}.",
        "",
    ]
    if not full:
        lines += [
            "6x6 with 100,000 samples in one call is skipped by default (it needs "
            "several GB for the (T, n, 3, 3) leg-inertia arrays; run with `--full`).",
            "",
        ]
    lines += [f"Note: {n}" for n in notes] + [""]
    text = "\n".join(lines)
    out = prepare_out_dir(out_dir, "dynamics")
    (out / "dynamics_speed.md").write_text(text)
    print(text)
    return text


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--full", action="store_true",
                    help="add 6x6 with 100,000 samples in one call (minutes, several GB)")
    ap.add_argument("--out", default=None, metavar="DIR",
                    help="output folder (default: ./mcpm-bench/dynamics)")
    args = ap.parse_args()
    main(full=args.full, out_dir=args.out)
