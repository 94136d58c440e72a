"""Shared command-line plumbing: model/trajectory arguments, problem building, exit codes."""

from __future__ import annotations

import argparse
import sys
import time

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

__all__ = ["add_model_arguments", "build_model", "build_problem", "UsageError", "exit_code",
           "error"]

EXIT_OK, EXIT_ERROR, EXIT_INPUT, EXIT_INFEASIBLE = 0, 1, 2, 3


class UsageError(Exception):
    """Bad command-line usage detected after parsing."""


def add_model_arguments(parser: argparse.ArgumentParser, trajectory: bool = True) -> None:
    """``--modules MxN``, ``--config FILE`` and (optionally) ``--trajectory FILE``."""
    parser.add_argument("--modules", metavar="MxN", help="layout, e.g. 2x2 (default: the "
                        "config file's, else 1x2)")
    parser.add_argument("--config", metavar="FILE", help="TOML model file "
                        "(overrides of the paper's model)")
    if trajectory:
        parser.add_argument("--trajectory", metavar="FILE", help="trajectory CSV (default: "
                            "the paper's Eq. (27))")


def build_model(args):
    layout = parse_layout(args.modules) if getattr(args, "modules", None) else None
    return load_config(getattr(args, "config", None), layout)


def build_problem(args, lower=None, upper=None, max_mutation=None):
    """Model, trajectory and dynamics from the arguments -> ``(problem, dynamics, times)``."""
    t0 = time.perf_counter()
    model = build_model(args)
    path = getattr(args, "trajectory", None)
    traj = read_trajectory_csv(path) if path else paper_trajectory()
    t1 = time.perf_counter()
    dyn = inverse_dynamics(model, traj)
    t2 = time.perf_counter()
    problem = AllocationProblem(dyn.J, dyn.b, lower=lower, upper=upper,
                                max_mutation=max_mutation, t=traj.t)
    return problem, dyn, {"load": t1 - t0, "dynamics": t2 - t1}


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


def error(message: str) -> None:
    """One line on stderr beginning ``error:``."""
    print(f"error: {' '.join(str(message).split())}", file=sys.stderr)


def leg_array(text: str | None, n: int, name: str):
    """Parse a scalar or comma-separated per-leg value."""
    if text is None:
        return None
    try:
        vals = np.array([float(v) for v in str(text).split(",")])
    except ValueError as err:
        raise UsageError(f"--{name}: expected a number or {n} comma-separated numbers") from err
    if vals.size not in (1, n):
        raise UsageError(f"--{name}: expected 1 or {n} values, got {vals.size}")
    return vals[0] if vals.size == 1 else vals

