"""``mcpm plan --fastest``: the fastest move along a trajectory's path within the force bounds.

Re-times the path of the trajectory (its geometry) from rest to rest in the shortest time such
that an allocation within ``--lower``/``--upper`` exists at every grid point (TOPP-RA with the
leg forces as LP variables, :func:`control.fastest.fastest_move`), then checks it: the exact
min-max allocation of the re-timed trajectory stays within the bounds at every sample, and the
same move 1 % faster does not. Writes ``fastest.csv`` (the re-timed trajectory, the format of
``mcpm trajectory``: it can be allocated with ``mcpm allocate --trajectory``), ``fastest.json``
and ``fig_fastest.png`` (the path speed against the controllable sets; needs matplotlib).

With ``--cosim`` the move is also run in the co-simulation (:func:`control.fastest.confirm_fastest`:
the exact motion and an exact allocation between grid points, the motion legs' forces
compared with the min-max allocation at the left limit of every grid point, the tolerances of
``mcpm cosim``); its summary goes into ``fastest.json`` and the exit code is 1 if it misses a
tolerance.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

__all__ = ["add_parser", "run", "PLAN_FILES"]

PLAN_FILES = ("fastest.csv", "fastest.json", "fig_fastest.png")


def add_parser(subparsers):
    from .common import add_model_arguments, option_type

    p = subparsers.add_parser("plan", help="the fastest move along a trajectory's path within "
                              "the force bounds (TOPP-RA)",
                              description=__doc__.split("\n\n")[0])
    add_model_arguments(p)
    p.add_argument("--fastest", action="store_true", required=True,
                   help="re-time the path for the shortest move from rest to rest")
    p.add_argument("--lower", default="-3000", metavar="N",
                   help="lower force bound [N], a value or one per leg (default -3000)")
    p.add_argument("--upper", default="3000", metavar="N",
                   help="upper force bound [N] (default 3000)")
    p.add_argument("--grid", type=option_type("--grid"), default=200, metavar="N",
                   help="intervals of the path grid (default 200)")
    p.add_argument("--cosim", action="store_true",
                   help="confirm the move in the MuJoCo co-simulation (5 us step, about 30 s "
                   "on 2 x 2; needs the sim extra)")
    p.add_argument("--out", default="mcpm-plan", metavar="DIR",
                   help="output folder, created if missing (default: ./mcpm-plan)")
    p.set_defaults(func=run)
    return p


def run(args) -> int:
    from control.fastest import check_fastest, fastest_move
    from dynamics import paper_trajectory, read_trajectory_csv
    from dynamics.cosim_report import _png
    from dynamics.textfile import write_files
    from dynamics.trajectory import _D1, _D2, POSE_COLUMNS, csv_writer

    from .common import build_model, check_output_dir, finite_leg_bounds, input_files

    if args.cosim:
        import importlib

        from .extras import MissingExtraError

        try:
            importlib.import_module("mujoco")
        except ModuleNotFoundError as err:
            raise MissingExtraError("plan --cosim", "mujoco", "sim") from err
    check_output_dir(args.out, files=PLAN_FILES, inputs=input_files(args))
    model = build_model(args)
    traj = read_trajectory_csv(args.trajectory) if args.trajectory else paper_trajectory()
    lo, hi = finite_leg_bounds(model, args.lower, args.upper, "the fastest move", strict=True)
    res = fastest_move(model, traj, lo, hi, grid=args.grid)
    check = check_fastest(model, res, lo, hi)
    summary = {"duration_s": res.duration, "nominal_duration_s": float(traj.t[-1] - traj.t[0]),
               "grid": args.grid, "lower_N": [float(v) for v in lo],
               "upper_N": [float(v) for v in hi],
               **{k: v for k, v in check.items() if k != "forces"}}
    fails = None
    if args.cosim:
        from control.fastest import confirm_fastest

        cos = confirm_fastest(model, res, lo, hi)
        fails = cos.failures()
        summary["cosim"] = {**cos.summary(), "compared_at": "left limits of the grid points",
                            "passed": not fails}
    tr = res.trajectory
    header = ["t", *POSE_COLUMNS, *_D1, *_D2]
    out = Path(args.out)
    fig = _figure(res, summary)
    with write_files(out) as files:
        files.write(out / PLAN_FILES[0], csv_writer(header, np.column_stack(
            [tr.t, tr.q, tr.qd, tr.qdd])))
        files.write(out / PLAN_FILES[1], json.dumps(summary, indent=2) + "\n")
        if fig is not None:
            files.write(out / PLAN_FILES[2], _png(fig), binary=True)
    print(f"fastest  {res.duration:.4f} s from rest to rest along the path "
          f"({summary['nominal_duration_s']:g} s as given), {args.grid} intervals")
    print(f"check    min-max within the bounds at every sample: H = {check['H_N']:.2f} N "
          f"(gap {check['gap']:.1e}); 1 % faster: "
          + ("infeasible from sample " + str(check["faster_infeasible_sample"])
             if check["faster_infeasible_sample"] else "still feasible"))
    if fails is not None:
        c = summary["cosim"]
        print(f"cosim    {c['samples']} grid points: position {c['max_position_error_m']:.2e} m, "
              f"attitude {c['max_attitude_error_rad']:.2e} rad, motion-leg force "
              f"{c['force_error_max_relative']:.2e} (RMS {c['force_error_rms_relative']:.2e}) "
              f"of max |F|: " + ("passed" if not fails else "FAILED"))
    if fig is None:
        print("note: no figure (matplotlib is not installed: pip install 'mcpm-alloc[sim]')",
              file=sys.stderr)
    print(f"wrote    {out}", file=sys.stderr)
    if fails:
        print("error: co-simulation does not confirm the forces: " + "; ".join(fails),
              file=sys.stderr)
        return 1
    return 0


def _figure(res, summary):
    try:
        import matplotlib
    except ImportError:
        return None
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    mv = res.move
    fig, ax = plt.subplots(figsize=(8, 4))
    ax.fill_between(mv.s, np.sqrt(mv.controllable[:, 0]), np.sqrt(mv.controllable[:, 1]),
                    color="C0", alpha=0.2, label="controllable: ds/dt reachable to rest")
    ax.plot(mv.s, np.sqrt(mv.x), color="C3", lw=1.2, label="fastest move")
    ax.set_xlabel("s (path parameter)")
    ax.set_ylabel("ds/dt [1/s]")
    ax.set_title(f"Fastest move: {summary['duration_s']:.4f} s within the bounds "
                 f"(H = {summary['H_N']:.0f} N)", fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig

