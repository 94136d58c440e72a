"""``--memory-limit``: the memory a command may plan for, checked before any large array.

Every command that builds a model, an inverse dynamics or an allocation estimates the memory
it needs first (:mod:`dynamics.resources`, :func:`allocator.resources.allocation_memory`) and
refuses with exit 2 and the estimate when it exceeds the limit: by default the machine's
physical memory, or ``--memory-limit GB``. A large estimate that fits is stated on stderr.
"""

from __future__ import annotations

import sys

__all__ = ["add_memory_argument", "memory_limit", "note_estimate", "allocation_settings",
           "check_allocation"]

_NOTE_ABOVE = 1e9  # estimates above this many bytes are stated before the work starts


def _gigabytes(text: str) -> float:
    import argparse
    import math

    try:
        value = float(text)
    except ValueError as err:
        raise argparse.ArgumentTypeError(f"expected a number of GB, got {text!r}") from err
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"must be a finite number of GB > 0, got {text!r}")
    return value


def add_memory_argument(parser) -> None:
    """Add ``--memory-limit GB`` to ``parser``."""
    parser.add_argument("--memory-limit", type=_gigabytes, default=None, metavar="GB",
                        help="largest estimated memory the command may plan for, in GB "
                        "(default: the machine's physical memory); a larger estimate is "
                        "refused with exit 2 before the work starts")


def memory_limit(args) -> float | None:
    """The limit in bytes (``None``: the machine's physical memory)."""
    gb = getattr(args, "memory_limit", None)
    return None if gb is None else gb * 1e9


def note_estimate(estimate: float, what: str) -> None:
    """State an estimate above 1 GB on stderr before the work starts."""
    if estimate > _NOTE_ABOVE:
        print(f"note: {what} needs an estimated {estimate / 1e9:.3g} GB of memory",
              file=sys.stderr)


def _limit_text(args) -> str:
    gb = getattr(args, "memory_limit", None)
    return f"the --memory-limit of {gb:g} GB" if gb is not None else \
        "this machine's memory (--memory-limit GB raises the limit)"


def allocation_settings(args, kw: dict) -> None:
    """Put ``Settings(memory_limit=...)`` into the exact allocation's keyword arguments when
    ``--memory-limit`` is given (PSO takes no settings; its estimate is checked here)."""
    limit = memory_limit(args)
    if limit is not None and kw.get("optimizer", "exact") != "pso":
        from allocator import Settings

        kw["settings"] = Settings(memory_limit=limit)


def check_allocation(args, problem, method: str, kw: dict) -> None:
    """Refuse an allocation whose estimated memory exceeds the limit (bad input, exit 2, with
    the estimate), and state a large estimate that fits."""
    from allocator import InvalidProblemError, MemoryLimitError, Settings
    from allocator.api import ALIASES
    from allocator.resources import check_allocation_memory

    method = ALIASES.get(method, method)
    settings = kw.get("settings") or Settings(memory_limit=memory_limit(args))
    what = (f"the allocation ({method}, {kw.get('horizon', 'step')} horizon, "
            f"{problem.n_samples} samples, {problem.n_forces} legs)")
    try:
        estimate = check_allocation_memory(problem, method, kw.get("horizon", "step"),
                                           kw.get("solver"), settings, gap=kw.get("gap"),
                                           optimizer=kw.get("optimizer", "exact"))
    except MemoryLimitError as err:
        raise InvalidProblemError("memory", f"{what} needs an estimated "
                                  f"{err.estimate / 1e9:.3g} GB, more than "
                                  f"{_limit_text(args)}") from None
    note_estimate(estimate, what)
