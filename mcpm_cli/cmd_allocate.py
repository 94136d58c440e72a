"""``mcpm allocate``: allocate leg forces and write a force file (docs/conventions.md)."""

from __future__ import annotations

import sys

import numpy as np

from allocator import allocate
from dynamics.trajectory import write_csv_atomic

from .common import UsageError, add_model_arguments, build_problem, leg_array


def add_parser(sub):
    p = sub.add_parser("allocate", help="allocate leg forces along a trajectory")
    add_model_arguments(p)
    p.add_argument("--method", required=True,
                   choices=["mp", "least_norm", "minmax", "penalty", "constrained"])
    p.add_argument("--w", type=float, default=0.0, help="penalty coefficient (penalty)")
    p.add_argument("--horizon", choices=["step", "trajectory"], default="step")
    p.add_argument("--optimizer", choices=["exact", "pso"], default="exact")
    p.add_argument("--seed", type=int, default=0, help="PSO seed")
    p.add_argument("--max-mutation", type=float, help="K [N] (constrained)")
    p.add_argument("--solver", help="backend (step: daqp|highs|clarabel; trajectory: "
                   "ipm|clarabel|highs|linprog)")
    p.add_argument("--lower", help="lower force bound [N], scalar or per leg (comma-separated)")
    p.add_argument("--upper", help="upper force bound [N], scalar or per leg")
    p.add_argument("--leg-max-mutation", help="per-leg mutation bound [N] (any method)")
    p.add_argument("--out", required=True, metavar="FILE", help="force CSV to write")
    p.add_argument("--quiet", action="store_true", help="no summary")
    p.set_defaults(func=run)


def run(args) -> int:
    if args.method == "constrained" and args.max_mutation is None:
        raise UsageError("--method constrained needs --max-mutation K")
    if args.method != "penalty" and args.optimizer == "pso":
        raise UsageError("--optimizer pso needs --method penalty")
    problem0, dyn, times = build_problem(args)
    n = problem0.n_forces
    lower = leg_array(args.lower, n, "lower")
    upper = leg_array(args.upper, n, "upper")
    mm = leg_array(args.leg_max_mutation, n, "leg-max-mutation")
    problem = problem0
    if lower is not None or upper is not None or mm is not None:
        from allocator import AllocationProblem

        problem = AllocationProblem(dyn.J, dyn.b, lower=lower, upper=upper, max_mutation=mm,
                                    t=problem0.t)
    res = allocate(problem, args.method, w=args.w, horizon=args.horizon,
                   max_mutation=args.max_mutation, solver=args.solver, optimizer=args.optimizer,
                   seed=args.seed, progress=None)
    data = np.column_stack([problem.t, res.forces])
    write_csv_atomic(args.out, ["t", *dyn.labels], data)
    if not args.quiet:
        r = res.residuals(problem)
        print(res.summary())
        print(f"residual |J tau - b| max {r['dynamics']:.3e} (relative "
              f"{r['dynamics_relative']:.1e}); dynamics {times['dynamics']:.4f} s; "
              f"T = {problem.n_samples}, n = {n}")
        print(f"wrote    {args.out}", file=sys.stderr)
    return 0
