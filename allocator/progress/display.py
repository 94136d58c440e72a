"""Displays of a :class:`~.meter.ProgressMeter`: timestamped or logged lines
(:class:`ProgressLines`), a tqdm bar (:class:`ProgressBar`), or none (:class:`NoProgress`)."""

from __future__ import annotations

import functools
import logging
import sys
import threading
import time
from collections.abc import Callable

from .meter import PROGRESS_LOGGER, ProgressMeter, Writer, clock_text

__all__ = ["HEARTBEAT", "LINE_INTERVAL", "NoProgress", "ProgressBar", "ProgressLines",
           "log_writer", "stream_writer"]

LINE_INTERVAL = 3.0
"""Least time [s] between two progress lines (read when a display is made)."""
HEARTBEAT = 8.0
"""Longest time [s] without a progress line while a stage runs (read when a display is made)."""

_log = logging.getLogger(PROGRESS_LOGGER)


class _Display:
    """What a bar and lines share: the meter, a lock and a background tick."""

    def __init__(self, meter: ProgressMeter | None, clock, tick: float, background: bool):
        self.meter = meter or ProgressMeter(clock=clock)
        self.clock = self.meter.clock
        self._lock = threading.RLock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._tick = tick
        self._background = background
        self._closed = False

    # -- what a run tells its display
    def set_total(self, stages: int | None = None, work: float | None = None) -> None:
        """The run has ``stages`` stages of total weight ``work`` (default one each)."""
        with self._lock:
            if stages is not None:
                self.meter.stages = int(stages)
            if work is not None or stages is not None:
                self.meter.total = float(stages if work is None else work)
            self._update("total")

    def stage(self, message: str, work: float = 1.0, counted: bool = True) -> None:
        """A stage of weight ``work`` starts (:meth:`ProgressMeter.start`)."""
        with self._lock:
            self.meter.start(message, work, counted)
            self._update("stage")
            self._ensure_thread()

    __call__ = stage

    def advance(self, work: float = 1.0, message: str | None = None) -> None:
        """``work`` more is done (:meth:`ProgressMeter.advance`)."""
        with self._lock:
            self.meter.advance(work, message)
            self._update("work")
            self._ensure_thread()

    def skip(self, n: int = 1, work: float | None = None) -> None:
        """``n`` planned stages, of weight ``work`` (default ``n``), will not run."""
        with self._lock:
            self.meter.skip(n, float(n) if work is None else work)
            self._update("total")

    def note(self, message: str) -> None:
        """A line outside the stages (what a long stage found, at its end)."""

    def done(self, message: str) -> None:
        """The run has finished; ``message`` is its last line."""
        with self._lock:
            self.meter.finish()
        self.close()

    def poll(self) -> None:
        """What the background tick does (redraw, or a line when one is due)."""

    def close(self, completed: bool = True) -> None:
        """Stop the display (idempotent)."""
        self._closed = True
        self._stop.set()
        thread = self._thread
        if thread is not None and thread is not threading.current_thread():
            thread.join(2.0)
        self._thread = None

    def __enter__(self):
        return self

    def __exit__(self, exc_type, *exc) -> None:
        self.close(completed=exc_type is None)

    # -- internals
    def _update(self, kind: str) -> None:
        """The meter changed: ``"stage"`` (one started), ``"work"`` (work done) or
        ``"total"``."""

    def _ensure_thread(self) -> None:
        if not self._background or self._thread is not None or self._closed:
            return
        self._thread = threading.Thread(target=self._run, daemon=True, name="progress")
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.wait(self._tick):
            self.poll()


def stream_writer(stream=None) -> Writer:
    """Timestamped lines ``[hh:mm:ss +elapsed] text`` on ``stream`` (default ``sys.stderr``
    at each line)."""

    def write(text: str, elapsed: float) -> None:
        stamp = time.strftime("%H:%M:%S")
        print(f"[{stamp} +{clock_text(elapsed)}] {text}", file=stream or sys.stderr,
              flush=True)

    return write


def log_writer(logger: logging.Logger | None = None) -> Writer:
    """Lines as INFO records ``[+elapsed] text`` of ``logger`` (default
    :data:`PROGRESS_LOGGER`)."""
    logger = logger or _log

    def write(text: str, elapsed: float) -> None:
        logger.info("[+%s] %s", clock_text(elapsed), text)

    return write


class ProgressLines(_Display):
    """A meter as lines: at most one every ``interval`` seconds, one at least every
    ``heartbeat`` seconds while a stage runs.

    A stage line reads ``k/N message (ETA m:ss)``; a line while a stage runs on
    ``k/N still running: message (m:ss, ETA m:ss)``; a run counted in increments reads
    ``314/628 samples (ETA m:ss)``. A stage that starts less than ``interval`` seconds after
    the last line is told in the next line, when it is due (``interval`` after the last),
    if no later stage has started by then.

    Parameters
    ----------
    write : callable
        ``write(text, elapsed)``: :func:`stream_writer` or :func:`log_writer`.
    meter : ProgressMeter, optional
    desc : str
        Put before every line (``"pso w=500: "``).
    unit : str
        Of the increments (``"samples"``).
    interval, heartbeat : float [s]
        Default :data:`LINE_INTERVAL` and :data:`HEARTBEAT`; ``heartbeat=0``: no lines while
        a stage runs.
    quiet_start : bool
        No line before the run has lasted ``interval`` (a short run writes none); otherwise
        the first line comes at once.
    closing_line : bool
        :meth:`close` of a completed run that wrote a line writes one more, with the work
        done and the time taken.
    bound : bool
        The total is an upper bound (a search that may stop early): the ETA reads
        ``at most m:ss left``.
    body : callable, optional
        ``body(heartbeat) -> str`` instead of the lines above.
    clock : callable, optional
        For the meter made when ``meter`` is not given.
    background : bool
        Poll from a background thread (otherwise only the calls and :meth:`poll` write).
    """

    def __init__(self, write: Writer, meter: ProgressMeter | None = None, *, desc: str = "",
                 unit: str = "", interval: float | None = None, heartbeat: float | None = None,
                 quiet_start: bool = False, closing_line: bool = False, bound: bool = False,
                 body: Callable[[bool], str] | None = None, clock=None, background: bool = True):
        interval = LINE_INTERVAL if interval is None else float(interval)
        heartbeat = HEARTBEAT if heartbeat is None else float(heartbeat)
        positive = [x for x in (interval, heartbeat) if x > 0]
        tick = min(max(min(positive) / 4, 0.01), 0.5) if positive else 0.5
        super().__init__(meter, clock, tick, background and bool(positive))
        self.write, self.desc, self.unit = write, desc, unit
        self.interval, self.heartbeat = interval, heartbeat
        self.quiet_start, self.closing_line, self.bound = quiet_start, closing_line, bound
        self.body = body
        self.lines = 0
        self._last: float | None = None
        self._pending = False

    def _eta_text(self) -> str:
        eta = self.meter.eta()
        if eta is None:
            return ""
        return f"at most {clock_text(eta)} left" if self.bound else f"ETA {clock_text(eta)}"

    def text(self, heartbeat: bool = False) -> str:
        """The line the display would write now (``heartbeat``: a still-running line)."""
        if self.body is not None:
            return self.desc + self.body(heartbeat)
        m, eta = self.meter, self._eta_text()
        if m.started and heartbeat:
            inner = clock_text(m.running()) + (f", {eta}" if eta else "")
            pos = f"{m.position()} " if m.counted else ""
            text = f"{pos}still running: {m.message} ({inner})"
        elif m.started or m.stages is not None:
            text = m.label() + (f" ({eta})" if eta else "")
        else:
            text = m.counts(self.unit) + (f" ({eta})" if eta else "")
            if m.message:
                text += f": {m.message}"
        return self.desc + text

    def _emit(self, text: str, now: float) -> None:
        self.write(text, now - self.meter.t0)
        self._last = now
        self._pending = False
        self.lines += 1

    def _due(self, now: float) -> bool:
        if self._last is None:
            return not self.quiet_start or now - self.meter.t0 >= self.interval
        return now - self._last >= self.interval

    def _update(self, kind: str) -> None:
        if kind == "total" or self._closed:
            return
        self._pending = True
        now = self.clock()
        if self._due(now):
            self._emit(self.text(), now)

    def poll(self) -> None:
        """Write the line that is due, if any: a stage told late, or a still-running line."""
        with self._lock:
            if self._closed:
                return
            now = self.clock()
            if self._pending and self._due(now):
                self._emit(self.text(), now)
            elif (self.heartbeat > 0 and self._last is not None
                  and now - self._last >= max(self.heartbeat, self.interval)
                  and (self.meter.started or self.body is not None)):
                self._emit(self.text(heartbeat=True), now)

    def note(self, message: str) -> None:
        with self._lock:
            if not self._closed:
                self.write(self.desc + message, self.meter.elapsed())
                self._last = self.clock()
                self.lines += 1

    def done(self, message: str) -> None:
        super().done(message)
        with self._lock:
            self.write(message, self.meter.elapsed())
            self.lines += 1

    def close(self, completed: bool = True) -> None:
        if self._closed:
            return
        super().close(completed)
        with self._lock:
            if completed and self.closing_line and self.lines:
                self.meter.finish()
                what = self.meter.counts(self.unit) if self.unit else "done"
                self.write(f"{self.desc}{what} in {clock_text(self.meter.elapsed())}",
                           self.meter.elapsed())


@functools.cache
def _bar_class():
    """``tqdm.auto.tqdm`` with a ``{status}`` field for its ``bar_format``."""
    from tqdm.auto import tqdm

    class _Bar(tqdm):
        status = ""

        @property
        def format_dict(self):
            return {**super().format_dict, "status": self.status}

    return _Bar


class ProgressBar(_Display):
    """A meter as a tqdm bar: the share of the work done, then the stage (``k/N``), its
    message and running time, the elapsed time and the ETA of :meth:`ProgressMeter.eta`,
    redrawn every ``interval`` seconds while the run lasts.

    Parameters
    ----------
    desc : str
        Label of the bar.
    meter : ProgressMeter, optional
    stream : text stream, optional
        Default ``sys.stderr`` (at construction).
    unit : str
        Of the increments (``"samples"``).
    interval : float [s]
        Redraw interval of the background refresh, and least time between two redraws for
        work done (a stage that starts is drawn at once).
    leave : bool
        Keep the bar on screen when it closes.
    bound : bool
        The total is an upper bound: the ETA reads ``at most m:ss left``.
    clock : callable, optional
        For the meter made when ``meter`` is not given.
    background : bool
        Redraw from a background thread.
    """

    def __init__(self, desc: str, meter: ProgressMeter | None = None, *, stream=None,
                 unit: str = "", interval: float = 1.0, leave: bool = True, bound: bool = False,
                 clock=None, background: bool = True):
        import tqdm  # noqa: F401 - fail here, not at the first update, if tqdm is missing

        super().__init__(meter, clock, max(interval, 0.01), background)
        self.desc, self.unit, self.interval, self.leave = desc, unit, interval, leave
        self.stream = stream or sys.stderr
        self.bound = bound
        self.bar = None
        self._drawn: float | None = None

    def _ensure_bar(self):
        if self.bar is None:
            self.bar = _bar_class()(desc=self.desc, total=self.meter.total, file=self.stream,
                                    leave=self.leave, dynamic_ncols=True, mininterval=0.0,
                                    bar_format=self._format())
        return self.bar

    def _format(self) -> str:
        if self.meter.total:
            return "{desc}: {percentage:3.0f}%|{bar}| {status}"
        return "{desc}: {status}"

    def text(self) -> str:
        """The bar's text after the percentage: stage or counts, elapsed time, ETA."""
        m = self.meter
        eta = m.eta()
        parts = []
        if m.started:
            parts.append(f"{m.label()[:72]} ({clock_text(m.running())})")
        elif m.stages is not None:
            parts.append(m.label())
        else:
            parts.append(m.counts(self.unit))
        parts.append(f"{clock_text(m.elapsed())} elapsed")
        if eta is not None:
            parts.append(f"at most {clock_text(eta)} left" if self.bound
                         else f"ETA {clock_text(eta)}")
        return ", ".join(parts)

    def _draw(self) -> None:
        bar = self._ensure_bar()
        bar.bar_format = self._format()
        bar.total = self.meter.total
        bar.n = min(self.meter.done, self.meter.total or self.meter.done)
        bar.status = self.text()
        bar.refresh()
        self._drawn = self.clock()

    def _update(self, kind: str) -> None:
        if self._closed:
            return
        if kind != "work" or self._drawn is None or self.clock() - self._drawn >= self.interval:
            self._draw()

    def poll(self) -> None:
        with self._lock:
            if not self._closed and self.bar is not None:
                self._draw()

    def note(self, message: str) -> None:
        with self._lock:
            if self.bar is not None:
                self.bar.write(message, file=self.stream)
            else:
                print(message, file=self.stream, flush=True)

    def done(self, message: str) -> None:
        super().done(message)
        print(message, file=self.stream, flush=True)

    def close(self, completed: bool = True) -> None:
        if self._closed and self.bar is None:
            return
        super().close(completed)
        with self._lock:
            if self.bar is not None:
                if completed:
                    self._draw()
                self.bar.close()
                self.bar = None


class NoProgress:
    """The display of a silent run: every call does nothing."""

    meter = None

    def set_total(self, stages=None, work=None) -> None:
        pass

    def stage(self, message, work=1.0, counted=True) -> None:
        pass

    __call__ = stage

    def advance(self, work=1.0, message=None) -> None:
        pass

    def skip(self, n=1, work=None) -> None:
        pass

    def note(self, message) -> None:
        pass

    def done(self, message) -> None:
        pass

    def poll(self) -> None:
        pass

    def close(self, completed: bool = True) -> None:
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        pass
