"""Force files: the CSV that ``mcpm allocate`` writes, read back against a model and a
trajectory (docs/conventions.md, "Files")."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from .errors import ForceFileError
from .textfile import read_lines
from .trajectory import VALUE_RANGES, check_ranges, csv_rows, csv_values

__all__ = ["read_force_csv", "FORCE_FILE_MAX_BYTES", "FORCE_MAX"]


FORCE_FILE_MAX_BYTES = 16 * 2**30
"""Size limit of a force CSV (16 GiB)."""
FORCE_MAX = 1e12
"""Largest magnitude of a force [N] in a force file; a value beyond it is bad input naming its
row and column."""


def read_force_csv(path: str | os.PathLike, labels, t: np.ndarray,
                   rtol: float = 1e-9) -> np.ndarray:
    """Leg forces ``(T, n)`` [N] from a force CSV, checked against the model and trajectory.

    The file is UTF-8 text, with or without a byte-order mark, with LF, CRLF or CR line ends;
    blank lines at its end are ignored. It is read in chunks, up to
    :data:`FORCE_FILE_MAX_BYTES`, from a regular file only.

    Parameters
    ----------
    path : path of a CSV with header ``t,<label>,...``
    labels : sequence of str
        The model's leg labels in force order (``MCPM.leg_labels``).
    t : (T,) [s]
        The trajectory's sample times; the file's ``t`` column must match them.
    rtol : float
        Relative tolerance of the time match (relative to the trajectory's span).

    Raises
    ------
    ForceFileError
        Naming the file and the mismatch: the leg columns (another layout, another leg
        count), the number of rows, a time, a value that is not a finite number or is beyond
        :data:`FORCE_MAX` N (row, 1-based as the samples, and column), or a file that is not
        a regular file of UTF-8 text within the size limit.
    """
    path = Path(path)
    labels = list(labels)
    t = np.asarray(t, dtype=float)

    def fail(why, row=None, column=None):
        return ForceFileError(why, row=row, column=column, path=path)

    lines = read_lines(path, fail, FORCE_FILE_MAX_BYTES, "a force file",
                       max_line=max(2**20, 64 * (len(labels) + 1)))
    rows = csv_rows(lines, fail)
    header = [h.strip() for h in next(rows)[1]]
    _check_header(path, header, labels)
    beyond = 0  # rows after the trajectory's last sample: counted for the message only

    def within():
        nonlocal beyond
        for k, row in rows:
            if k > t.size:
                beyond += 1
                continue
            yield k, row

    out = csv_values(within(), header, fail, fields="{m} values, expected {n}",
                     number="not a finite number: {cell!r}",
                     finite="not a finite number: {cell!r}", max_rows=t.size)
    if out.shape[0] + beyond != t.size:
        raise ForceFileError(f"{out.shape[0] + beyond} rows, the trajectory has {t.size} "
                             f"samples", path=path)
    check_ranges(out, header, {"t": VALUE_RANGES["t"], **{lab: (FORCE_MAX, "N")
                                                          for lab in labels}}, fail)
    span = max(float(t[-1] - t[0]), 1.0) if t.size > 1 else 1.0
    dt = np.abs(out[:, 0] - t)
    if dt.max() > rtol * span:
        r = int(np.argmax(dt > rtol * span))
        raise ForceFileError(f"t = {out[r, 0]:.10g} s, the trajectory's sample is at "
                             f"{t[r]:.10g} s (another time base?)", row=r + 1, column="t",
                             path=path)
    return out[:, 1:]


def _check_header(path: Path, header: list[str], labels: list[str]) -> None:
    if not header or header[0] != "t":
        raise ForceFileError(f"the first column must be 't', got {header[:1]}",
                             column=header[0] if header else None, path=path)
    cols = header[1:]
    if cols == labels:
        return
    if len(cols) != len(labels):
        raise ForceFileError(f"{len(cols)} leg columns, the model has {len(labels)} legs "
                             f"({labels[0]} ... {labels[-1]})", path=path)
    k = next(i for i, (a, b) in enumerate(zip(cols, labels, strict=True)) if a != b)
    raise ForceFileError(f"leg column {k + 1} is {cols[k]!r}, the model's is {labels[k]!r} "
                         f"(another layout?)", column=cols[k], path=path)
