"""``mcpm allocate``: allocate leg forces and write a force file (docs/conventions.md)."""

from __future__ import annotations

import sys

import numpy as np

from allocator import InvalidProblemError, allocate
from dynamics.trajectory import write_csv_atomic

from .common import (
    METHOD_CHOICES,
    add_allocation_arguments,
    add_model_arguments,
    add_rate_arguments,
    allocation_kwargs,
    announce_compilation,
    build_problem,
    check_output_file,
    input_files,
    option_usage,
    uses_banded_ipm,
)
from .memory import check_allocation


def add_parser(sub):
    p = sub.add_parser("allocate", help="allocate leg forces along a trajectory")
    add_model_arguments(p)
    p.add_argument("--method", required=True, choices=METHOD_CHOICES)
    add_allocation_arguments(p, "penalty coefficient per sample (penalty; default 0)")
    add_rate_arguments(p)
    p.add_argument("--lower", help="lower force bound [N], scalar or per leg (comma-separated; "
                   "may be negative: --lower -3000)")
    p.add_argument("--upper", help="upper force bound [N], scalar or per leg")
    p.add_argument("--leg-max-mutation", help="per-leg mutation bound [N] (any method), "
                   "scalar or per leg")
    p.add_argument("--out", required=True, metavar="FILE", help="force CSV to write (a "
                   "regular file, or a symbolic link to one, written through it; not an "
                   "input of the command)")
    p.add_argument("--quiet", action="store_true", help="no summary")
    p.set_defaults(func=run)


def run(args) -> int:
    kw = allocation_kwargs(args, args.method)
    check_output_file(args.out, inputs=input_files(args))
    if uses_banded_ipm(args.method, kw):
        announce_compilation()
    problem, dyn, times = build_problem(args, args.lower, args.upper, args.leg_max_mutation)
    check_allocation(args, problem, args.method, kw)  # the estimate, before any large array
    try:
        res = allocate(problem, args.method, **kw)  # progress bars on a usable terminal
    except InvalidProblemError as err:
        raise option_usage(err) from err
    data = np.column_stack([problem.t, res.forces])
    write_csv_atomic(args.out, ["t", *dyn.labels], data)
    if not args.quiet:
        r = res.residuals(problem)
        print(res.summary())
        print(f"residual |J tau - b| max {r['dynamics']:.3e} (relative "
              f"{r['dynamics_relative']:.1e}); dynamics {times['dynamics']:.4f} s; "
              f"T = {problem.n_samples}, n = {problem.n_forces}")
        print(f"wrote    {args.out}", file=sys.stderr)
    return 0
