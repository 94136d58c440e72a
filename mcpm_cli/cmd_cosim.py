"""``mcpm cosim``: drive the machine in MuJoCo with allocated forces and compare (Figs 5-7).

Forces come from a force CSV (``--forces F.csv``, as ``mcpm allocate`` writes it) or from the
allocation options given inline (default: the exact penalty allocation, w = 500, step
horizon). Six legs, those of ``--motion-module`` (default: the last module), follow the
inverse-kinematics motion; the others are driven by the forces. Writes ``cosim.csv``,
``cosim.json`` and the figures ``fig_cosim_pose.png`` and ``fig_cosim_forces.png`` into
``--out DIR``. Exit 1 if the simulation misses a tolerance or diverges (the files are still
written: they are the report; a diverged run's covers the samples it reached and states the
divergence). ``--open-loop`` drives every leg by force and reports how fast the platform
leaves the path. ``--closed-loop`` runs every leg under force control with pose feedback and
the allocator at every control tick (:mod:`mcpm_cli.cmd_closed_loop`).
"""

from __future__ import annotations

import sys
from pathlib import Path

from .cmd_closed_loop import add_closed_loop_arguments, check_closed_loop_options, run_closed_loop
from .common import (
    METHOD_CHOICES,
    TIMESTEP_RANGE,
    UsageError,
    add_allocation_arguments,
    add_model_arguments,
    allocation_kwargs,
    build_problem,
    check_output_dir,
    error,
    input_files,
    option_type,
    option_usage,
)
from .memory import check_allocation

__all__ = ["add_parser", "run"]

_ALLOCATION_OPTIONS = ("method", "w", "horizon", "optimizer", "seed", "particles", "iterations",
                       "max_mutation", "solver", "gap")


def add_parser(sub):
    p = sub.add_parser("cosim", help="co-simulate an allocation in MuJoCo (the paper's Figs 5-7)",
                       description=__doc__.split("\n\n")[0])
    add_model_arguments(p)
    src = p.add_argument_group("forces (a file, or an allocation)")
    src.add_argument("--forces", metavar="FILE", help="force CSV (the format of mcpm allocate)")
    src.add_argument("--method", choices=METHOD_CHOICES,
                     help="allocate inline (default without --forces: penalty)")
    add_allocation_arguments(src, "penalty coefficient (default 500)")
    p.add_argument("--motion-module", metavar="IJ", help="motion-driven module: row and "
                   "column, e.g. 12, or 1.10 on a layout with 10 or more rows or columns "
                   "(default: the last one)")
    p.add_argument("--timestep", type=option_type("--timestep"), default=1e-3,
                   help=f"integrator step [s] (default 0.001; {TIMESTEP_RANGE[0]:g} to "
                   f"{TIMESTEP_RANGE[1]:g})")
    p.add_argument("--open-loop", action="store_true", help="drive every leg by force and "
                   "stop once the platform drifts by --drift")
    p.add_argument("--drift", type=option_type("--drift"), default=None, metavar="M",
                   help="open-loop drift limit [m] (--open-loop; default 0.001)")
    add_closed_loop_arguments(p)
    p.add_argument("--out", default="mcpm-cosim", metavar="DIR",
                   help="output folder, created if missing (default: ./mcpm-cosim); checked "
                   "before any work")
    p.set_defaults(func=run)


def _check_options(args) -> None:
    """Raise :class:`UsageError` naming an option that does not apply."""
    _check_source(args)
    check_closed_loop_options(args)  # none of them without --closed-loop
    if args.drift is not None and not args.open_loop:
        raise UsageError("--drift applies to --open-loop")
    if args.motion_module is not None and args.open_loop:
        raise UsageError("--motion-module does not apply to --open-loop (every leg is driven "
                         "by force)")
    from dynamics.cosim_report import COSIM_FILES, OPEN_LOOP_FILES

    check_output_dir(args.out, files=OPEN_LOOP_FILES if args.open_loop else COSIM_FILES,
                     inputs=input_files(args))


def _check_source(args) -> None:
    """Forces from a file or from allocation options, not both."""
    inline = [f"--{name.replace('_', '-')}" for name in _ALLOCATION_OPTIONS
              if getattr(args, name) is not None]
    if args.forces and inline:
        raise UsageError(f"give either --forces FILE or allocation options, not both (got "
                         f"{', '.join(inline)})")


def _motion_module(model, text: str | None):
    """``(i, j)`` of ``--motion-module`` (``None``: the last module)."""
    if text is None:
        return None
    from dynamics import ConfigError
    from dynamics.model import parse_module

    try:
        ij = parse_module(text)
    except ConfigError as err:
        raise UsageError(f"--motion-module {text}: {err.args[0].split(': ', 1)[1]}") from err
    if ij not in model.module_indices:
        raise UsageError(f"--motion-module {text}: module ({ij[0]}, {ij[1]}) is not in the "
                         f"{model.rows} x {model.cols} layout")
    return ij


def _forces(args, model, traj, problem):
    """``(forces (T, n), description)`` from the file or the inline allocation."""
    if args.forces:
        from dynamics.forcefile import read_force_csv

        return read_force_csv(args.forces, model.leg_labels, traj.t), f"file {args.forces}"
    from allocator import InvalidProblemError, allocate

    method = args.method or "penalty"
    kw = allocation_kwargs(args, method, w_default=500.0)
    check_allocation(args, problem, method, kw)  # the estimate, before any large array
    try:
        res = allocate(problem, method, **kw)  # progress bars on a usable terminal
    except InvalidProblemError as err:
        raise option_usage(err) from err
    what = f"{method}" + (f", w = {kw['w']:g}, horizon {kw['horizon']}, "
                          f"{kw.get('optimizer', 'exact')}" if "w" in kw else "")
    return res.forces, f"allocation: {what}"


def run(args) -> int:
    from dynamics import paper_trajectory, read_trajectory_csv
    from dynamics.cosim import CosimSettings, DivergenceError, cosimulate, open_loop
    from dynamics.cosim_report import write_cosim, write_open_loop

    from .common import build_model

    if args.closed_loop:
        _check_source(args)
        return run_closed_loop(args)
    _check_options(args)
    if not args.forces:
        allocation_kwargs(args, args.method or "penalty", w_default=500.0)  # usage first
    model = build_model(args)
    module = _motion_module(model, args.motion_module)
    traj = read_trajectory_csv(args.trajectory) if args.trajectory else paper_trajectory()
    problem, _, _ = build_problem(args)
    forces, source = _forces(args, model, traj, problem)
    settings = CosimSettings(timestep=args.timestep)
    out = Path(args.out)
    if args.open_loop:
        drift = 1e-3 if args.drift is None else args.drift
        try:
            res = open_loop(model, traj, forces, drift_limit=drift, settings=settings)
        except DivergenceError as err:
            write_open_loop(err.result, out, source)
            print(f"wrote    {out}", file=sys.stderr)
            error(f"{err}; the report is in {out}")
            return 1
        write_open_loop(res, out, source)
        when = "never" if res.drift_time is None else f"after {res.drift_time:.3f} s"
        print(f"open loop: drift passed {drift:g} m {when}; growth {res.growth_rate:.3f} /s "
              f"(linearised model: {res.predicted_rate:.3f} /s)")
        print(f"wrote    {out}", file=sys.stderr)
        return 0
    progress = _progress(len(traj))
    try:
        res = cosimulate(model, traj, forces, module, settings=settings, progress=progress)
    except DivergenceError as err:
        res = err.result
    finally:
        if progress is not None:
            progress.close()
    write_cosim(res, out, source)
    print(f"forces   {source}")
    if res.diverged:
        print(f"motion   {', '.join(res.labels)}; {res.t.size} of {len(traj)} samples before "
              f"the simulation diverged")
    else:
        s = res.summary()
        print(f"motion   {', '.join(res.labels)}; {s['samples']} samples, "
              f"{s['duration_s']:.1f} s simulated in {s['wall_time_s']:.1f} s")
        print(f"pose     max error {s['max_position_error_m'] * 1e6:.3f} µm, "
              f"{s['max_attitude_error_rad'] * 1e6:.3f} µrad")
        print(f"forces   max error {max(s['force_error_max_N']):.4g} N "
              f"({100 * s['force_error_max_relative']:.4f} % of max |F| = "
              f"{s['force_scale_N']:.1f} N), RMS {100 * s['force_error_rms_relative']:.4f} %")
    print(f"wrote    {out}", file=sys.stderr)
    fails = res.failures()
    if fails:
        error("co-simulation does not confirm the forces: " + "; ".join(fails))
        return 1
    return 0


def _progress(total: int):
    """``progress(done, total)`` over the samples: a bar on a usable terminal, otherwise a
    log line at most every few seconds (:func:`allocator.progress.run_progress`)."""
    from allocator.progress import run_progress

    shown = run_progress(None, "cosim", total=total, unit="samples")

    def update(done, _total):
        shown.advance(done - shown.meter.done)
        if done == _total:
            shown.close()

    update.close = shown.close  # idempotent: also ends a run that stops early
    return update
