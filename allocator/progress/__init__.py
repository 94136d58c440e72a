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

from .display import (
    HEARTBEAT,
    LINE_INTERVAL,
    NoProgress,
    ProgressBar,
    ProgressLines,
    log_writer,
    stream_writer,
)
from .meter import PROGRESS_LOGGER, ProgressMeter, clock_text, usable_terminal
from .runs import StageProgress, progress_display, run_progress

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
