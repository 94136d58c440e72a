"""``mcpm capacity``: the capacity margin along a trajectory.

At every sample, the largest box of wrench perturbations (``s`` newtons on each force axis,
``s L`` newton-metres on each moment axis) that the legs can still add to the required wrench
within their bounds (:func:`allocator.capacity.capacity_margin`), with the legs whose ratings
limit it. Writes ``capacity.csv`` (one row per sample), ``capacity.json`` (the worst sample,
the settings) and ``fig_capacity.png`` (the margin along the trajectory; needs matplotlib)
into ``--out DIR``.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np

__all__ = ["add_parser", "run", "CAPACITY_FILES"]

CAPACITY_FILES = ("capacity.csv", "capacity.json", "fig_capacity.png")


def add_parser(subparsers):
    from .common import add_model_arguments, option_type

    p = subparsers.add_parser("capacity", help="capacity margin along a trajectory: the "
                              "wrench the legs can still add within their bounds",
                              description=__doc__.split("\n\n")[0])
    add_model_arguments(p)
    p.add_argument("--lower", default="-3000", metavar="N",
                   help="lower force bound [N], a value or one per leg (default -3000)")
    p.add_argument("--upper", default="3000", metavar="N",
                   help="upper force bound [N] (default 3000)")
    p.add_argument("--moment-length", type=option_type("--moment-length"), default=None,
                   metavar="L", help="characteristic length [m]: a moment of L N·m weighs as "
                   "a force of 1 N (default: the model's moment scale, 0.5 m)")
    p.add_argument("--passive", metavar="LEGS", help="failed legs (force zero): labels or "
                   "indices, comma-separated")
    p.add_argument("--out", default="mcpm-capacity", metavar="DIR",
                   help="output folder, created if missing (default: ./mcpm-capacity)")
    p.set_defaults(func=run)
    return p


def _passive(model, text: str | None) -> list[int]:
    from .common import leg_index

    if text is None:
        return []
    return sorted({leg_index(model, item.strip(), "--passive") for item in text.split(",")})


def run(args) -> int:
    from allocator.capacity import capacity_margin
    from dynamics import inverse_dynamics, paper_trajectory, read_trajectory_csv
    from dynamics.cosim_report import _png
    from dynamics.textfile import write_files
    from dynamics.trajectory import csv_writer

    from .common import build_model, check_output_dir, finite_leg_bounds, input_files

    check_output_dir(args.out, files=CAPACITY_FILES, inputs=input_files(args))
    model = build_model(args)
    traj = read_trajectory_csv(args.trajectory) if args.trajectory else paper_trajectory()
    n = model.n_legs
    lo, hi = finite_leg_bounds(model, args.lower, args.upper, "the capacity")
    passive = _passive(model, args.passive)
    L = model.moment_scale if args.moment_length is None else args.moment_length
    dyn = inverse_dynamics(model, traj)
    t0 = time.perf_counter()
    cap = capacity_margin(dyn.J, dyn.b, lo, hi, moment_length=L, passive=passive)
    wall = time.perf_counter() - t0
    labels = list(model.leg_labels)
    w = cap.worst
    top = np.argsort(-cap.sensitivity[w])[:6]
    summary = {
        "samples": len(traj), "legs": n, "moment_length_m": L,
        "lower_N": [float(v) for v in lo], "upper_N": [float(v) for v in hi],
        "passive": [labels[k] for k in passive],
        "min_margin_N": float(cap.margin[w]), "worst_sample": w + 1,
        "worst_t_s": float(traj.t[w]), "worst_direction": [int(v) for v in cap.direction[w]],
        "worst_binding": [labels[k] for k in top if cap.binding[w, k]],
        "worst_sensitivity": [float(cap.sensitivity[w, k]) for k in top if cap.binding[w, k]],
        "infeasible_samples": int((~cap.feasible).sum()),
        "max_gap_N": float(cap.gap.max()), "fallbacks": cap.fallbacks,
        "pivots": cap.pivots, "wall_time_s": wall,
    }
    binding = [";".join(labels[k] for k in np.argsort(-cap.sensitivity[t])[:6]
                        if cap.binding[t, k]) for t in range(len(traj))]
    header = ["t", "margin_N", "bound_N", "feasible", *(f"v_{c}" for c in
                                                         ("fx", "fy", "fz", "mx", "my", "mz")),
              "binding_legs"]
    data = np.column_stack([traj.t, cap.margin, cap.bound, cap.feasible, cap.direction,
                            cap.binding.sum(axis=1)])
    out = Path(args.out)
    fig = _figure(traj.t, cap, summary, model)
    with write_files(out) as files:
        files.write(out / CAPACITY_FILES[0], _csv(header, data, binding, csv_writer))
        files.write(out / CAPACITY_FILES[1], json.dumps(summary, indent=2) + "\n")
        if fig is not None:
            files.write(out / CAPACITY_FILES[2], _png(fig), binary=True)
    print(f"capacity {len(traj)} samples of the {model.rows} x {model.cols} layout in "
          f"{wall:.2f} s (moment length {L:g} m" + (f", passive {', '.join(summary['passive'])}"
                                                   if passive else "") + ")")
    if summary["infeasible_samples"]:
        print(f"margin   {summary['infeasible_samples']} samples infeasible within the bounds")
    print(f"margin   min {cap.margin[w]:.2f} N at sample {w + 1} (t = {traj.t[w]:g} s), "
          f"limited by {', '.join(summary['worst_binding'][:3])}; certified to "
          f"{summary['max_gap_N']:.2g} N")
    if fig is None:
        print("note: no figure (matplotlib is not installed: pip install 'mcpm-alloc[sim]')",
              file=sys.stderr)
    print(f"wrote    {out}", file=sys.stderr)
    return 0


def _csv(header, data, binding, csv_writer):
    """The CSV: the numeric columns, then the binding legs (the six that limit the margin
    most, by sensitivity) as one text column."""
    numeric = csv_writer(header[:-1], data[:, :-1])

    def write(fh):
        import io

        buf = io.StringIO()
        numeric(buf)
        lines = buf.getvalue().splitlines()
        fh.write(lines[0] + ",binding_legs,top_binding\n")
        for line, count, legs in zip(lines[1:], data[:, -1], binding, strict=True):
            fh.write(f"{line},{int(count)},{legs}\n")

    return write


def _figure(t, cap, summary, model):
    try:
        import matplotlib
    except ImportError:
        return None
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 4))
    ax.plot(t, cap.margin, lw=1.2, label="capacity margin")
    w = cap.worst
    ax.plot([t[w]], [cap.margin[w]], "o", color="C3",
            label=f"worst: {cap.margin[w]:.1f} N at t = {t[w]:g} s")
    ax.axhline(0.0, color="0.5", lw=0.8)
    ax.set_xlabel("t [s]")
    ax.set_ylabel(f"margin s [N; moments s x {summary['moment_length_m']:g} m]")
    extra = f", passive {', '.join(summary['passive'])}" if summary["passive"] else ""
    ax.set_title(f"{model.rows} x {model.cols}: wrench box the legs can still add{extra}",
                 fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig

