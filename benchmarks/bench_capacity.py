"""Capacity margin along the paper trajectory at every layout, and its anchor.

For 1x2 ... 6x6 (Eq. (27), 628 samples, bounds +-3000 N, L = 0.5 m): the time of
:func:`allocator.capacity.capacity_margin` (the best of three, after a warm-up), its pivots,
fallbacks and largest certified gap; then the zonotope's facets by pycapacity's
hyperplane-shifting method, timed, and the largest relative difference of the margins, on 1x2
at every sample and on 2x2 at ``--facet-samples`` samples.

``python -m benchmarks.bench_capacity [--layouts 1x2,2x2] [--facet-samples 1] [--out DIR]``
writes ``capacity.md`` and ``capacity.json``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np

from .common import json_default, machine_info, machine_markdown, prepare_out_dir

__all__ = ["run", "main", "LAYOUTS"]

LAYOUTS = ("1x2", "2x2", "3x3", "4x4", "6x6")
BOUND = 3000.0  # [N]
L = 0.5  # [m]


def _dynamics(layout):
    from dynamics import inverse_dynamics, paper_model, paper_trajectory

    return inverse_dynamics(paper_model(layout), paper_trajectory())


def _facets(J, b):
    """``(margin, facets, seconds)`` of one sample from the zonotope's facets."""
    from pycapacity.algorithms import hyper_plane_shift_method

    n = J.shape[1]
    D = np.array([1.0, 1.0, 1.0, L, L, L])
    t0 = time.perf_counter()
    H, d = hyper_plane_shift_method(J, -BOUND * np.ones(n), BOUND * np.ones(n))
    wall = time.perf_counter() - t0
    H, d = np.asarray(H), np.asarray(d).ravel()
    return float(np.min((d - H @ b) / np.abs(H * D).sum(axis=1))), len(d), wall


def run(layouts=LAYOUTS, facet_samples: int = 1, out_dir=None, log=print) -> dict:
    from allocator.capacity import capacity_margin

    out = prepare_out_dir(out_dir, "capacity")
    rows = []
    for layout in layouts:
        dyn = _dynamics(layout)
        capacity_margin(dyn.J[:2], dyn.b[:2], -BOUND, BOUND, moment_length=L)  # compile, load
        times = []
        for _ in range(3):
            t0 = time.perf_counter()
            cap = capacity_margin(dyn.J, dyn.b, -BOUND, BOUND, moment_length=L)
            times.append(time.perf_counter() - t0)
        row = {"layout": layout, "legs": dyn.n_legs, "seconds": min(times),
               "pivots": cap.pivots, "fallbacks": cap.fallbacks,
               "max_gap_N": float(cap.gap.max()), "min_margin_N": float(cap.margin.min()),
               "worst_sample": cap.worst + 1}
        check = {"1x2": range(len(dyn.t)), "2x2": np.linspace(0, len(dyn.t) - 1,
                                                              facet_samples).astype(int)}
        if layout in check and len(check[layout]):
            diffs, walls, nf = [], [], 0
            for t in check[layout]:
                m, nf, wall = _facets(dyn.J[t], dyn.b[t])
                diffs.append(abs(cap.margin[t] - m) / abs(m))
                walls.append(wall)
            row.update(facets=nf, facet_samples=len(diffs), facet_seconds=float(np.mean(walls)),
                       facet_agreement=float(max(diffs)))
        rows.append(row)
        log(f"{layout}: {row['seconds']:.3f} s, {row['pivots']} pivots, gap "
            f"{row['max_gap_N']:.1e} N" + (f"; facets {row['facets']}, "
                                           f"{row['facet_seconds']:.2f} s a sample, agree "
                                           f"{row['facet_agreement']:.1e}"
                                           if "facets" in row else ""))
    summary = {"machine": machine_info(), "bound_N": BOUND, "moment_length_m": L,
               "rows": rows}
    (out / "capacity.json").write_text(json.dumps(summary, indent=1, default=json_default))
    (out / "capacity.md").write_text(_markdown(summary, layouts, facet_samples))
    return summary


def _markdown(s: dict, layouts, facet_samples) -> str:
    lines = ["# Capacity margin along the paper trajectory", "", *machine_markdown(s["machine"]),
             f"Eq. (27), 628 samples, bounds +-{s['bound_N']:g} N, L = {s['moment_length_m']:g} "
             f"m; `python -m benchmarks.bench_capacity --layouts {','.join(layouts)} "
             f"--facet-samples {facet_samples}`. *Time*: `capacity_margin` over the whole "
             "trajectory (64 LPs a sample), the best of three after a warm-up. *Facets*: "
             "pycapacity's hyperplane-shifting method on the samples stated, its time per "
             "sample, and the largest relative difference of the two margins.", "",
             "| layout | legs | time [s] | pivots | fallbacks | max gap [N] | min margin [N] "
             "| worst sample | facets | facet samples | facets' time a sample [s] "
             "| agreement |", "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in s["rows"]:
        f = (f"{r['facets']:,} | {r['facet_samples']} | {r['facet_seconds']:.2f} | "
             f"{r['facet_agreement']:.1e}" if "facets" in r else " | | | ")
        lines.append(f"| {r['layout']} | {r['legs']} | {r['seconds']:.3f} | {r['pivots']:,} | "
                     f"{r['fallbacks']} | {r['max_gap_N']:.1e} | {r['min_margin_N']:.2f} | "
                     f"{r['worst_sample']} | {f} |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--layouts", default=",".join(LAYOUTS))
    p.add_argument("--facet-samples", type=int, default=1,
                   help="2x2 samples checked against the facets (about 220 s each)")
    p.add_argument("--out", default=None)
    a = p.parse_args(argv)
    run(tuple(a.layouts.split(",")), a.facet_samples, a.out,
        log=lambda m: print(m, file=sys.stderr))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
