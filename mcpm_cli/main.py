"""``mcpm``: model export, trajectories, allocation, weight search, co-simulation and the
benchmarks."""

from __future__ import annotations

import argparse
import importlib
import json
import logging
import sys

from . import common

_SUBCOMMANDS = ("cmd_model", "cmd_trajectory", "cmd_allocate", "cmd_search_w", "cmd_cosim",
                "cmd_bench")


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit 2 (docs/conventions.md, command line)
        common.error(message)
        raise SystemExit(common.EXIT_INPUT)


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="mcpm", description="Dynamics and exact redundant force allocation of "
                     "modular combination parallel manipulators.")
    parser.add_argument("-v", "--verbose", action="store_true", help="log progress details")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    for name in _SUBCOMMANDS:
        importlib.import_module(f"mcpm_cli.{name}").add_parser(sub)
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING,
                        format="%(levelname)s %(name)s: %(message)s")
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        common.error("interrupted")
        return common.EXIT_ERROR
    except Exception as err:  # one line, mapped exit code
        if args.verbose:
            logging.exception("failed")
        common.error(err)
        return common.exit_code(err)


def print_json(data) -> None:
    json.dump(data, sys.stdout, indent=2)
    sys.stdout.write("\n")


if __name__ == "__main__":
    sys.exit(main())
