"""Shared command-line plumbing: model/trajectory arguments, option checks, problem building,
exit codes."""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

from allocator import AllocationProblem, InfeasibleError, InvalidProblemError
from dynamics import (
    DynamicsError,
    inverse_dynamics,
    load_config,
    paper_trajectory,
    parse_layout,
    read_trajectory_csv,
)

__all__ = ["add_model_arguments", "add_allocation_arguments", "add_rate_arguments",
           "allocation_kwargs", "rate_usage", "sample_period",
           "build_model", "build_problem", "UsageError", "exit_code", "error", "leg_array",
           "number", "count", "check_output_file", "check_output_dir"]

EXIT_OK, EXIT_ERROR, EXIT_INPUT, EXIT_INFEASIBLE = 0, 1, 2, 3
EXIT_INTERRUPTED = 130  # 128 + SIGINT, as a shell reports a command ended by Ctrl-C


class UsageError(Exception):
    """Bad command-line usage detected after parsing."""


# ----------------------------------------------------------------------------- value types
def number(low: float | None = None, strict: bool = False, high: float | None = None):
    """An ``argparse`` type: a finite float, ``> low`` (``strict``) or ``>= low``, and
    ``<= high`` when given."""
    rel = ">" if strict else ">="

    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
        ok = math.isfinite(v) and (low is None or (v > low if strict else v >= low))
        if not ok or (high is not None and v > high):
            what = "a finite number" + (f" {rel} {low:g}" if low is not None else "")
            what += f" and <= {high:g}" if high is not None else ""
            raise argparse.ArgumentTypeError(f"must be {what}, got {text!r}")
        return v

    parse.__name__ = "number"
    return parse


def count(low: int = 1):
    """An ``argparse`` type: an integer ``>= low``."""
    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
        if v < low:
            raise argparse.ArgumentTypeError(f"must be an integer >= {low}, got {text!r}")
        return v

    parse.__name__ = "count"
    return parse


# ----------------------------------------------------------------------------- arguments
def add_model_arguments(parser: argparse.ArgumentParser, trajectory: bool = True) -> None:
    """``--modules MxN``, ``--config FILE`` and (optionally) ``--trajectory FILE``."""
    parser.add_argument("--modules", metavar="MxN", help="layout, e.g. 2x2 (default: the "
                        "config file's, else 1x2)")
    parser.add_argument("--config", metavar="FILE", help="TOML model file "
                        "(overrides of the paper's model)")
    if trajectory:
        parser.add_argument("--trajectory", metavar="FILE", help="trajectory CSV (default: "
                            "the paper's Eq. (27))")


METHOD_CHOICES = ["mp", "least_norm", "minmax", "penalty", "constrained"]


def add_allocation_arguments(group, w_help: str) -> None:
    """The options of an allocation (every one defaults to ``None``: "not given")."""
    from allocator.api import W_MAX

    group.add_argument("--w", type=number(0.0, high=W_MAX), default=None, help=w_help)
    group.add_argument("--horizon", choices=["step", "trajectory"], default=None,
                       help="penalty: step (default) or trajectory")
    group.add_argument("--optimizer", choices=["exact", "pso"], default=None,
                       help="exact (default) or the paper's PSO (penalty, step horizon)")
    group.add_argument("--seed", type=count(0), default=None, help="PSO seed (default 0)")
    group.add_argument("--max-mutation", type=number(0.0, strict=True), default=None,
                       metavar="K", help="K [N per sample] (constrained)")
    group.add_argument("--solver", default=None, help="backend (step: daqp|highs|clarabel; "
                       "trajectory: ipm|clarabel|highs|linprog; mp with limits: a QP solver)")
    group.add_argument("--gap", type=number(0.0, strict=True), default=None, metavar="G",
                       help="penalty, trajectory: stop at a certified relative gap G (at least "
                       "1e-7) from coarse relaxations; for long trajectories, stage 1 only")


def add_rate_arguments(group) -> None:
    """``--w-rate`` and ``--max-rate``: ``--w`` and ``--max-mutation`` per second
    (docs/conventions.md, "Per-sample values and rates"); both default to ``None``."""
    group.add_argument("--w-rate", type=number(0.0), default=None, metavar="R",
                       help="penalty coefficient per second [N per N/s] instead of --w "
                       "(penalty): w = R / dt with the trajectory's sample period dt")
    group.add_argument("--max-rate", type=number(0.0, strict=True), default=None,
                       metavar="R", help="mutation bound per second [N/s] instead of "
                       "--max-mutation (constrained): K = R * dt")


_RATE_OPTIONS = {"w_rate": "--w-rate", "max_rate": "--max-rate"}


def _rates_given(args) -> list[str]:
    """The rate options given (``--w-rate``, ``--max-rate``)."""
    return [flag for name, flag in _RATE_OPTIONS.items() if getattr(args, name, None) is not None]


def rate_usage(err: InvalidProblemError) -> Exception:
    """An :class:`InvalidProblemError` of :func:`allocator.allocate` about a rate argument as
    a :class:`UsageError` naming the option (any other error is returned unchanged)."""
    flag = _RATE_OPTIONS.get(getattr(err, "argument", None))
    if flag is None:
        return err
    return UsageError(f"{flag}: {str(err).split(': ', 1)[-1]}")


def allocation_kwargs(args, method: str, w_default: float = 0.0) -> dict:
    """Keyword arguments of :func:`allocator.allocate` from the allocation options.

    A rate option (``--w-rate``, ``--max-rate``, where the command has them) is passed as
    ``w_rate`` or ``max_rate``.

    Raises
    ------
    UsageError
        An option given to a method it does not apply to (none is silently ignored), a
        per-sample value given with its rate, or a missing ``--max-mutation`` (or
        ``--max-rate``) for the constrained form.
    """
    canonical = "least_norm" if method in ("mp", "least_norm") else method
    horizon = args.horizon or ("trajectory" if canonical == "constrained" else "step")
    optimizer = args.optimizer or "exact"
    _check_applicable(args, canonical, horizon, optimizer)
    kw = {"horizon": horizon if canonical == "penalty" else "step"}
    w_rate, max_rate = getattr(args, "w_rate", None), getattr(args, "max_rate", None)
    if canonical == "penalty":
        if w_rate is not None:
            kw["w_rate"] = w_rate
        else:
            kw["w"] = w_default if args.w is None else args.w
    if canonical == "constrained":
        if max_rate is not None:
            kw["max_rate"] = max_rate
        else:
            kw["max_mutation"] = args.max_mutation
    if optimizer == "pso":
        kw.update(optimizer="pso", seed=0 if args.seed is None else args.seed)
    if args.solver is not None:
        kw["solver"] = args.solver
    if getattr(args, "gap", None) is not None:
        kw["gap"] = args.gap
    return kw


def _check_rates(args, method: str) -> None:
    """The rate options: not with their per-sample values, only where they apply."""
    w_rate, max_rate = getattr(args, "w_rate", None), getattr(args, "max_rate", None)
    if w_rate is not None and args.w is not None:
        raise UsageError("--w and --w-rate exclude each other: give the penalty coefficient "
                         "per sample (--w) or per second (--w-rate)")
    if w_rate is not None and method != "penalty":
        raise UsageError(f"--w-rate applies to --method penalty, not {method}")
    if max_rate is not None and args.max_mutation is not None:
        raise UsageError("--max-mutation and --max-rate exclude each other: give K per "
                         "sample (--max-mutation) or per second (--max-rate)")
    if max_rate is not None and method != "constrained":
        raise UsageError(f"--max-rate applies to --method constrained, not {method}")


def _check_applicable(args, method: str, horizon: str, optimizer: str) -> None:
    _check_rates(args, method)
    if args.w is not None and method != "penalty":
        raise UsageError(f"--w applies to --method penalty, not {method}")
    if args.horizon is not None and method != "penalty" and not (
            method == "constrained" and args.horizon == "trajectory"):
        raise UsageError(f"--horizon applies to --method penalty (--method {method} is "
                         f"{'whole-trajectory' if method == 'constrained' else 'per sample'})")
    if args.max_mutation is not None and method != "constrained":
        raise UsageError(f"--max-mutation applies to --method constrained, not {method} (a "
                         f"per-leg bound for any method is --leg-max-mutation)")
    if method == "constrained" and args.max_mutation is None and \
            getattr(args, "max_rate", None) is None:
        raise UsageError("--method constrained needs --max-mutation K" + (
            " (per sample) or --max-rate R (per second)" if hasattr(args, "max_rate") else ""))
    if optimizer == "pso" and (method != "penalty" or horizon != "step"):
        raise UsageError("--optimizer pso needs --method penalty --horizon step")
    if args.seed is not None and optimizer != "pso":
        raise UsageError("--seed applies to --optimizer pso")
    if args.solver is not None and optimizer == "pso":
        raise UsageError("--solver applies to the exact optimizer, not --optimizer pso")
    if getattr(args, "gap", None) is not None and (method != "penalty" or horizon != "trajectory"
                                                   or optimizer != "exact"):
        raise UsageError("--gap applies to --method penalty --horizon trajectory")


# ----------------------------------------------------------------------------- files
def check_output_file(path: str, option: str = "--out") -> None:
    """Raise :class:`UsageError` unless ``path`` can be written as a file: its folder exists
    and is writable, and it is not a folder itself (checked before any work is done)."""
    p = Path(path)
    if p.is_dir():
        raise UsageError(f"{option} {path}: is a folder, expected a file")
    parent = p.parent if str(p.parent) else Path(".")
    if not parent.is_dir():
        raise UsageError(f"{option} {path}: the folder {parent} does not exist")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise UsageError(f"{option} {path}: the folder {parent} is not writable")


def check_output_dir(path: str | None, option: str = "--out") -> None:
    """Raise :class:`UsageError` if ``path`` exists and is not a folder."""
    if path is not None and Path(path).exists() and not Path(path).is_dir():
        raise UsageError(f"{option} {path}: exists and is not a folder")


# ----------------------------------------------------------------------------- building
def build_model(args):
    layout = parse_layout(args.modules) if getattr(args, "modules", None) else None
    return load_config(getattr(args, "config", None), layout)


def sample_period(t, path: str | None, rates: list[str]) -> float | None:
    """The sample period [s] of the trajectory times ``t``, ``None`` when they are not
    uniformly spaced (or fewer than two).

    Raises
    ------
    UsageError
        When ``rates`` (the rate options given) need a period and ``t`` has none; the message
        says where the spacing varies.
    """
    from allocator.problem import uniform_sample_period

    try:
        return uniform_sample_period(t)
    except InvalidProblemError as err:
        if not rates:
            return None
        source = f"trajectory {path}" if path else "the trajectory"
        why = str(err).split(": ", 1)[-1]
        raise UsageError(f"{' and '.join(rates)} need{'s' if len(rates) == 1 else ''} a "
                         f"uniformly sampled trajectory to convert a rate with its sample "
                         f"period; {source}: {why} (resample it: mcpm trajectory --from FILE "
                         f"--samples N)") from err


def build_problem(args, lower=None, upper=None, max_mutation=None):
    """Model, trajectory and dynamics from the arguments -> ``(problem, dynamics, times)``.

    ``lower``, ``upper`` and ``max_mutation`` may be the text of a per-leg option (a scalar
    or one comma-separated value per leg, see :func:`leg_array`), checked against the
    model's leg count. The problem has the trajectory's sample period when its times are
    uniformly spaced (:func:`sample_period`; a rate option on other times is a
    :class:`UsageError`).
    """
    t0 = time.perf_counter()
    model = build_model(args)
    path = getattr(args, "trajectory", None)
    traj = read_trajectory_csv(path) if path else paper_trajectory()
    period = sample_period(traj.t, path, _rates_given(args))
    t1 = time.perf_counter()
    dyn = inverse_dynamics(model, traj)
    t2 = time.perf_counter()
    n = model.n_legs
    problem = AllocationProblem(dyn.J, dyn.b, lower=leg_array(lower, n, "lower"),
                                upper=leg_array(upper, n, "upper"),
                                max_mutation=leg_array(max_mutation, n, "leg-max-mutation",
                                                       positive=True),
                                t=traj.t, sample_period=period)
    return problem, dyn, {"load": t1 - t0, "dynamics": t2 - t1}


def leg_array(text: str | None, n: int, name: str, positive: bool = False):
    """Parse a scalar or comma-separated per-leg value (``None`` stays ``None``).

    Values may be negative (``--lower -3000,-3000,...``) or infinite (``-inf``, ``inf``);
    with ``positive`` every value must be ``> 0``.
    """
    if text is None:
        return None
    try:
        vals = np.array([float(v) for v in str(text).split(",")])
    except ValueError as err:
        raise UsageError(f"--{name}: expected a number or {n} comma-separated numbers, got "
                         f"{text!r}") from err
    if vals.size not in (1, n):
        raise UsageError(f"--{name}: expected 1 or {n} values (one per leg), got {vals.size}")
    if np.isnan(vals).any():
        raise UsageError(f"--{name}: NaN is not a bound")
    if positive and not (vals > 0).all():
        raise UsageError(f"--{name}: every value must be > 0, got {text!r}")
    return vals[0] if vals.size == 1 else vals


# ----------------------------------------------------------------------------- errors
def exit_code(err: BaseException) -> int:
    """docs/conventions.md: 2 bad input, 3 infeasible, 1 anything else."""
    from dynamics.errors import SimulationError

    if isinstance(err, InfeasibleError):
        return EXIT_INFEASIBLE
    if isinstance(err, SimulationError):
        return EXIT_ERROR
    if isinstance(err, (DynamicsError, InvalidProblemError, UsageError)):
        return EXIT_INPUT
    return EXIT_ERROR


def error(message) -> None:
    """One line on stderr beginning ``error:`` (an exception without a message is named by
    its type)."""
    text = " ".join(str(message).split())
    if not text and isinstance(message, BaseException):
        text = type(message).__name__
    print(f"error: {text}", file=sys.stderr)


def uses_banded_ipm(method: str, kw: dict) -> bool:
    """Whether :func:`allocator.allocate` with these arguments runs the banded IPM."""
    trajectory = method == "constrained" or kw.get("horizon") == "trajectory"
    return trajectory and kw.get("solver") in (None, "ipm") and kw.get("optimizer") != "pso"


def announce_compilation() -> None:
    """On the first run after an install (numba's cache is empty) say on stderr, in one line,
    that the banded IPM's kernels are compiled once; later runs load them from the cache."""
    from allocator.backends.banded_ipm import kernels_cached

    if not kernels_cached():
        print("note: compiling the interior-point kernels once (about 10 s); later runs load "
              "them from numba's cache", file=sys.stderr, flush=True)
