"""``mcpm model``: print the resolved model."""

from __future__ import annotations

from dynamics import model_to_dict

from .common import add_model_arguments, build_model


def add_parser(sub):
    p = sub.add_parser("model", help="print the resolved model")
    add_model_arguments(p, trajectory=False)
    p.add_argument("--json", action="store_true", help="JSON output (the default)")
    p.set_defaults(func=run)


def run(args) -> int:
    from .main import print_json

    print_json(model_to_dict(build_model(args)))
    return 0
