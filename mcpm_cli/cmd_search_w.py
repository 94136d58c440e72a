"""``mcpm search-w``: the paper's penalty-coefficient search (Section 4.2, Steps 1-4).

Scans ``w = 0, Δw, 2Δw, ...`` up to ``--w-max`` with the step-horizon penalty allocation
(exact LP or PSO) and reports the first ``w`` whose trajectory mutation ``U`` is at most
``--max-mutation K``, with its peak force ``H``, beside the exact mutation-constrained
optimum (``min H`` s.t. ``U_t <= K``, one solve).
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

    from .common import add_model_arguments, count, number

    p = subparsers.add_parser(
        "search-w",
        help="smallest penalty coefficient w meeting a force-mutation limit",
        description=__doc__.splitlines()[0],
    )
    add_model_arguments(p)
    p.add_argument(
        "--max-mutation",
        type=number(0.0, strict=True),
        required=True,
        metavar="K",
        help="largest tolerable force mutation K [N]",
    )
    p.add_argument(
        "--dw",
        type=number(0.0, strict=True),
        default=1.0,
        metavar="D",
        help="grid step of w (default 1, as in the paper)",
    )
    p.add_argument(
        "--w-max", type=number(0.0, high=W_MAX), default=1000.0, metavar="W",
        help="largest w tried (default 1000)"
    )
    p.add_argument(
        "--optimizer",
        choices=("exact", "pso"),
        default="exact",
        help="optimiser of each step-horizon allocation (default exact)",
    )
    p.add_argument("--seed", type=count(0), default=None, metavar="S",
                   help="PSO seed (--optimizer pso; default 0)")
    p.add_argument(
        "--no-compare", action="store_true", help="skip the exact mutation-constrained comparison"
    )
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    """Run the search and print a summary (text or JSON); exit 3 if no ``w`` meets ``K``."""
    from allocator.search import WeightSearchError, search_penalty_weight

    from .common import UsageError, build_problem

    if args.seed is not None and args.optimizer != "pso":
        raise UsageError("--seed applies to --optimizer pso")
    seed = 0 if args.seed is None else args.seed
    problem = build_problem(args)[0]  # (problem, dynamics, times)
    try:
        res = search_penalty_weight(
            problem,
            args.max_mutation,
            dw=args.dw,
            w_max=args.w_max,
            optimizer=args.optimizer,
            seed=seed,
            compare=not args.no_compare,
        )  # a bar over the grid on a usable terminal
    except WeightSearchError as err:
        print(f"error: {err}", file=sys.stderr)
        return EXIT_INFEASIBLE
    if args.json:
        out = res.to_dict()
        out.update(
            seed=seed if args.optimizer == "pso" else None,
            samples=problem.n_samples,
            legs=problem.n_forces,
        )
        print(json.dumps(out, indent=2))
    else:
        print(res.summary())
    return 0
