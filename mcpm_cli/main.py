"""``mcpm``: model export, trajectories, allocation, weight search, co-simulation and the
benchmarks.

How a command ends, whatever it is doing (docs/conventions.md, command line):

* Ctrl-C (SIGINT): ``error: interrupted``, exit 130;
* SIGTERM: ``error: terminated``, exit 143; SIGHUP (the terminal closed): ``error: hung up``,
  exit 129. :func:`main` turns them into :class:`Terminated`, raised in the main thread like
  Ctrl-C's :class:`KeyboardInterrupt`, so that both unwind the command the same way: every
  ``finally`` runs, temporary files are removed (no partial output file), a study's cluster
  is shut down and its finished cases stay in its cache. A signal the parent process set to
  be ignored (``nohup``) stays ignored.
* Standard output closed by its reader (``mcpm model --json | head -1``): nothing more is
  written and nothing is said, exit 141 (128 + SIGPIPE, what a shell reports for a tool that
  SIGPIPE ended).

This module imports only the standard library at import time, so that a signal that arrives
while the rest loads is already handled by :func:`main`.
"""

from __future__ import annotations

import argparse
import contextlib
import errno
import importlib
import json
import logging
import os
import re
import select
import signal
import sys
import threading
import warnings

EXIT_ERROR, EXIT_INPUT = 1, 2  # as mcpm_cli.common
EXIT_INTERRUPTED = 130  # 128 + SIGINT, as mcpm_cli.common.EXIT_INTERRUPTED
EXIT_HANGUP = 129  # 128 + SIGHUP
EXIT_BROKEN_PIPE = 141  # 128 + SIGPIPE
EXIT_TERMINATED = 143  # 128 + SIGTERM

_TERMINATION = {getattr(signal, name): (text, code) for name, text, code in (
    ("SIGTERM", "terminated", EXIT_TERMINATED), ("SIGHUP", "hung up", EXIT_HANGUP))
    if hasattr(signal, name)}
"""The termination signals :func:`main` handles: their ``error:`` text and exit code."""


class Terminated(BaseException):
    """A termination signal (SIGTERM, SIGHUP) received while :func:`main` runs.

    Raised in the main thread by the handler :func:`main` installs; a ``BaseException``, like
    :class:`KeyboardInterrupt`, so that no ``except Exception`` takes it for an error of the
    command.
    """

    def __init__(self, signum: int):
        self.signum = signum
        self.text, self.exit_code = _TERMINATION.get(signum, ("terminated", 128 + signum))
        super().__init__(self.text)


def _raise_terminated(signum, frame):
    raise Terminated(signum)


@contextlib.contextmanager
def _termination_handlers():
    """SIGTERM and SIGHUP raise :class:`Terminated` for the duration, where they have their
    default action (an ignored one stays ignored); from the main thread only."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {}
    for sig in _TERMINATION:
        if signal.getsignal(sig) is signal.SIG_DFL:
            previous[sig] = signal.signal(sig, _raise_terminated)
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


@contextlib.contextmanager
def _signals_ignored():
    """SIGINT, SIGTERM and SIGHUP ignored for the duration (the last line of a command that a
    signal already ends is written whole); from the main thread only."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {}
    for sig in (signal.SIGINT, *_TERMINATION):
        with contextlib.suppress(OSError, ValueError):
            previous[sig] = signal.signal(sig, signal.SIG_IGN)
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, signal.SIG_DFL if handler is None else handler)


def _stdout_closed() -> bool:
    """Whether standard output is a pipe or socket whose reader has gone (``poll`` reports an
    error on it); without ``poll``, assumed so."""
    if not hasattr(select, "poll"):
        return True
    try:
        fd = sys.stdout.fileno()
        poller = select.poll()
        poller.register(fd, select.POLLOUT)
        return any(ev & (select.POLLERR | select.POLLHUP) for _, ev in poller.poll(0))
    except (AttributeError, OSError, ValueError):
        return False


def _broken_stdout(err: BaseException) -> bool:
    """``err`` is a write to a closed pipe, and standard output is one."""
    return isinstance(err, OSError) and err.errno == errno.EPIPE and _stdout_closed()


def _discard_stdout() -> None:
    """Standard output to the null device: what is still buffered goes nowhere, and the
    interpreter's flush at exit does not fail on the closed pipe."""
    with contextlib.suppress(AttributeError, OSError, ValueError):
        devnull = os.open(os.devnull, os.O_WRONLY)
        try:
            os.dup2(devnull, sys.stdout.fileno())
        finally:
            os.close(devnull)


def _say(message) -> None:
    """The one ``error:`` line (as :func:`mcpm_cli.common.error`, without loading the rest of
    the command line), unless stderr cannot take it (closed, or the terminal gone)."""
    text = " ".join(str(message).split())
    if not text and isinstance(message, BaseException):
        text = type(message).__name__
    with contextlib.suppress(OSError, ValueError):
        print(f"error: {text}", file=sys.stderr, flush=True)


_SUBCOMMANDS = ("cmd_model", "cmd_trajectory", "cmd_allocate", "cmd_search_w", "cmd_capacity",
                "cmd_plan", "cmd_cosim", "cmd_bench", "cmd_study")

_NUMBER = re.compile(r"^-(\.?\d|inf|nan)", re.IGNORECASE)
"""An argument that starts like a negative number (``-3000,-3000``, ``-1e3``, ``-inf``) is a
value, not an option: no option of ``mcpm`` starts with a digit."""

_log = logging.getLogger("mcpm")


class _Parser(argparse.ArgumentParser):
    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self._negative_number_matcher = _NUMBER

    def error(self, message):  # one line, exit 2 (docs/conventions.md, command line)
        from . import common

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
    """Run ``mcpm`` with ``argv`` (default ``sys.argv[1:]``); returns the exit code.

    From the first line to the last, Ctrl-C, SIGTERM, SIGHUP and a closed standard output end
    the command as the module's docstring says, with at most one ``error:`` line and no
    traceback.
    """
    with _termination_handlers():
        try:
            code = _main(argv)
            sys.stdout.flush()  # a closed pipe shows here when the output fits the buffer
            return code
        except BaseException as err:  # noqa: BLE001 - every way out is one line and a code
            return _ended(err)


def _main(argv) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as stop:  # usage error (one line printed) or --help
        return stop.code if isinstance(stop.code, int) else EXIT_INPUT
    _configure_logging(args.verbose)
    with warnings.catch_warnings():
        warnings.simplefilter("default")
        warnings.showwarning = _log_warning
        return _run(args)


def _ended(err: BaseException) -> int:
    """The exit code of a command that ``err`` ended outside its own error handling (a
    signal, a closed standard output, an error while parsing or flushing), with its line."""
    with _signals_ignored():  # a second Ctrl-C while the line is written changes nothing
        if isinstance(err, KeyboardInterrupt):
            _say("interrupted")
            return EXIT_INTERRUPTED
        if isinstance(err, Terminated):
            _say(err.text)
            return err.exit_code
        if _broken_stdout(err):
            _discard_stdout()
            return EXIT_BROKEN_PIPE
        if isinstance(err, SystemExit):
            if err.code is None or isinstance(err.code, int):
                return err.code or 0
            _say(err.code)
            return EXIT_ERROR
        if isinstance(err, Exception):
            _say(err)
            from . import common

            return common.exit_code(err)
    raise err


def _run(args) -> int:
    """Run the subcommand; an error becomes one ``error:`` line and its exit code.

    A command that needs an extra (:mod:`mcpm_cli.extras`) checks for its modules before any
    work; a missing one is one line naming the extra to install, exit 2. A signal and a closed
    standard output are passed on to :func:`main`.
    """
    from . import common, extras

    command = extras.command_name(args)
    try:
        extras.require(command)
        return int(args.func(args) or 0)
    except Exception as err:  # one line, mapped exit code
        if _broken_stdout(err):
            raise
        if args.verbose:
            _log.error("failed", exc_info=err)
        err = extras.explain(err, command)
        common.error(err)
        return common.exit_code(err)


def print_json(data) -> None:
    json.dump(data, sys.stdout, indent=2)
    sys.stdout.write("\n")


def _release_multiprocessing() -> None:
    """Run :mod:`multiprocessing`'s exit finalizers, as the interpreter's exit would: the
    semaphores of a study's worker queues are unlinked, and the resource tracker finds none
    to report as leaked."""
    util = sys.modules.get("multiprocessing.util")
    run_finalizers = getattr(util, "_run_finalizers", None)
    if run_finalizers is not None:
        with contextlib.suppress(Exception):
            run_finalizers(0)


def entry() -> None:
    """The ``mcpm`` console script: :func:`main`, then exit without the interpreter's teardown.

    Every file is written and closed and the threads are joined when :func:`main` returns;
    what is left is unloading the compiled libraries, which costs about 0.15 s after a solve
    (LLVM's static destructors) for nothing a user needs. What the teardown would do for
    :mod:`multiprocessing` is done here (:func:`_release_multiprocessing`).
    """
    code = main()
    try:
        with _signals_ignored():
            for stream in (sys.stdout, sys.stderr):
                with contextlib.suppress(OSError, ValueError):
                    stream.flush()
            _release_multiprocessing()
            logging.shutdown()
    finally:
        os._exit(code)


if __name__ == "__main__":
    entry()
