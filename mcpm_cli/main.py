"""``mcpm``: model export, trajectories, allocation, weight search, co-simulation and the
benchmarks."""

from __future__ import annotations

import argparse
import importlib
import json
import logging
import os
import re
import sys
import warnings

from . import common, extras

_SUBCOMMANDS = ("cmd_model", "cmd_trajectory", "cmd_allocate", "cmd_search_w", "cmd_cosim",
                "cmd_bench", "cmd_study")

_NUMBER = re.compile(r"^-(\.?\d|inf|nan)", re.IGNORECASE)
"""An argument that starts like a negative number (``-3000,-3000``, ``-1e3``, ``-inf``) is a
value, not an option: no option of ``mcpm`` starts with a digit."""

_log = logging.getLogger("mcpm")


class _Parser(argparse.ArgumentParser):
    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self._negative_number_matcher = _NUMBER

    def error(self, message):  # one line, exit 2 (docs/conventions.md, command line)
        common.error(message)
        raise SystemExit(common.EXIT_INPUT)


class _StderrHandler(logging.StreamHandler):
    """A handler that writes to the current ``sys.stderr`` (it may be replaced after start)."""

    def __init__(self):
        super().__init__()
        self.setFormatter(logging.Formatter("%(levelname)s %(name)s: %(message)s"))

    @property
    def stream(self):
        return sys.stderr

    @stream.setter
    def stream(self, value):
        pass


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="mcpm", description="Dynamics and exact redundant force allocation of "
                     "modular combination parallel manipulators.")
    parser.add_argument("-v", "--verbose", action="store_true",
                        help="log progress details, library warnings and, on failure, the "
                        "traceback")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    for name in _SUBCOMMANDS:
        importlib.import_module(f"mcpm_cli.{name}").add_parser(sub)
    _add_verbose(sub)
    return parser


def _add_verbose(subparsers) -> None:
    """``-v`` after a subcommand too (``mcpm allocate -v ...``), at every level."""
    for p in subparsers.choices.values():
        p.add_argument("-v", "--verbose", action="store_true", default=argparse.SUPPRESS,
                       help="as mcpm -v")
        for action in p._actions:
            if isinstance(action, argparse._SubParsersAction):
                _add_verbose(action)


def _configure_logging(verbose: bool) -> None:
    """Log records to stderr: INFO and above with ``--verbose``, else WARNING and above."""
    root = logging.getLogger()
    if not any(isinstance(h, _StderrHandler) for h in root.handlers):
        root.addHandler(_StderrHandler())
    root.setLevel(logging.INFO if verbose else logging.WARNING)


def _log_warning(message, category, filename, lineno, file=None, line=None) -> None:
    """``warnings.showwarning`` of the command line: a library warning is logged at INFO (shown
    with ``--verbose``), never printed."""
    _log.info("%s: %s (%s:%s)", category.__name__, message, filename, lineno)


def main(argv=None) -> int:
    """Run ``mcpm`` with ``argv`` (default ``sys.argv[1:]``); returns the exit code."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as stop:  # usage error (one line printed) or --help
        return stop.code if isinstance(stop.code, int) else common.EXIT_INPUT
    _configure_logging(args.verbose)
    with warnings.catch_warnings():
        warnings.simplefilter("default")
        warnings.showwarning = _log_warning
        return _run(args)


def _run(args) -> int:
    """Run the subcommand; an error becomes one ``error:`` line and its exit code.

    A command that needs an extra (:mod:`mcpm_cli.extras`) checks for its modules before any
    work; a missing one is one line naming the extra to install, exit 2.
    """
    command = extras.command_name(args)
    try:
        extras.require(command)
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        common.error("interrupted")
        return common.EXIT_INTERRUPTED
    except Exception as err:  # one line, mapped exit code
        if args.verbose:
            _log.error("failed", exc_info=err)
        err = extras.explain(err, command)
        common.error(err)
        return common.exit_code(err)


def print_json(data) -> None:
    json.dump(data, sys.stdout, indent=2)
    sys.stdout.write("\n")


def entry() -> None:
    """The ``mcpm`` console script: :func:`main`, then exit without the interpreter's teardown.

    Every file is written and closed and the threads are joined when :func:`main` returns;
    what is left is unloading the compiled libraries, which costs about 0.15 s after a solve
    (LLVM's static destructors) for nothing a user needs.
    """
    code = main()
    try:
        sys.stdout.flush()
        sys.stderr.flush()
    finally:
        logging.shutdown()
        os._exit(code)


if __name__ == "__main__":
    entry()
