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
from allocator.api import W_MAX
from allocator.settings import Settings
from dynamics import (
    DynamicsError,
    inverse_dynamics,
    load_config,
    paper_trajectory,
    parse_layout,
    read_trajectory_csv,
)
from dynamics.errors import ConfigError
from dynamics.forcefile import FORCE_MAX
from dynamics.textfile import OutputPathError, folder_problem, output_problem
from dynamics.trajectory import MAX_SAMPLES

from .memory import add_memory_argument, allocation_settings, memory_limit

__all__ = ["add_model_arguments", "add_allocation_arguments", "add_rate_arguments",
           "add_pso_arguments", "allocation_kwargs", "pso_options", "option_usage",
           "rate_usage", "sample_period", "build_model", "build_problem", "UsageError",
           "exit_code", "error", "leg_array", "number", "count", "option_type",
           "option_value", "OPTION_TYPES", "LEG_OPTIONS", "input_files", "check_output_file",
           "check_output_dir", "PSO_PARTICLES", "PSO_ITERATIONS", "PSO_STALL_ITERATIONS"]

EXIT_OK, EXIT_ERROR, EXIT_INPUT, EXIT_INFEASIBLE = 0, 1, 2, 3
EXIT_INTERRUPTED = 130  # 128 + SIGINT, as a shell reports a command ended by Ctrl-C


class UsageError(Exception):
    """Bad command-line usage detected after parsing."""


# ----------------------------------------------------------------------------- value types
def number(low: float | None = None, strict: bool = False, high: float | None = None,
           high_strict: bool = False, describe: str | None = None):
    """An ``argparse`` type: a finite float, ``> low`` (``strict``) or ``>= low``, and
    ``< high`` (``high_strict``) or ``<= high`` when given; ``describe`` is the range in the
    message (default: the comparisons)."""
    rel = ">" if strict else ">="

    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
        ok = math.isfinite(v) and (low is None or (v > low if strict else v >= low))
        ok = ok and (high is None or (v < high if high_strict else v <= high))
        if not ok:
            what = describe or "a finite number" + (
                f" {rel} {low:g}" if low is not None else "") + (
                f" and {'<' if high_strict else '<='} {high:g}" if high is not None else "")
            raise argparse.ArgumentTypeError(f"must be {what}, got {text!r}")
        return v

    parse.__name__ = "number"
    return parse


def count(low: int = 1, high: int | None = None):
    """An ``argparse`` type: an integer ``>= low`` (and ``<= high`` when given)."""
    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
        if v < low or (high is not None and v > high):
            what = f"an integer >= {low}" + (f" and <= {high:,}" if high is not None else "")
            raise argparse.ArgumentTypeError(f"must be {what}, got {text!r}")
        return v

    parse.__name__ = "count"
    return parse


GAP_MIN = Settings().gap_tol
"""Smallest ``--gap``: the solvers' own relative gap tolerance."""
PSO_PARTICLES, PSO_ITERATIONS, PSO_STALL_ITERATIONS = 20, 100, 20
"""The PSO of the command line: the paper benchmark's budget (``mcpm bench paper``), 20
particles, at most 100 iterations, stopping after 20 iterations without improvement."""
PSO_PARTICLES_MAX, PSO_ITERATIONS_MAX = 10_000, 100_000
"""Largest ``--particles`` and ``--iterations``."""
TIMESTEP_RANGE = (1e-6, 1.0)
"""Range of ``mcpm cosim --timestep`` [s]."""

OPTION_TYPES = {
    "--w": number(0.0, high=W_MAX),
    "--w-rate": number(0.0),
    "--max-mutation": number(0.0, strict=True),
    "--max-rate": number(0.0, strict=True),
    "--gap": number(GAP_MIN, high=1.0, high_strict=True,
                    describe=f"a number in [{GAP_MIN:g}, 1)"),
    "--samples": count(2, high=MAX_SAMPLES),
    "--dw": number(0.0, strict=True),
    "--w-max": number(0.0, high=W_MAX),
    "--seed": count(0),
    "--particles": count(2, high=PSO_PARTICLES_MAX),
    "--iterations": count(1, high=PSO_ITERATIONS_MAX),
    "--timestep": number(TIMESTEP_RANGE[0], high=TIMESTEP_RANGE[1]),
    "--drift": number(0.0, strict=True),
    "--control-rate": number(0.0, strict=True),
    "--bandwidth": number(0.0, strict=True),
    "--lag": number(0.0),
    "--lag-spread": number(0.0, high=1.0, high_strict=True),
    "--actuator-seed": count(0),
    "--force-noise": number(0.0),
    "--force-limit": number(0.0, strict=True),
    "--fail-time": number(),
    "--detection-delay": number(0.0),
    "--duration": number(0.0, strict=True),
    "--moment-length": number(0.0, strict=True),
    "--grid": count(2, high=100_000),
}
"""The one range of each numeric option, the same on every command that has it: the
``argparse`` type to give it (:func:`option_type`). ``--w`` and ``--w-max`` end at
:data:`allocator.api.W_MAX`; ``--w-rate`` is checked against it once the sample period is
known (``w = R / dt``), ``--max-mutation`` and ``--max-rate`` against the problem's force
scale (``allocator.api.K_MAX_SCALE``), ``--dw`` by the grid's size
(``allocator.search.MAX_GRID``). ``--samples`` ends at :data:`dynamics.trajectory.MAX_SAMPLES`."""

LEG_OPTIONS = {
    "--lower": {"positive": False},
    "--upper": {"positive": False},
    "--leg-max-mutation": {"positive": True},
}
"""The per-leg options (a scalar or one comma-separated value per leg, :func:`leg_array`):
each value is ``inf`` or ``-inf`` (no bound) or finite and at most
:data:`dynamics.forcefile.FORCE_MAX` in magnitude; ``--leg-max-mutation`` values are ``> 0``."""


def option_type(flag: str):
    """The ``argparse`` type of the numeric option ``flag`` (:data:`OPTION_TYPES`)."""
    return OPTION_TYPES[flag]


def option_value(flag: str, value):
    """``value`` (from a file, say) checked against the range of ``flag``; raises
    :class:`UsageError` naming ``flag``."""
    if isinstance(value, bool):
        raise UsageError(f"{flag}: expected a number, got {str(value).lower()}")
    try:
        return OPTION_TYPES[flag](str(value))
    except argparse.ArgumentTypeError as err:
        raise UsageError(f"{flag}: {err}") from None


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
        add_memory_argument(parser)


METHOD_CHOICES = ["mp", "least_norm", "minmax", "penalty", "constrained"]


def add_allocation_arguments(group, w_help: str) -> None:
    """The options of an allocation (every one defaults to ``None``: "not given")."""
    group.add_argument("--w", type=option_type("--w"), default=None,
                       help=f"{w_help}; 0 to {W_MAX:g}")
    group.add_argument("--horizon", choices=["step", "trajectory"], default=None,
                       help="penalty: step (default) or trajectory")
    group.add_argument("--optimizer", choices=["exact", "pso"], default=None,
                       help="exact (default) or the paper's PSO (penalty, step horizon)")
    add_pso_arguments(group)
    group.add_argument("--max-mutation", type=option_type("--max-mutation"), default=None,
                       metavar="K", help="K [N per sample] (constrained)")
    group.add_argument("--solver", default=None,
                       help="backend (step: active_set|daqp|highs|clarabel; "
                       "trajectory: ipm|clarabel|highs|linprog; mp with limits: a QP solver)")
    group.add_argument("--gap", type=option_type("--gap"), default=None, metavar="G",
                       help=f"penalty, trajectory: stop at a certified relative gap G "
                       f"({GAP_MIN:g} <= G < 1) from coarse relaxations; for long "
                       f"trajectories, stage 1 only")


def add_pso_arguments(group) -> None:
    """``--seed``, ``--particles`` and ``--iterations`` of ``--optimizer pso`` (each defaults
    to ``None``: "not given"; :func:`pso_options` fills in the paper benchmark's values)."""
    group.add_argument("--seed", type=option_type("--seed"), default=None, metavar="S",
                       help="PSO seed (--optimizer pso; default 0)")
    group.add_argument("--particles", type=option_type("--particles"), default=None,
                       metavar="P", help=f"PSO swarm size (--optimizer pso; default "
                       f"{PSO_PARTICLES}, as the paper benchmark; 2 to {PSO_PARTICLES_MAX:,})")
    group.add_argument("--iterations", type=option_type("--iterations"), default=None,
                       metavar="N", help=f"PSO iteration limit per sample (--optimizer pso; "
                       f"default {PSO_ITERATIONS}, as the paper benchmark; 1 to "
                       f"{PSO_ITERATIONS_MAX:,}); a sample stops earlier after "
                       f"{PSO_STALL_ITERATIONS} iterations without improvement")


def pso_options(args):
    """The :class:`allocator.pso.PSOOptions` of ``--particles`` and ``--iterations`` (default:
    the paper benchmark's 20 particles, at most 100 iterations, 20 without improvement)."""
    from allocator.pso import PSOOptions

    particles = getattr(args, "particles", None)
    iterations = getattr(args, "iterations", None)
    return PSOOptions(swarm_size=PSO_PARTICLES if particles is None else particles,
                      max_iterations=PSO_ITERATIONS if iterations is None else iterations,
                      stall_iterations=PSO_STALL_ITERATIONS)


def add_rate_arguments(group) -> None:
    """``--w-rate`` and ``--max-rate``: ``--w`` and ``--max-mutation`` per second
    (docs/conventions.md, "Per-sample values and rates"); both default to ``None``."""
    group.add_argument("--w-rate", type=option_type("--w-rate"), default=None, metavar="R",
                       help=f"penalty coefficient per second [N per N/s] instead of --w "
                       f"(penalty): w = R / dt with the trajectory's sample period dt, at most "
                       f"{W_MAX:g}")
    group.add_argument("--max-rate", type=option_type("--max-rate"), default=None,
                       metavar="R", help="mutation bound per second [N/s] instead of "
                       "--max-mutation (constrained): K = R * dt")


_RATE_OPTIONS = {"w_rate": "--w-rate", "max_rate": "--max-rate"}
_ARGUMENT_OPTIONS = {**_RATE_OPTIONS, "w": "--w", "max_mutation": "--max-mutation",
                     "gap": "--gap", "dw": "--dw", "w_max": "--w-max", "seed": "--seed"}


def _rates_given(args) -> list[str]:
    """The rate options given (``--w-rate``, ``--max-rate``)."""
    return [flag for name, flag in _RATE_OPTIONS.items() if getattr(args, name, None) is not None]


def option_usage(err: InvalidProblemError) -> Exception:
    """An :class:`InvalidProblemError` of :mod:`allocator` about an argument that a command-line
    option gives (``w_rate``, ``max_mutation``, ``dw``, ...) as a :class:`UsageError` naming the
    option (any other error is returned unchanged)."""
    flag = _ARGUMENT_OPTIONS.get(getattr(err, "argument", None))
    if flag is None:
        return err
    return UsageError(f"{flag}: {str(err).split(': ', 1)[-1]}")


rate_usage = option_usage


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
        kw.update(optimizer="pso", seed=0 if args.seed is None else args.seed,
                  pso_options=pso_options(args))
    if args.solver is not None:
        kw["solver"] = args.solver
    if getattr(args, "gap", None) is not None:
        kw["gap"] = args.gap
    allocation_settings(args, kw)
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


def check_pso_options(args, optimizer: str) -> None:
    """``--seed``, ``--particles`` and ``--iterations`` only with ``--optimizer pso``."""
    for name in ("seed", "particles", "iterations"):
        if getattr(args, name, None) is not None and optimizer != "pso":
            raise UsageError(f"--{name} applies to --optimizer pso")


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
    check_pso_options(args, optimizer)
    if args.solver is not None and optimizer == "pso":
        raise UsageError("--solver applies to the exact optimizer, not --optimizer pso")
    if getattr(args, "gap", None) is not None and (method != "penalty" or horizon != "trajectory"
                                                   or optimizer != "exact"):
        raise UsageError("--gap applies to --method penalty --horizon trajectory")


# ----------------------------------------------------------------------------- files
_INPUT_OPTIONS = {"trajectory": "--trajectory", "config": "--config", "forces": "--forces",
                  "source": "--from", "study": "--study"}


def input_files(args) -> dict[str, str]:
    """The input files a command was given, ``{option: path}`` (``--trajectory``,
    ``--config``, ``--forces``, ``--from``, ``--study``)."""
    return {flag: str(getattr(args, name)) for name, flag in _INPUT_OPTIONS.items()
            if getattr(args, name, None) is not None}


def _not_an_input(path: Path, shown: str, inputs: dict[str, str] | None) -> None:
    """Raise :class:`UsageError` if ``path`` is one of the ``inputs`` (the same file, through
    any link)."""
    for flag, other in (inputs or {}).items():
        try:
            same = os.path.samefile(path, other)
        except OSError:  # either does not exist (yet)
            same = False
        if same:
            raise UsageError(f"{shown}: is the input file of {flag} {other}; write the output "
                             f"to another file")


def check_output_file(path: str, option: str = "--out",
                      inputs: dict[str, str] | None = None) -> None:
    """Raise :class:`UsageError` unless ``path`` can be written as a regular file, checked
    before any work is done: not a folder, a device, a FIFO or a socket (a symbolic link is
    judged by its target, which is written through it); its folder exists and a file can be
    created in it; and it is none of the command's ``inputs`` (:func:`input_files`)."""
    p = Path(path)
    if p.is_dir():
        raise UsageError(f"{option} {path}: is a folder, expected a file")
    why = output_problem(p)
    if why is not None:
        raise UsageError(f"{option} {path}: {why}; give the path of a regular file")
    target = Path(os.path.realpath(p)) if p.is_symlink() else p
    parent = target.parent if str(target.parent) else Path(".")
    if not parent.is_dir():
        raise UsageError(f"{option} {path}: the folder {parent} does not exist")
    why = folder_problem(parent)
    if why is not None or not os.access(parent, os.W_OK | os.X_OK):
        raise UsageError(f"{option} {path}: the folder {parent} is not writable"
                         + (f" ({why})" if why else ""))
    _not_an_input(p, f"{option} {path}", inputs)


def check_output_dir(path: str | None, option: str = "--out", files=(),
                     inputs: dict[str, str] | None = None) -> None:
    """Raise :class:`UsageError` unless ``path`` (``None``: nothing to check) can hold the
    output, checked before any work is done: it is a folder or does not exist, a file can be
    created in it (or, for a new folder, in its nearest existing parent), every one of
    ``files`` (names in it) that exists is a regular file, and none is one of the
    ``inputs``."""
    if path is None:
        return
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise UsageError(f"{option} {path}: exists and is not a folder")
    why = folder_problem(p)
    if why is not None:
        raise UsageError(f"{option} {path}: not writable: {why}")
    for name in files:
        why = output_problem(p / name)
        if why is not None:
            raise UsageError(f"{option} {path}: {name} is {why}")
        _not_an_input(p / name, f"{option} {path}: {name}", inputs)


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
    model's leg count, and each finite value at most :data:`BOUND_SCALE` times the problem's
    force scale. The problem has the trajectory's sample period when its times are
    uniformly spaced (:func:`sample_period`; a rate option on other times is a
    :class:`UsageError`).
    """
    t0 = time.perf_counter()
    model = build_model(args)
    path = getattr(args, "trajectory", None)
    traj = read_trajectory_csv(path) if path else paper_trajectory()
    period = sample_period(traj.t, path, _rates_given(args))
    t1 = time.perf_counter()
    try:
        dyn = inverse_dynamics(model, traj, memory_limit=memory_limit(args))
    except ConfigError as err:
        if err.key != "trajectory" or "estimated" not in str(err):
            raise
        raise UsageError(f"memory: {str(err).split(': ', 1)[-1]}") from None
    t2 = time.perf_counter()
    n = model.n_legs
    limits = {"--lower": leg_array(lower, n, "lower"), "--upper": leg_array(upper, n, "upper"),
              "--leg-max-mutation": leg_array(max_mutation, n, "leg-max-mutation",
                                              positive=True)}
    problem = AllocationProblem(dyn.J, dyn.b, lower=limits["--lower"],
                                upper=limits["--upper"],
                                max_mutation=limits["--leg-max-mutation"],
                                t=traj.t, sample_period=period)
    _check_limit_scale(problem, limits)
    return problem, dyn, {"load": t1 - t0, "dynamics": t2 - t1}


BOUND_SCALE = 1e5
"""Largest finite per-leg limit (``--lower``, ``--upper``, ``--leg-max-mutation``) in units of
the problem's force scale (``AllocationProblem.force_scale``, the peak least-norm force): a
limit that far from every force the allocation needs constrains nothing, and the trajectory
solvers lose their accuracy on it. ``inf`` is no limit."""


def _check_limit_scale(problem, limits: dict) -> None:
    """Raise :class:`UsageError` naming the first per-leg limit beyond :data:`BOUND_SCALE`
    times the problem's force scale."""
    given = {flag: v for flag, v in limits.items() if v is not None}
    if not given:
        return
    scale = problem.force_scale
    for flag, value in given.items():
        vals = np.atleast_1d(value)
        big = np.isfinite(vals) & (np.abs(vals) > BOUND_SCALE * scale)
        if big.any():
            v = float(vals[int(np.argmax(big))])
            raise UsageError(f"{flag}: {v:g} N is more than {BOUND_SCALE:g} times the "
                             f"problem's force scale ({scale:.6g} N, the peak least-norm "
                             f"force), where it constrains nothing; give inf for no limit")


def leg_array(text: str | None, n: int, name: str, positive: bool = False):
    """Parse a scalar or comma-separated per-leg value (``None`` stays ``None``).

    Values may be negative (``--lower -3000,-3000,...``) or infinite (``-inf``, ``inf``: no
    bound); a finite value is at most :data:`dynamics.forcefile.FORCE_MAX` in magnitude. With
    ``positive`` (or for ``--leg-max-mutation``, :data:`LEG_OPTIONS`) every value must be
    ``> 0``.
    """
    if text is None:
        return None
    positive = positive or LEG_OPTIONS.get(f"--{name}", {}).get("positive", False)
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
    big = np.isfinite(vals) & (np.abs(vals) > FORCE_MAX)
    if big.any():
        k = int(np.argmax(big))
        raise UsageError(f"--{name}: {vals[k]:g} N is beyond {FORCE_MAX:g} N in magnitude "
                         f"(value {k + 1}); give inf for no bound")
    return vals[0] if vals.size == 1 else vals


def leg_index(model, text: str, flag: str) -> int:
    """A leg of ``model`` named by its label (``f11_1``) or its index from 0, for the option
    ``flag`` (:class:`UsageError` naming it otherwise)."""
    labels = list(model.leg_labels)
    if text in labels:
        return labels.index(text)
    try:
        k = int(text)
    except ValueError:
        raise UsageError(f"{flag} {text}: not a leg label (f11_1 ... {labels[-1]}) or an "
                         "index") from None
    if not 0 <= k < model.n_legs:
        raise UsageError(f"{flag} {text}: out of range; the {model.rows} x {model.cols} "
                         f"layout has legs 0 to {model.n_legs - 1}")
    return k


def finite_leg_bounds(model, lower: str, upper: str, needs: str, strict: bool = False):
    """``(lower, upper)`` (n,) [N] from the texts of ``--lower`` and ``--upper``
    (:func:`leg_array`), both finite (``needs`` says what needs them: "the capacity") and
    ``lower <= upper`` for every leg (``strict``: ``lower < upper``)."""
    n = model.n_legs
    lo, hi = (np.broadcast_to(np.asarray(leg_array(text, n, name), dtype=float), (n,)).copy()
              for text, name in ((lower, "lower"), (upper, "upper")))
    for flag, v in (("--lower", lo), ("--upper", hi)):
        if not np.isfinite(v).all():
            raise UsageError(f"{flag}: {needs} needs finite force bounds")
    bad = lo >= hi if strict else lo > hi
    if bad.any():
        raise UsageError(f"--lower is {'not below' if strict else 'above'} --upper for leg "
                         f"{model.leg_labels[int(np.argmax(bad))]}")
    return lo, hi


# ----------------------------------------------------------------------------- errors
def exit_code(err: BaseException) -> int:
    """docs/conventions.md: 2 bad input (an output path that is not a regular file
    included), 3 infeasible, 1 anything else."""
    from dynamics.errors import SimulationError

    if isinstance(err, InfeasibleError):
        return EXIT_INFEASIBLE
    if isinstance(err, SimulationError):
        return EXIT_ERROR
    if isinstance(err, (DynamicsError, InvalidProblemError, UsageError, OutputPathError)):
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
