"""Force files: the CSV that ``mcpm allocate`` writes, read back against a model and a
trajectory (docs/conventions.md, "Files")."""

from __future__ import annotations

import csv
import os
from pathlib import Path

import numpy as np

from .errors import ForceFileError
from .textfile import data_lines, read_text

__all__ = ["read_force_csv"]


def read_force_csv(path: str | os.PathLike, labels, t: np.ndarray,
                   rtol: float = 1e-9) -> np.ndarray:
    """Leg forces ``(T, n)`` [N] from a force CSV, checked against the model and trajectory.

    The file is UTF-8 text, with or without a byte-order mark, with LF, CRLF or CR line ends;
    blank lines at its end are ignored.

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
        count), the number of rows, a time, a value that is not a finite number (row, 1-based
        as the samples, and column), or a file that is not UTF-8 text.
    """
    path = Path(path)
    labels = list(labels)
    t = np.asarray(t, dtype=float)
    rows = _rows(path)
    header = [h.strip() for h in rows[0]]
    _check_header(path, header, labels)
    data = rows[1:]
    if len(data) != t.size:
        raise ForceFileError(f"{len(data)} rows, the trajectory has {t.size} samples", path=path)
    out = _values(path, data, header)
    span = max(float(t[-1] - t[0]), 1.0) if t.size > 1 else 1.0
    dt = np.abs(out[:, 0] - t)
    if dt.max() > rtol * span:
        r = int(np.argmax(dt > rtol * span))
        raise ForceFileError(f"t = {out[r, 0]:.10g} s, the trajectory's sample is at "
                             f"{t[r]:.10g} s (another time base?)", row=r + 1, column="t",
                             path=path)
    return out[:, 1:]


def _rows(path: Path) -> list[list[str]]:
    """The CSV rows of the file, trailing blank lines left out."""
    lines = data_lines(read_text(path, lambda why: ForceFileError(why, path=path)))
    if not lines or not lines[0].strip():
        raise ForceFileError("empty file", path=path)
    try:
        return list(csv.reader(lines))
    except csv.Error as err:
        raise ForceFileError(f"not a CSV file ({err})", path=path) from err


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


def _values(path: Path, data: list[list[str]], header: list[str]) -> np.ndarray:
    out = np.empty((len(data), len(header)))
    for r, row in enumerate(data):
        if not any(c.strip() for c in row):
            raise ForceFileError("empty line inside the data", row=r + 1, path=path)
        if len(row) != len(header):
            raise ForceFileError(f"{len(row)} values, expected {len(header)}", row=r + 1,
                                 path=path)
        for c, text in enumerate(row):
            try:
                v = float(text)
            except ValueError:
                v = np.nan
            if not np.isfinite(v):
                raise ForceFileError(f"not a finite number: {text!r}", row=r + 1,
                                     column=header[c], path=path)
            out[r, c] = v
    return out
