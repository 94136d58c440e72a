"""Progress bars (tqdm, on stderr) of the banded IPM's iterations, one per trajectory stage."""

from __future__ import annotations

import os
import sys
from collections.abc import Callable

__all__ = ["StageProgress", "usable_terminal"]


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


class StageProgress:
    """One bar per stage, told of every IPM iterate through :meth:`callback`.

    A stage solved again (a retry) continues its bar. Safe from the stage threads (tqdm
    serialises the writes).

    Parameters
    ----------
    n_samples : int
        Shown in each bar's label.
    interval : float [s]
        Least time between redraws of a bar.
    file : text stream, optional
        Where the bars go (default ``sys.stderr``).
    """

    def __init__(self, n_samples: int, interval: float = 0.5, file=None):
        self.n_samples = n_samples
        self.interval = interval
        self.file = file
        self.bars: dict[int, object] = {}

    def callback(self, stage: int) -> Callable[[int, float, float, float], None]:
        """The function :func:`~allocator.backends.banded_ipm.solve_staged` calls per iterate."""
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

    def close(self) -> None:
        """Close every bar."""
        for bar in self.bars.values():
            bar.close()
        self.bars.clear()
