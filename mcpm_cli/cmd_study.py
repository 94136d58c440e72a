"""``mcpm study faults|sizing|workspace``: studies over many exact solves, on Dask
(docs/studies.md).

Dask is imported only when a study runs (the command line's start-up time stays that of the
other subcommands).
"""

from __future__ import annotations

import argparse
import contextlib
import functools
import sys
from pathlib import Path

from .common import UsageError, check_output_dir, count, number, option_type, option_value

__all__ = ["add_parser", "run_faults", "run_sizing", "run_workspace"]

_CONNECT_TIMEOUT = 5.0
"""Default of ``--connect-timeout`` [s] (that of :data:`studies.cluster.CONNECT_TIMEOUT`; not
imported from there, so that the parser does not load the studies)."""

_ENGINE_HELP = ("Runs on Dask: by default an embedded local cluster of min(cases, cores) "
                "worker processes with one thread each; --scheduler uses a running cluster. "
                "Every finished case is kept in DIR/cache under a key of its inputs and the "
                "checksum of its result, so a rerun computes only what is missing (or fails "
                "its checksum) and an interrupted study (Ctrl-C, exit 130; SIGTERM, exit 143) "
                "resumes where it stopped. The tables and figures are written when every case "
                "has run; a failed case is a row with its error (exit 1).")


def _add_common(p: argparse.ArgumentParser, suite: str) -> None:
    p.add_argument("--study", metavar="FILE", help=f"TOML study file ([{suite}] and [engine] "
                   "tables; command-line options override it)")
    p.add_argument("--config", metavar="FILE", help="TOML model file (overrides of the "
                   "paper's model)")
    p.add_argument("--trajectory", metavar="FILE", help="trajectory CSV (default: the paper's "
                   "Eq. (27))")
    p.add_argument("--samples", type=option_type("--samples"), default=None, metavar="N",
                   help="resample the trajectory to N uniform samples")
    p.add_argument("--out", metavar="DIR", default=None,
                   help=f"output folder: tables, figures and the case cache (default "
                   f"./mcpm-study/{suite})")
    g = p.add_argument_group("engine")
    g.add_argument("--workers", type=count(1), default=None, metavar="N",
                   help="workers of the embedded cluster (default min(cases, cores); never "
                   "more than the cores)")
    g.add_argument("--scheduler", metavar="ADDRESS", default=None,
                   help="address of a running Dask scheduler, e.g. tcp://10.0.0.5:8786 (its "
                   "workers need mcpm-alloc installed)")
    g.add_argument("--connect-timeout", type=number(0.0, strict=True), default=None,
                   metavar="S", help=f"with --scheduler: seconds the scheduler has to accept "
                   f"the connection, and again to answer as a Dask scheduler (default "
                   f"{_CONNECT_TIMEOUT:g})")
    g.add_argument("--limit", type=count(0), default=None, metavar="N",
                   help="compute at most N cases in this run, then stop (rerun to go on)")


def add_parser(sub):
    p = sub.add_parser("study", help="fault and sizing studies over many exact solves, on "
                       "Dask", description="Studies over many independent exact allocations, "
                       "one Dask task per case. " + _ENGINE_HELP)
    studies = p.add_subparsers(dest="study_kind", required=True, parser_class=type(p))

    f = studies.add_parser(
        "faults", help="every single-leg and module failure: feasibility, peak force needed",
        description="Every single-leg failure and every module failure of a layout on a "
        "trajectory (a failed leg is passive: force 0), with the intact machine as reference. "
        "Each case is solved exactly by min-max (H, U and the most loaded leg: the peak force "
        "the remaining legs need), checked against the force bounds (feasible; else the first "
        "infeasible sample and the least violation [N]) and, on request, solved by the "
        "penalty or the constrained form within the bounds. Writes faults.csv, faults.md, "
        "faults.png (H of each failure on the layout) and summary.json into --out DIR. "
        + _ENGINE_HELP)
    f.add_argument("--modules", metavar="MxN", help="layout, e.g. 2x2 (default: the config "
                   "file's, else 1x2)")
    f.add_argument("--lower", help="lower force bound [N], scalar or per leg (comma-separated); "
                   "default -3000")
    f.add_argument("--upper", help="upper force bound [N], scalar or per leg; default 3000")
    f.add_argument("--methods", default=None, metavar="LIST",
                   help="comma-separated: minmax (always), penalty, constrained")
    f.add_argument("--w", type=option_type("--w"), default=None,
                   help="penalty weight (default 500)")
    f.add_argument("--horizon", choices=["trajectory", "step"], default=None,
                   help="penalty horizon (default trajectory)")
    f.add_argument("--max-mutation", type=option_type("--max-mutation"), default=None,
                   metavar="K",
                   help="K [N] of the constrained form")
    f.add_argument("--only", choices=["leg", "module"], default=None,
                   help="only single-leg or only module failures")
    f.add_argument("--capacity", action="store_true", default=None,
                   help="also the capacity margin of every case (its smallest value over the "
                   "trajectory [N], where, and the leg that limits it)")
    _add_common(f, "faults")
    f.set_defaults(func=run_faults)

    ws = studies.add_parser(
        "workspace", help="wrench-feasible workspace slice: capacity margin over a grid of "
        "poses along two axes",
        description="Over a grid of platform poses along two chosen axes (the others at the "
        "home pose), whether the legs hold the static load (or a stated acceleration) within "
        "the bounds, and the capacity margin there (the wrench box they can still add; "
        "negative outside the wrench-feasible workspace). One case per row of the grid. "
        "Writes workspace.csv, workspace.png and summary.json into --out DIR. " + _ENGINE_HELP)
    ws.add_argument("--modules", metavar="MxN", help="layout, e.g. 2x2 (default: the config "
                    "file's, else 1x2)")
    ws.add_argument("--axes", default="x,y", metavar="A,B",
                    help="two of x, y, z, phi_x, phi_y, phi_z (default x,y)")
    ws.add_argument("--ranges", default=None, metavar="LO,HI,LO,HI",
                    help="their ranges from the home pose [m or rad] (default +-0.05 each)")
    ws.add_argument("--points", default="21,21", metavar="P,Q",
                    help="grid points along each (default 21,21)")
    ws.add_argument("--acceleration", default=None, metavar="6 VALUES",
                    help="platform acceleration at every pose, comma-separated [m/s², "
                    "rad/s²] (default 0: the static load)")
    ws.add_argument("--lower", default="-3000", help="lower force bound [N], scalar or per "
                    "leg; default -3000")
    ws.add_argument("--upper", default="3000", help="upper force bound [N]; default 3000")
    _add_common(ws, "workspace")
    ws.set_defaults(func=run_workspace)

    s = studies.add_parser(
        "sizing", help="layouts x payload x speed x K: min-max and constrained H against a "
        "rating",
        description="A grid over layouts, payload mass (inertia scaled with it), a trajectory "
        "speed factor (the same poses in 1/s of the time) and the mutation bound K. Each cell "
        "reports the exact min-max H and the constrained H (min H s.t. U_t <= K), and whether "
        "each is within the actuator rating. Writes sizing.csv, sizing.md, "
        "sizing_feasibility.png, sizing_peak.png and summary.json into --out DIR. "
        + _ENGINE_HELP)
    s.add_argument("--layouts", default=None, metavar="LIST",
                   help="comma-separated layouts (default 1x2,2x2,2x3)")
    s.add_argument("--payload", default=None, metavar="LIST",
                   help="comma-separated payload masses [kg] (default 1000)")
    s.add_argument("--speed", default=None, metavar="LIST",
                   help="comma-separated speed factors (default 1)")
    s.add_argument("--max-mutation", default=None, metavar="LIST",
                   help="comma-separated values of K [N] (default 3)")
    s.add_argument("--rating", type=number(0.0, strict=True), default=None, metavar="F",
                   help="actuator rating [N] (default 3000)")
    _add_common(s, "sizing")
    s.set_defaults(func=run_sizing)
    return p


# ----------------------------------------------------------------------------- helpers
def _numbers(text: str, option: str) -> list[float]:
    try:
        vals = [float(v) for v in text.split(",")]
    except ValueError:
        raise UsageError(f"{option}: expected comma-separated numbers, got {text!r}") from None
    return vals


def _file_section(args, section: str) -> tuple[dict, dict]:
    if args.study is None:
        return {}, {}
    from studies.studyfile import StudyFileError, load_study_file

    try:
        data = load_study_file(args.study)
    except StudyFileError as err:
        raise UsageError(f"--study {err}") from err
    return data.get(section, {}), data.get("engine", {})


def _pick(cli, file: dict, key: str, default=None):
    return cli if cli is not None else file.get(key, default)


def _trajectory(args, spec: dict):
    from dynamics import paper_trajectory, read_trajectory_csv

    path = _pick(args.trajectory, spec, "trajectory")
    traj = read_trajectory_csv(path) if path else paper_trajectory()
    samples = _pick(args.samples, spec, "samples")
    if samples is not None and args.samples is None:
        samples = option_value("--samples", samples)  # from the study file: the same range
    return traj.resample(samples) if samples else traj


def _engine(args, engine: dict) -> dict:
    scheduler = _pick(args.scheduler, engine, "scheduler")
    workers = _pick(args.workers, engine, "workers")
    timeout = _pick(args.connect_timeout, engine, "connect_timeout")
    if scheduler is not None and workers is not None:
        raise UsageError("--workers applies to the embedded cluster, not to --scheduler")
    if timeout is not None and scheduler is None:
        raise UsageError("--connect-timeout applies to --scheduler ADDRESS")
    return {"scheduler": scheduler, "n_workers": workers, "limit": args.limit,
            "verbose": bool(getattr(args, "verbose", False)),
            "connect_timeout": _CONNECT_TIMEOUT if timeout is None else float(timeout)}


def _out_dir(args, suite: str) -> Path:
    """The output folder, checked before any work: a folder (or a path to create) in which
    files can be created, its cache folder too."""
    out = Path(args.out) if args.out else Path.cwd() / "mcpm-study" / suite
    option = "--out" if args.out else "the output folder"
    check_output_dir(str(out), option)
    check_output_dir(str(out / "cache"), option)
    return out


@contextlib.contextmanager
def _no_empty_folders(out: Path):
    """On failure or interruption, remove the folders left empty: those of the cache, the
    cache folder, and ``out`` and its parents where this command created them. A folder with
    a file in it is kept (the cache is what a rerun resumes from)."""
    created = [p for p in (out, *out.parents) if not p.exists()]  # deepest first
    try:
        yield
    except BaseException:
        cache = out / "cache"
        with contextlib.suppress(OSError):
            for sub in list(cache.iterdir()) if cache.is_dir() else ():
                with contextlib.suppress(OSError):
                    sub.rmdir()  # only an empty folder goes
        for folder in (cache, *created):
            with contextlib.suppress(OSError):
                folder.rmdir()
        raise


def _study_command(suite: str):
    """A ``mcpm study`` command ``run(args, out)``: its output folder checked before any work
    (:func:`_out_dir`), and no empty folder left when it fails (:func:`_no_empty_folders`)."""
    def wrap(run):
        @functools.wraps(run)
        def command(args) -> int:
            out = _out_dir(args, suite)
            with _no_empty_folders(out):
                return run(args, out)
        return command
    return wrap


def _scheduler_usage(err, args) -> UsageError:
    """A :class:`studies.cluster.SchedulerError` as a usage error naming where the address
    came from."""
    where = ("--scheduler" if args.scheduler is not None
             else f"--study {args.study}: engine.scheduler")
    return UsageError(f"{where} {err}")


class _Display:
    """Progress of a study on stderr (:mod:`allocator.progress`): a bar with the total and the
    ETA on a terminal; otherwise lines, at most one every few seconds and one at least every
    few seconds while a case runs. The ETA is the cases left over the rate measured on the
    cases computed so far (cached cases count as done); cache notes are lines of their own."""

    def __init__(self, desc: str):
        self.desc = desc
        self.show = None

    def __call__(self, ev) -> None:
        if self.show is None:  # the first event: the cases found in the cache
            self.show = _progress(self.desc, ev.total - ev.done)
            for label, why in ev.rejected[:_NOTES]:
                self.show.note(f"note: the cache entry of {label} {why}: computing it again")
            if len(ev.rejected) > _NOTES:
                self.show.note(f"note: {len(ev.rejected) - _NOTES} more cache entries not "
                               f"used: computing them again")
            if ev.done:
                self.show.note(f"{ev.done}/{ev.total} cases from the cache")
            return
        failed = f", {ev.failed} failed" if ev.failed else ""
        self.show.advance(1, f"{ev.label} {'ok' if ev.ok else 'FAILED'}{failed}")

    def close(self, completed: bool = True) -> None:
        if self.show is not None:
            self.show.close(completed)


def _progress(desc: str, cases: int):
    from allocator.progress import (
        ProgressBar,
        ProgressLines,
        ProgressMeter,
        stream_writer,
        usable_terminal,
    )

    meter = ProgressMeter(total=max(cases, 0))
    if usable_terminal(sys.stderr):
        try:
            return ProgressBar(desc, meter, unit="cases")
        except ImportError:
            pass
    return ProgressLines(stream_writer(sys.stderr), meter, desc=f"{desc}: ", unit="cases",
                         closing_line=True)


_NOTES = 5
"""Cache entries named one by one in the progress before the rest are counted."""


def _run(desc: str, func, args, **engine):
    """Run the study ``func`` with the progress display; no Dask scheduler at the address
    given is a usage error."""
    from studies.cluster import SchedulerError

    display = _Display(desc)
    completed = False
    try:
        out = func(progress=display, **engine)
        completed = True
        return out
    except SchedulerError as err:
        raise _scheduler_usage(err, args) from None
    finally:
        display.close(completed)


def _stopped(e, what: str = "cases") -> bool:
    """Whether the engine stopped before every case ran (``--limit``); if so, say so."""
    if e.complete:
        return False
    missing = sum(1 for o in e.outcomes if o is None)
    print(f"stopped after {e.computed} computed {what} ({e.cached} from the cache); "
          f"{missing} to go: rerun the same command to resume", file=sys.stderr)
    return True


def _finish(result, out, write) -> int:
    e = result.engine
    if _stopped(e):
        return 0
    for p in write(result, out):
        print(f"wrote    {p}", file=sys.stderr)
    print(f"cases    {len(result.rows)}: {e.computed} computed on {e.n_workers} workers "
          f"in {e.wall_time:.1f} s, {e.cached} from the cache, {e.failed} failed")
    for o in e.outcomes:
        if o is not None and not o.ok:
            print(f"failed   {o.label}: {o.error}")
    return 1 if e.failed else 0


def _value_error(func):
    try:
        return func()
    except ValueError as err:
        from allocator import AllocationError
        from dynamics import DynamicsError

        if isinstance(err, (DynamicsError, AllocationError)):
            raise
        raise UsageError(str(err)) from err


# ----------------------------------------------------------------------------- faults
@_study_command("faults")
def run_faults(args, out: Path) -> int:
    """``mcpm study faults``."""
    from .common import build_model, leg_array

    spec, engine = _file_section(args, "faults")
    eng = _engine(args, engine)
    methods = (args.methods.split(",") if args.methods is not None
               else spec.get("methods", ["minmax"]))
    methods = [m.strip() for m in methods]
    bad = [m for m in methods if m not in ("minmax", "penalty", "constrained")]
    if bad:
        raise UsageError(f"--methods: unknown {bad[0]!r}; one of minmax, penalty, constrained")
    K = _pick(args.max_mutation, spec, "max_mutation")
    if "constrained" in methods and K is None:
        raise UsageError("--methods constrained needs --max-mutation K")
    if K is not None and "constrained" not in methods:
        raise UsageError("--max-mutation applies to --methods constrained")
    if K is not None and args.max_mutation is None:
        K = option_value("--max-mutation", K)  # from the study file: the same range
    w = _pick(args.w, spec, "w")
    if w is not None and args.w is None:
        w = option_value("--w", w)
    horizon = _pick(args.horizon, spec, "horizon")
    if (w is not None or horizon is not None) and "penalty" not in methods:
        raise UsageError(f"--{'w' if w is not None else 'horizon'} applies to --methods "
                         f"penalty")
    args.modules = _pick(args.modules, spec, "modules")
    args.config = _pick(args.config, spec, "config")
    model = build_model(args)
    traj = _trajectory(args, spec)
    n = model.n_legs

    def bound(cli, key, default):
        if cli is not None:
            return leg_array(cli, n, key)
        value = spec.get(key, default)
        if isinstance(value, list):
            return leg_array(",".join(repr(float(v)) for v in value), n, key)
        return leg_array(repr(float(value)), n, key)  # the same checks as on the command line

    lower, upper = bound(args.lower, "lower", -3000.0), bound(args.upper, "upper", 3000.0)
    kinds = ((args.only,) if args.only else tuple(spec.get("kinds", ("leg", "module"))))
    from studies.faults import FaultStudy, run_fault_study
    from studies.report import write_fault_report

    study = _value_error(lambda: FaultStudy(
        model, traj, lower=lower, upper=upper, methods=tuple(methods),
        w=500.0 if w is None else float(w), horizon=horizon or "trajectory",
        max_mutation=None if K is None else float(K), kinds=kinds,
        capacity=bool(_pick(args.capacity, spec, "capacity"))))
    result = _run(f"faults {model.rows}x{model.cols}", lambda **kw: _value_error(
        lambda: run_fault_study(study, out / "cache", **kw)), args, **eng)
    code = _finish(result, out, write_fault_report)
    if result.engine.complete:
        for what, r in (("single-leg", result.worst_leg), ("module", result.worst_module)):
            if r is not None:
                feas = ("feasible" if r["feasible"] else
                        f"infeasible from sample {r['first_infeasible_sample']}, least "
                        f"violation {r['least_violation_N']:.2f} N")
                print(f"worst {what} failure: {r['case']}: H = {r['H_N']:.2f} N on "
                      f"{r['most_loaded']} ({feas})")
    return code


# ----------------------------------------------------------------------------- sizing
@_study_command("sizing")
def run_sizing(args, out: Path) -> int:
    """``mcpm study sizing``."""
    from dynamics import parse_layout

    from .common import build_model

    spec, engine = _file_section(args, "sizing")
    eng = _engine(args, engine)
    layouts = (args.layouts.split(",") if args.layouts is not None
               else spec.get("layouts", ["1x2", "2x2", "2x3"]))
    layouts = [parse_layout(v.strip()) for v in layouts]
    payload = (_numbers(args.payload, "--payload") if args.payload is not None
               else spec.get("payload_kg", [1000.0]))
    speed = (_numbers(args.speed, "--speed") if args.speed is not None
             else spec.get("speed", [1.0]))
    K = (_numbers(args.max_mutation, "--max-mutation") if args.max_mutation is not None
         else spec.get("max_mutation", [3.0]))
    rating = _pick(args.rating, spec, "rating", 3000.0)
    args.modules = None
    args.config = _pick(args.config, spec, "config")
    model = build_model(args)
    traj = _trajectory(args, spec)
    from studies.report import write_sizing_report
    from studies.sizing import SizingStudy, run_sizing_study

    try:
        study = SizingStudy(model, traj, layouts=tuple(layouts), payload_kg=tuple(payload),
                            speed=tuple(speed), max_mutation=tuple(K), rating=rating)
    except ValueError as err:
        name = {"payload_kg": "--payload", "max_mutation": "--max-mutation"}
        key, _, rest = str(err).partition(":")
        raise UsageError(f"{name.get(key, '--' + key)}:{rest}") from err
    result = _run("sizing", lambda **kw: run_sizing_study(study, out / "cache", **kw), args,
                  **eng)
    return _finish(result, out, write_sizing_report)


# ----------------------------------------------------------------------------- workspace
def _fixed_numbers(text: str, count_: int, flag: str) -> list[float]:
    import math

    try:
        vals = [float(v) for v in text.split(",")]
    except ValueError:
        raise UsageError(f"{flag} {text}: expected {count_} comma-separated numbers") from None
    if len(vals) != count_ or not all(math.isfinite(v) for v in vals):
        raise UsageError(f"{flag} {text}: expected {count_} finite comma-separated numbers")
    return vals


@_study_command("workspace")
def run_workspace(args, out: Path) -> int:
    """``mcpm study workspace``."""
    from .common import build_model, finite_leg_bounds

    for name in ("trajectory", "samples", "study"):
        if getattr(args, name, None) is not None:
            raise UsageError(f"--{name} does not apply to study workspace")
    eng = _engine(args, {})
    axes = tuple(a.strip() for a in args.axes.split(","))
    from studies.workspace import AXES, WorkspaceStudy, run_workspace_study

    if len(axes) != 2 or axes[0] == axes[1] or any(a not in AXES for a in axes):
        raise UsageError(f"--axes {args.axes}: two different ones of {', '.join(AXES)}")
    r = _fixed_numbers(args.ranges, 4, "--ranges") if args.ranges else [-0.05, 0.05, -0.05, 0.05]
    if not (r[0] < r[1] and r[2] < r[3]):
        raise UsageError(f"--ranges {args.ranges}: each range needs LO < HI")
    pts = _fixed_numbers(args.points, 2, "--points")
    if any(p < 2 or p != int(p) or p > 1000 for p in pts):
        raise UsageError(f"--points {args.points}: two integers from 2 to 1000")
    acc = _fixed_numbers(args.acceleration, 6, "--acceleration") if args.acceleration else None
    model = build_model(args)
    lo, hi = finite_leg_bounds(model, args.lower, args.upper, "the capacity margin")
    from studies.report import write_workspace_report

    study = WorkspaceStudy(model, axes, ((r[0], r[1]), (r[2], r[3])),
                           (int(pts[0]), int(pts[1])), lo, hi, acceleration=acc)
    result = _run(f"workspace {model.rows}x{model.cols}", lambda **kw: _value_error(
        lambda: run_workspace_study(study, out / "cache", **kw)), args, **eng)
    e = result.engine
    if _stopped(e, "rows"):
        return 0
    for p in write_workspace_report(result, out):
        print(f"wrote    {p}", file=sys.stderr)
    print(f"workspace {int(result.reachable.sum())} of {result.margin.size} poses reachable, "
          f"{int(result.feasible.sum())} within the bounds; rows: {e.computed} computed on "
          f"{e.n_workers} workers in {e.wall_time:.1f} s, {e.cached} from the cache")
    return 1 if e.failed else 0
