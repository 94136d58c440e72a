"""``mcpm search-w``: the paper's penalty-coefficient search (Section 4.2, Steps 1-4).

Scans ``w = 0, Δw, 2Δw, ...`` up to ``--w-max`` with the step-horizon penalty allocation
(exact LP or PSO) and reports the first ``w`` whose trajectory mutation ``U`` is at most
``--max-mutation K``, with its peak force ``H``, beside the exact mutation-constrained
optimum (``min H`` s.t. ``U_t <= K``, one solve). ``--max-rate R`` gives the limit per second
instead, ``K = R dt`` with the trajectory's sample period ``dt``; the grid of ``w`` stays per
sample, and the output gives ``w`` and ``U`` per second as well where ``dt`` is known.
"""

from __future__ import annotations

import argparse
import json
import sys

__all__ = ["add_parser", "run"]

EXIT_INFEASIBLE = 3


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Register ``search-w`` on an ``argparse`` sub-parser collection; sets ``func=run``."""
    from allocator.api import W_MAX

    from .common import add_model_arguments, add_pso_arguments, option_type

    p = subparsers.add_parser(
        "search-w",
        help="smallest penalty coefficient w meeting a force-mutation limit",
        description=__doc__.splitlines()[0],
    )
    add_model_arguments(p)
    limit = p.add_mutually_exclusive_group(required=True)
    limit.add_argument(
        "--max-mutation",
        type=option_type("--max-mutation"),
        metavar="K",
        help="largest tolerable force mutation K [N per sample]",
    )
    limit.add_argument(
        "--max-rate",
        type=option_type("--max-rate"),
        metavar="R",
        help="largest tolerable rate of change of a leg force [N/s], instead of "
        "--max-mutation: K = R * dt with the trajectory's sample period dt",
    )
    p.add_argument(
        "--dw",
        type=option_type("--dw"),
        default=1.0,
        metavar="D",
        help="grid step of w per sample (default 1, as in the paper)",
    )
    p.add_argument(
        "--w-max", type=option_type("--w-max"), default=1000.0, metavar="W",
        help=f"largest w per sample tried (default 1000; at most {W_MAX:g})"
    )
    p.add_argument(
        "--optimizer",
        choices=("exact", "pso"),
        default="exact",
        help="optimiser of each step-horizon allocation (default exact)",
    )
    add_pso_arguments(p)
    p.add_argument(
        "--no-compare", action="store_true", help="skip the exact mutation-constrained comparison"
    )
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    """Run the search and print a summary (text or JSON); exit 3 if no ``w`` meets ``K``."""
    from allocator import InvalidProblemError
    from allocator.search import WeightSearchError, search_penalty_weight

    from .common import build_problem, check_pso_options, option_usage, pso_options

    check_pso_options(args, args.optimizer)
    seed = 0 if args.seed is None else args.seed
    pso = pso_options(args) if args.optimizer == "pso" else None
    problem = build_problem(args)[0]  # (problem, dynamics, times)
    dt = problem.sample_period  # known whenever --max-rate is given (build_problem checks)
    K = args.max_mutation if args.max_rate is None else args.max_rate * dt
    try:
        res = search_penalty_weight(
            problem,
            K,
            dw=args.dw,
            w_max=args.w_max,
            optimizer=args.optimizer,
            pso_options=pso,
            seed=seed,
            compare=not args.no_compare,
        )  # a bar over the grid on a usable terminal
    except WeightSearchError as err:
        print(f"error: {err}", file=sys.stderr)
        return EXIT_INFEASIBLE
    except InvalidProblemError as err:
        raise option_usage(err) from err
    if args.json:
        out = res.to_dict()
        out.update(
            seed=seed if pso else None,
            particles=pso.swarm_size if pso else None,
            iterations=pso.max_iterations if pso else None,
            samples=problem.n_samples,
            legs=problem.n_forces,
            **_rates(res, dt, args.max_rate),
        )
        print(json.dumps(out, indent=2))
    else:
        print(res.summary())
        if dt is not None:
            r = _rates(res, dt, args.max_rate)
            print(f"per second         sample period {dt:.6g} s: K = {r['max_rate']:.6g} N/s,"
                  f" w = {r['w_rate']:.6g} N per N/s, U = {r['U_rate']:.4f} N/s")
    return 0


def _rates(res, dt: float | None, max_rate: float | None) -> dict:
    """The search's limit, chosen ``w`` and mutations per second (``None`` without a sample
    period): ``max_rate = K / dt``, ``w_rate = w dt``, ``U_rate = U / dt``."""
    if dt is None:
        return dict(sample_period=None, max_rate=None, w_rate=None, U_rate=None,
                    U_constrained_rate=None)
    return dict(
        sample_period=dt,
        max_rate=res.max_mutation / dt if max_rate is None else max_rate,
        w_rate=res.w * dt,
        U_rate=res.U / dt,
        U_constrained_rate=None if res.U_constrained is None else res.U_constrained / dt,
    )
