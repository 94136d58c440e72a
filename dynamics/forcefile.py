"""Force files: the CSV that ``mcpm allocate`` writes, read back against a model and a
trajectory (docs/conventions.md, "Files")."""

from __future__ import annotations

import csv
import os
from pathlib import Path

import numpy as np

from .errors import ForceFileError

__all__ = ["read_force_csv"]


def read_force_csv(path: str | os.PathLike, labels, t: np.ndarray,
                   rtol: float = 1e-9) -> np.ndarray:
    """Leg forces ``(T, n)`` [N] from a force CSV, checked against the model and trajectory.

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
        Naming the mismatch: the leg columns (another layout, another leg count), the number
        of rows, a time, or a value that is not a finite number (row and column).
    """
    path = Path(path)
    labels = list(labels)
    t = np.asarray(t, dtype=float)
    try:
        with open(path, newline="") as fh:
            rows = list(csv.reader(fh))
    except OSError as err:
        raise ForceFileError(f"{path}: cannot read ({err.strerror or err})") from err
    if not rows:
        raise ForceFileError(f"{path}: empty file")
    header = [h.strip() for h in rows[0]]
    if not header or header[0] != "t":
        raise ForceFileError(f"{path}: the first column must be 't', got {header[:1]}",
                             column=header[0] if header else None)
    cols = header[1:]
    if cols != labels:
        if len(cols) != len(labels):
            raise ForceFileError(f"{path}: {len(cols)} leg columns, the model has "
                                 f"{len(labels)} legs ({labels[0]} ... {labels[-1]})")
        k = next(i for i, (a, b) in enumerate(zip(cols, labels, strict=True)) if a != b)
        raise ForceFileError(f"{path}: leg column {k + 1} is {cols[k]!r}, the model's is "
                             f"{labels[k]!r} (another layout?)", column=cols[k])
    data = rows[1:]
    if len(data) != t.size:
        raise ForceFileError(f"{path}: {len(data)} rows, the trajectory has {t.size} samples")
    out = np.empty((t.size, len(header)))
    for r, row in enumerate(data):
        if len(row) != len(header):
            raise ForceFileError(f"{path}: {len(row)} values, expected {len(header)}", row=r + 1)
        for c, text in enumerate(row):
            try:
                v = float(text)
            except ValueError:
                v = np.nan
            if not np.isfinite(v):
                raise ForceFileError(f"{path}: not a finite number: {text!r}", row=r + 1,
                                     column=header[c])
            out[r, c] = v
    span = max(float(t[-1] - t[0]), 1.0) if t.size > 1 else 1.0
    dt = np.abs(out[:, 0] - t)
    if dt.max() > rtol * span:
        r = int(np.argmax(dt > rtol * span))
        raise ForceFileError(f"{path}: t = {out[r, 0]:.10g} s, the trajectory's sample is at "
                             f"{t[r]:.10g} s (another time base?)", row=r + 1, column="t")
    return out[:, 1:]
