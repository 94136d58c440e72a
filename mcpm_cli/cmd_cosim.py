"""``mcpm cosim``: drive the machine in MuJoCo with allocated forces and compare (Figs 5-7).

Forces come from a force CSV (``--forces F.csv``, as ``mcpm allocate`` writes it) or from the
allocation options given inline (default: the exact penalty allocation, w = 500, step
horizon). Six legs, those of ``--motion-module`` (default: the last module), follow the
inverse-kinematics motion; the others are driven by the forces. Writes ``cosim.csv``,
``cosim.json`` and the figures ``fig_cosim_pose.png`` and ``fig_cosim_forces.png`` into
``--out DIR``. Exit 1 if the simulation misses a tolerance (the files are still written: they
are the report). ``--open-loop`` drives every leg by force and reports how fast the platform
leaves the path.
"""

from __future__ import annotations

import sys
from pathlib import Path

from .common import UsageError, add_model_arguments, build_problem, error

__all__ = ["add_parser", "run"]


def add_parser(sub):
    p = sub.add_parser("cosim", help="co-simulate an allocation in MuJoCo (the paper's Figs 5-7)",
                       description=__doc__.split("\n\n")[0])
    add_model_arguments(p)
    src = p.add_argument_group("forces (a file, or an allocation)")
    src.add_argument("--forces", metavar="FILE", help="force CSV (the format of mcpm allocate)")
    src.add_argument("--method", choices=["mp", "least_norm", "minmax", "penalty",
                                          "constrained"],
                     help="allocate inline (default without --forces: penalty)")
    src.add_argument("--w", type=float, default=None, help="penalty coefficient (default 500)")
    src.add_argument("--horizon", choices=["step", "trajectory"], default="step")
    src.add_argument("--optimizer", choices=["exact", "pso"], default="exact")
    src.add_argument("--seed", type=int, default=0, help="PSO seed")
    src.add_argument("--max-mutation", type=float, help="K [N] (constrained)")
    src.add_argument("--solver", help="allocation backend")
    p.add_argument("--motion-module", metavar="IJ", help="motion-driven module, e.g. 12 "
                   "(default: the last one)")
    p.add_argument("--timestep", type=float, default=1e-3, help="integrator step [s] "
                   "(default 0.001)")
    p.add_argument("--open-loop", action="store_true", help="drive every leg by force and "
                   "stop once the platform drifts by --drift")
    p.add_argument("--drift", type=float, default=1e-3, metavar="M",
                   help="open-loop drift limit [m] (default 0.001)")
    p.add_argument("--out", default="mcpm-cosim", metavar="DIR",
                   help="output folder (default: ./mcpm-cosim)")
    p.set_defaults(func=run)


def _forces(args, model, traj, problem):
    """``(forces (T, n), description)`` from the file or the inline allocation."""
    inline = args.method is not None or args.w is not None
    if args.forces and inline:
        raise UsageError("give either --forces FILE or allocation options, not both")
    if args.forces:
        from dynamics.forcefile import read_force_csv

        return read_force_csv(args.forces, model.leg_labels, traj.t), f"file {args.forces}"
    from allocator import allocate

    method = args.method or "penalty"
    w = 500.0 if args.w is None else args.w
    if method == "constrained" and args.max_mutation is None:
        raise UsageError("--method constrained needs --max-mutation K")
    if args.optimizer == "pso" and (method != "penalty" or args.horizon != "step"):
        raise UsageError("--optimizer pso needs --method penalty --horizon step")
    res = allocate(problem, method, w=w if method == "penalty" else 0.0, horizon=args.horizon,
                   max_mutation=args.max_mutation, solver=args.solver,
                   optimizer=args.optimizer, seed=args.seed)
    what = f"{method}" + (f", w = {w:g}, horizon {args.horizon}, {args.optimizer}"
                          if method == "penalty" else "")
    return res.forces, f"allocation: {what}"


def run(args) -> int:
    from dynamics import paper_trajectory, read_trajectory_csv
    from dynamics.cosim import CosimSettings, cosimulate, open_loop
    from dynamics.cosim_report import write_cosim, write_open_loop

    from .common import build_model

    if not args.timestep > 0:
        raise UsageError("--timestep must be > 0")
    model = build_model(args)
    traj = read_trajectory_csv(args.trajectory) if args.trajectory else paper_trajectory()
    problem, _, _ = build_problem(args)
    forces, source = _forces(args, model, traj, problem)
    settings = CosimSettings(timestep=args.timestep)
    out = Path(args.out)
    if args.open_loop:
        res = open_loop(model, traj, forces, drift_limit=args.drift, settings=settings)
        write_open_loop(res, out, source)
        when = "never" if res.drift_time is None else f"after {res.drift_time:.3f} s"
        print(f"open loop: drift passed {args.drift:g} m {when}; growth {res.growth_rate:.3f} /s "
              f"(linearised model: {res.predicted_rate:.3f} /s)")
        print(f"wrote    {out}", file=sys.stderr)
        return 0
    res = cosimulate(model, traj, forces, args.motion_module, settings=settings,
                     progress=_progress(len(traj)))
    write_cosim(res, out, source)
    s = res.summary()
    print(f"forces   {source}")
    print(f"motion   {', '.join(res.labels)}; {s['samples']} samples, {s['duration_s']:.1f} s "
          f"simulated in {s['wall_time_s']:.1f} s")
    print(f"pose     max error {s['max_position_error_m'] * 1e6:.3f} µm, "
          f"{s['max_attitude_error_rad'] * 1e6:.3f} µrad")
    print(f"forces   max error {max(s['force_error_max_N']):.4g} N "
          f"({100 * s['force_error_max_relative']:.4f} % of max |F| = {s['force_scale_N']:.1f} "
          f"N), RMS {100 * s['force_error_rms_relative']:.4f} %")
    print(f"wrote    {out}", file=sys.stderr)
    fails = res.failures()
    if fails:
        error("co-simulation does not confirm the forces: " + "; ".join(fails))
        return 1
    return 0


def _progress(total: int):
    if not sys.stderr.isatty():
        return None
    from tqdm.auto import tqdm

    bar = tqdm(total=total, desc="cosim", unit="sample", leave=False, file=sys.stderr)

    def update(done, _total):
        bar.update(done - bar.n)
        if done == _total:
            bar.close()

    return update
