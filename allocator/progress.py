"""Progress of long runs: the work done, the ETA it implies, and its display on stderr.

One mechanism serves the library, the command line and the benchmarks:

* :class:`ProgressMeter` counts the work of a run (stages of given weights, samples, grid
  points) against its total; the ETA is the remaining work divided by the rate measured on
  the work already done.
* :class:`ProgressBar` draws a meter as a tqdm bar: the share of the work done, the stage,
  the elapsed time and that ETA, redrawn while a stage runs (a terminal with a size,
  :func:`usable_terminal`).
* :class:`ProgressLines` writes a meter as lines (logs, pipes, terminals of size 0 x 0): at
  most one every ``interval`` seconds (a stage that starts sooner is told in the next line),
  and one at least every ``heartbeat`` seconds while a stage runs.
* :func:`progress_display` picks a bar or timestamped lines for a stream (the command line
  and the benchmarks); :func:`run_progress` picks the display of a library run from its
  ``progress`` argument.

The library prints nothing itself. Its long runs (PSO over the samples, the penalty-weight
search, the banded IPM's stages) draw a bar on a usable terminal and otherwise send their lines
as ``logging`` records (level INFO) of the logger :data:`PROGRESS_LOGGER`
(``"allocator.progress"``). That logger's level is INFO unless the application sets another,
so an application that shows log records on stderr (``mcpm``) shows these lines whatever its
root level; ``logging.getLogger("allocator.progress").setLevel(logging.WARNING)`` or
``progress=False`` silences them. A library run that ends within ``interval`` seconds writes
no line.
"""

from __future__ import annotations

import functools
import logging
import os
import sys
import threading
import time
from collections.abc import Callable

__all__ = [
    "HEARTBEAT",
    "LINE_INTERVAL",
    "PROGRESS_LOGGER",
    "NoProgress",
    "ProgressBar",
    "ProgressLines",
    "ProgressMeter",
    "StageProgress",
    "clock_text",
    "log_writer",
    "progress_display",
    "run_progress",
    "stream_writer",
    "usable_terminal",
]

LINE_INTERVAL = 3.0
"""Least time [s] between two progress lines (read when a display is made)."""
HEARTBEAT = 8.0
"""Longest time [s] without a progress line while a stage runs (read when a display is made)."""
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


def progress_display(desc: str, stream=None, **options):
    """The progress display of a run on ``stream`` (default ``sys.stderr``): a
    :class:`ProgressBar` on a usable terminal (and tqdm installed), otherwise
    :class:`ProgressLines` of timestamped lines (:func:`stream_writer`). ``options`` go to
    both (``meter``, ``unit``, ``bound``, ``clock``, ``background``)."""
    stream = stream or sys.stderr
    if usable_terminal(stream):
        try:
            return ProgressBar(desc, stream=stream, **options)
        except ImportError:
            pass
    return ProgressLines(stream_writer(stream), **options)


def run_progress(progress: bool | None, desc: str, *, total: float | None = None,
                 stages: int | None = None, unit: str = "", bound: bool = False):
    """The display of a library run from its ``progress`` argument.

    ``None``: a bar (that disappears when the run ends) if stderr is a usable terminal,
    otherwise lines as log records of :data:`PROGRESS_LOGGER` (none for a run shorter than
    :data:`LINE_INTERVAL`, then one more at the end); ``True``: the bar on stderr whatever
    it is; ``False``: :class:`NoProgress`.
    """
    if progress is False:
        return NoProgress()
    meter = ProgressMeter(total, stages)
    if progress or usable_terminal(sys.stderr):
        try:
            return ProgressBar(desc, meter, unit=unit, interval=0.2, leave=False, bound=bound)
        except ImportError:
            if progress:
                return NoProgress()
    return ProgressLines(log_writer(), meter, desc=f"{desc}: ", unit=unit, quiet_start=True,
                         closing_line=True, bound=bound)


# ----------------------------------------------------------------------------- IPM stages
class StageProgress:
    """Progress of the banded IPM's trajectory stages, told of every iterate through
    :meth:`callback`: one tqdm bar per stage, or (``lines=True``) lines as log records of
    :data:`PROGRESS_LOGGER` that give every stage's iteration and gap (at most one line per
    :data:`LINE_INTERVAL`, none for a solve shorter than that).

    A stage solved again (a retry) continues its bar. Safe from the stage threads.

    Parameters
    ----------
    n_samples : int
        Shown in each bar's label.
    interval : float [s]
        Least time between redraws of a bar.
    file : text stream, optional
        Where the bars go (default ``sys.stderr``).
    lines : bool
        Lines instead of bars.
    """

    def __init__(self, n_samples: int, interval: float = 0.5, file=None, lines: bool = False):
        self.n_samples = n_samples
        self.interval = interval
        self.file = file
        self.bars: dict[int, object] = {}
        self._state: dict[int, tuple[int, float]] = {}
        self._lines = (ProgressLines(log_writer(), desc=f"trajectory (T = {n_samples:,}): ",
                                     quiet_start=True, closing_line=True, body=self._body)
                       if lines else None)

    @classmethod
    def for_run(cls, progress: bool | None, n_samples: int,
                interval: float = 0.5) -> StageProgress | None:
        """The progress of a solve from its ``progress`` argument: ``None`` bars on a usable
        terminal and lines otherwise, ``True`` bars, ``False`` none."""
        if progress is False:
            return None
        lines = progress is None and not usable_terminal(sys.stderr)
        return cls(n_samples, interval, lines=lines)

    def _body(self, heartbeat: bool) -> str:
        parts = [f"stage {s}: iteration {it}, gap {gap:.1e}"
                 for s, (it, gap) in sorted(self._state.items())]
        text = "; ".join(parts) or "starting"
        return text + (" (still running)" if heartbeat else "")

    def callback(self, stage: int) -> Callable[[int, float, float, float], None]:
        """The function :func:`~allocator.backends.banded_ipm.solve_staged` calls per iterate."""
        if self._lines is not None:
            lines = self._lines

            def line(it, gap, pres, dres):
                with lines._lock:
                    self._state[stage] = (it, gap)
                lines.advance(0.0)

            return line
        from tqdm.auto import tqdm

        if stage not in self.bars:
            self.bars[stage] = tqdm(desc=f"stage {stage} (T = {self.n_samples:,})", unit="it",
                                    leave=False, position=stage - 1,
                                    file=self.file or sys.stderr, mininterval=self.interval)
        bar = self.bars[stage]

        def report(it, gap, pres, dres):
            bar.set_postfix_str(f"gap {gap:.1e}", refresh=False)
            bar.update(1)

        return report

    def close(self, completed: bool = True) -> None:
        """Close every bar (or the lines; a run that did not complete writes no closing
        line)."""
        for bar in self.bars.values():
            bar.close()
        self.bars.clear()
        if self._lines is not None:
            self._lines.close(completed)
