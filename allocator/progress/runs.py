"""The display of a run: for a stream (:func:`progress_display`), for a library run from its
``progress`` argument (:func:`run_progress`), and for the banded IPM's stages
(:class:`StageProgress`)."""

from __future__ import annotations

import sys
from collections.abc import Callable

from .display import NoProgress, ProgressBar, ProgressLines, log_writer, stream_writer
from .meter import ProgressMeter, usable_terminal

__all__ = ["StageProgress", "progress_display", "run_progress"]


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
