"""The work of a run and its ETA (:class:`ProgressMeter`), and what every display shares:
the progress logger, the writer type, whether a stream is a usable terminal, the clock text."""

from __future__ import annotations

import logging
import os
import time
from collections.abc import Callable

__all__ = ["PROGRESS_LOGGER", "Writer", "ProgressMeter", "clock_text", "usable_terminal"]

PROGRESS_LOGGER = "allocator.progress"
"""Name of the logger that carries the library's progress lines (INFO records)."""

_log = logging.getLogger(PROGRESS_LOGGER)
if _log.level == logging.NOTSET:
    _log.setLevel(logging.INFO)

Writer = Callable[[str, float], None]
"""Where progress lines go: ``write(text, elapsed_seconds)``."""


def usable_terminal(stream) -> bool:
    """Whether ``stream`` is a terminal with a size a progress bar can use: at least 20
    columns and 1 line (a terminal that reports 0 x 0 is not)."""
    try:
        if not stream.isatty():
            return False
        size = os.get_terminal_size(stream.fileno())
    except (AttributeError, OSError, ValueError):
        return False
    return size.columns >= 20 and size.lines >= 1


def clock_text(seconds: float) -> str:
    """``"1:02:03"`` or ``"2:03"`` for a duration [s]."""
    seconds = max(int(seconds), 0)
    h, rest = divmod(seconds, 3600)
    m, s = divmod(rest, 60)
    return f"{h}:{m:02d}:{s:02d}" if h else f"{m}:{s:02d}"


# ----------------------------------------------------------------------------- the meter
class ProgressMeter:
    """Work done out of a total, and the ETA it implies.

    Work comes in stages (:meth:`start`; each has a weight, its share of the total) or in
    increments (:meth:`advance`, e.g. one per sample); both may be mixed. The rate is the
    work done divided by the time it took, from the start of the first work to the last
    piece finished; the ETA is the remaining work divided by that rate, less the time since
    (never less than the time the stages after the running one need at that rate).

    Parameters
    ----------
    total : float, optional
        Work of the whole run (default: unknown, no ETA).
    stages : int, optional
        Number of stages the run reports (shown as ``k/stages``).
    clock : callable, optional
        Seconds of a monotonic clock (default ``time.perf_counter``).
    """

    def __init__(self, total: float | None = None, stages: int | None = None,
                 clock: Callable[[], float] | None = None):
        self.clock = clock or time.perf_counter
        now = self.clock()
        self.t0 = now
        self.total = None if total is None else float(total)
        self.stages = None if stages is None else int(stages)
        self.done = 0.0
        self.finished = 0
        self.started = False
        self.message = ""
        self.stage_t0 = now
        self.counted = True
        self._stage_work = 0.0  # weight of the running stage
        self._stage_done = 0.0  # of which advanced
        self._t_work0: float | None = None  # when the first work began
        self._t_done = now  # when the work done last grew

    def start(self, message: str, work: float = 1.0, counted: bool = True) -> None:
        """A stage of weight ``work`` starts; the running one (if any) has finished.
        ``counted=False``: a stage outside the ``k/stages`` count (a preamble)."""
        now = self.clock()
        self._finish(now)
        self.started, self.message, self.stage_t0 = True, message, now
        self.counted = counted
        self._stage_work, self._stage_done = max(float(work), 0.0), 0.0
        if work > 0 and self._t_work0 is None:
            self._t_work0 = now

    def finish(self) -> None:
        """The running stage (if any) has finished."""
        self._finish(self.clock())

    def _finish(self, now: float) -> None:
        if not self.started:
            return
        rest = self._stage_work - self._stage_done
        if rest > 0:
            self.done += rest
        if self._stage_work > 0:
            self._t_done = now
        self.finished += int(self.counted)
        self.started = False
        self._stage_work = self._stage_done = 0.0

    def advance(self, work: float = 1.0, message: str | None = None) -> None:
        """``work`` more is done (within the running stage, if any)."""
        now = self.clock()
        if self._t_work0 is None:
            self._t_work0 = self.stage_t0 if self.started else self.t0
        if work > 0:
            self.done += work
            self._t_done = now
            if self.started:
                self._stage_done += work
        if message is not None:
            self.message = message

    def skip(self, stages: int = 1, work: float = 0.0) -> None:
        """``stages`` planned stages, of total weight ``work``, will not run."""
        if self.stages is not None:
            self.stages = max(self.stages - stages, self.finished + int(self.started))
        if self.total is not None:
            self.total = max(self.total - work, self.done + self._pending())

    def _pending(self) -> float:
        return max(self._stage_work - self._stage_done, 0.0) if self.started else 0.0

    def rate(self) -> float | None:
        """Work per second measured on the work done (``None`` before any)."""
        if self.done <= 0 or self._t_work0 is None:
            return None
        span = self._t_done - self._t_work0
        return self.done / span if span > 0 else None

    def eta(self) -> float | None:
        """Seconds left: the remaining work over :meth:`rate` (``None`` if either is
        unknown)."""
        rate = self.rate()
        if self.total is None or rate is None:
            return None
        remaining = max(self.total - self.done, 0.0)
        since = max(self.clock() - self._t_done, 0.0)
        return max(remaining / rate - since, max(remaining - self._pending(), 0.0) / rate)

    def elapsed(self) -> float:
        """Seconds since the meter was made."""
        return self.clock() - self.t0

    def running(self) -> float:
        """Seconds the running stage has run (0 if none)."""
        return self.clock() - self.stage_t0 if self.started else 0.0

    def position(self) -> str:
        """``"3/57"`` (the running stage and the total) or ``"3"``."""
        k = self.finished + int(self.started and self.counted)
        return f"{k}/{self.stages}" if self.stages is not None else f"{k}"

    def fraction(self) -> float | None:
        """Share of the total done (``None`` if the total is unknown)."""
        if not self.total:
            return None
        return min(self.done / self.total, 1.0)

    def label(self) -> str:
        """``"3/57 message"`` of the running stage (without the number if it is not
        counted); ``"57/57 stages"`` once no stage runs."""
        if self.started:
            return f"{self.position()} {self.message}" if self.counted else self.message
        return f"{self.position()} stages"

    def counts(self, unit: str = "") -> str:
        """``"314/628 samples"`` (work done and total) or ``"314 samples"``."""
        total = "" if self.total is None else f"/{self.total:g}"
        return f"{self.done:g}{total} {unit}".rstrip()


# ----------------------------------------------------------------------------- displays
