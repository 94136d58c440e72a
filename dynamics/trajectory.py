r"""Platform trajectories: pose samples with first and second time derivatives.

A pose is ``q = (x, y, z, phi_x, phi_y, phi_z)`` [m, rad] of ``{P}`` in ``{O}``, Tait--Bryan
extrinsic X-Y-Z (``R = Rz Ry Rx``). Derivatives are of these coordinates (not the angular
velocity; :func:`dynamics.kinematics.angular_velocity` converts).

CSV format (docs/conventions.md): header ``t,x,y,z,phi_x,phi_y,phi_z`` optionally followed by
``dx,...,dphi_z`` and ``ddx,...,ddphi_z``. Without derivative columns, derivatives come from a
cubic spline through the samples (not-a-knot ends).
"""

from __future__ import annotations

import csv
import math
import os
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import TrajectoryError
from .textfile import read_lines, write_text_atomic

__all__ = [
    "Trajectory",
    "POSE_COLUMNS",
    "paper_trajectory",
    "sinusoidal_trajectory",
    "from_samples",
    "read_trajectory_csv",
    "write_trajectory_csv",
    "TRAJECTORY_MAX_BYTES",
    "MAX_SAMPLES",
    "VALUE_RANGES",
]

POSE_COLUMNS = ("x", "y", "z", "phi_x", "phi_y", "phi_z")
_D1 = tuple("d" + c for c in POSE_COLUMNS)
_D2 = tuple("dd" + c for c in POSE_COLUMNS)


def _real(name: str, value) -> np.ndarray:
    """``value`` as a float array; raises :class:`TrajectoryError` unless it holds real
    numbers (complex values, strings and objects are not cast)."""
    try:
        arr = np.asarray(value)
    except (TypeError, ValueError) as err:
        raise TrajectoryError(f"{name} is not a numeric array ({err})") from err
    if arr.dtype.kind not in "iuf":
        raise TrajectoryError(f"{name} must hold real numbers, got dtype {arr.dtype}")
    return arr.astype(float, copy=False)


def _check_finite(name: str, arr: np.ndarray, columns: Sequence[str]) -> None:
    bad = ~np.isfinite(arr)
    if bad.any():
        r, c = np.argwhere(bad)[0]
        raise TrajectoryError(f"{name} is NaN or inf", row=int(r) + 1, column=columns[c])


@dataclass(frozen=True)
class Trajectory:
    """Pose samples and their derivatives.

    Attributes
    ----------
    t : (T,) [s], strictly increasing
    q : (T, 6) [m, rad]
    qd : (T, 6) [m/s, rad/s]
    qdd : (T, 6) [m/s², rad/s²]
    """

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray

    def __post_init__(self):
        t = _real("t", self.t).reshape(-1)
        T = t.shape[0]
        if T < 1:
            raise TrajectoryError("trajectory has no samples")
        _check_finite("t", t[:, None], ["t"])
        if T > 1 and not (np.diff(t) > 0).all():
            k = int(np.flatnonzero(np.diff(t) <= 0)[0])
            raise TrajectoryError("t must be strictly increasing", row=k + 2, column="t")
        arrs = {}
        for name, cols in (("q", POSE_COLUMNS), ("qd", _D1), ("qdd", _D2)):
            a = _real(name, getattr(self, name))
            if a.shape != (T, 6):
                raise TrajectoryError(f"{name} must have shape ({T}, 6), got {a.shape}")
            _check_finite(name, a, cols)
            arrs[name] = a
        object.__setattr__(self, "t", t)
        for k, v in arrs.items():
            object.__setattr__(self, k, v)

    def __len__(self) -> int:
        return self.t.shape[0]

    def resample(self, n_samples: int) -> Trajectory:
        """Resample on ``n_samples`` uniform times over the same span (quintic Hermite
        through positions, rates and accelerations is overkill here: a cubic spline of each
        of ``q``, ``qd`` and ``qdd`` is used)."""
        if isinstance(n_samples, bool) or not isinstance(n_samples, int | np.integer) \
                or n_samples < 2:
            raise TrajectoryError(f"resampling needs an integer number of samples >= 2, got "
                                  f"{n_samples!r}")
        if len(self) < 2:
            raise TrajectoryError("a trajectory of one sample cannot be resampled")
        tn = np.linspace(self.t[0], self.t[-1], n_samples)
        with np.errstate(all="ignore"):
            from scipy.interpolate import CubicSpline

            arrays = [CubicSpline(self.t, a, axis=0)(tn) for a in (self.q, self.qd, self.qdd)]
        return Trajectory(tn, *arrays)


def sinusoidal_trajectory(t, amplitude, omega, offset=None, phase=None) -> Trajectory:
    r"""``q_i(t) = offset_i + amplitude_i \sin(omega_i t + phase_i)`` with exact derivatives.

    Parameters
    ----------
    t : (T,) [s]
    amplitude, omega, offset, phase : (6,) or scalar [m or rad, rad/s, m or rad, rad]
    """
    t = np.asarray(t, dtype=float)
    A = np.broadcast_to(np.asarray(amplitude, dtype=float), (6,))
    w = np.broadcast_to(np.asarray(omega, dtype=float), (6,))
    c = np.zeros(6) if offset is None else np.broadcast_to(np.asarray(offset, float), (6,))
    p = np.zeros(6) if phase is None else np.broadcast_to(np.asarray(phase, float), (6,))
    arg = t[:, None] * w + p
    return Trajectory(t, c + A * np.sin(arg), A * w * np.cos(arg), -A * w**2 * np.sin(arg))


def paper_trajectory(dt: float = 0.1, n_samples: int = 628) -> Trajectory:
    r"""The paper's Eq. (27), sampled at ``t_k = dt k``, ``k = 1..n_samples``.

    .. math::
        (x, y, z) = (0.010, 0.007, 0.003)\sin(0.1t) + (0, 0, 0.778)\ \mathrm{m},\quad
        (\varphi_x, \varphi_y, \varphi_z) = (0.10, 0.07, 0.03)\sin(0.1t)\ \mathrm{rad}.
    """
    t = dt * np.arange(1, n_samples + 1)
    return sinusoidal_trajectory(t, [0.010, 0.007, 0.003, 0.10, 0.07, 0.03], 0.1,
                                 offset=[0, 0, 0.778, 0, 0, 0])


def from_samples(t, q) -> Trajectory:
    """Trajectory from pose samples only; derivatives from a not-a-knot cubic spline.

    Needs at least 4 samples.
    """
    t = _real("t", t)
    q = _real("q", q)
    if t.shape[0] < 4:
        raise TrajectoryError(f"at least 4 samples are needed to derive rates, got {t.shape[0]}")
    Trajectory(t, q, np.zeros_like(q), np.zeros_like(q))  # validates t and q, names the row
    return Trajectory(t, q, _spline_derivative(t, q, 1, _D1), _spline_derivative(t, q, 2, _D2))


TRAJECTORY_MAX_BYTES = 8 * 2**30
"""Size limit of a trajectory CSV (8 GiB): 10 million samples with all 19 columns at
``repr`` precision take about 4 GB."""
MAX_SAMPLES = 10_000_000
"""Most samples of a trajectory read from a file or resampled (``mcpm trajectory
--samples``)."""
_UNITS = ("m", "m", "m", "rad", "rad", "rad")
VALUE_RANGES = {
    "t": (1e12, "s"),
    **{c: (1e3, u) for c, u in zip(POSE_COLUMNS, _UNITS, strict=True)},
    **{c: (1e6, f"{u}/s") for c, u in zip(_D1, _UNITS, strict=True)},
    **{c: (1e9, f"{u}/s²") for c, u in zip(_D2, _UNITS, strict=True)},
}
"""Largest magnitude of each column of a trajectory CSV, with its unit: times 1e12 s,
positions 1e3 m, angles 1e3 rad, first derivatives 1e6 per s, second derivatives 1e9 per s².
A value beyond it is bad input naming its row and column."""

_BLOCK_ROWS = 65536


def csv_rows(lines: Iterable[str], fail) -> Iterator[tuple[int, list[str]]]:
    """``(0, header)``, then ``(k, row)`` for data row ``k`` (1-based) of CSV ``lines``.

    Blank lines at the end are ignored; one before a data row is an error naming its row.
    ``fail(reason, row=None)`` makes the exception raised (``"empty file"``, ``"not a CSV
    file (...)"``, ``"empty line inside the data"``).
    """
    reader = csv.reader(lines)
    try:
        header = next(reader, None)
        if header is None or not any(c.strip() for c in header):
            raise fail("empty file")
        yield 0, header
        blank = None  # the first of the blank rows seen since the last data row
        for k, row in enumerate(reader, start=1):
            if not any(c.strip() for c in row):
                blank = k if blank is None else blank
                continue
            if blank is not None:
                raise fail("empty line inside the data", row=blank)
            yield k, row
    except csv.Error as err:
        raise fail(f"not a CSV file ({err})") from err


def csv_values(rows: Iterable[tuple[int, list[str]]], header: Sequence[str], fail,
               fields: str = "expected {n} fields, got {m}",
               number: str = "not a number: {cell!r}",
               finite: str = "value is NaN or inf", max_rows: int | None = None,
               too_many: str = "more than {max_rows:,} rows") -> np.ndarray:
    """The data rows of :func:`csv_rows` as a ``(T, len(header))`` float array, filled block
    by block. ``fail(reason, row=, column=)`` makes the exception; ``fields``, ``number``,
    ``finite`` and ``too_many`` are the reasons (formatted with ``n``, ``m``, ``cell`` and
    ``max_rows``) of a row with the wrong number of fields, a cell that is not a number, one
    that is NaN or inf, and a row beyond ``max_rows``."""
    n = len(header)
    blocks, block, i = [], np.empty((min(_BLOCK_ROWS, max_rows or _BLOCK_ROWS) + 1, n)), 0
    for k, row in rows:
        if max_rows is not None and k > max_rows:
            raise fail(too_many.format(max_rows=max_rows), row=k)
        if len(row) != n:
            raise fail(fields.format(n=n, m=len(row)), row=k)
        try:
            values = [float(c) for c in row]
        except ValueError:
            values = None
        if values is None or not all(map(math.isfinite, values)):
            for c, cell in enumerate(row):
                try:
                    v = float(cell)
                except ValueError:
                    raise fail(number.format(cell=cell), row=k, column=header[c]) from None
                if not math.isfinite(v):
                    raise fail(finite.format(cell=cell), row=k, column=header[c])
        block[i] = values
        i += 1
        if i == block.shape[0]:
            blocks.append(block)
            block, i = np.empty((_BLOCK_ROWS, n)), 0
    blocks.append(block[:i])
    return blocks[0] if len(blocks) == 1 else np.concatenate(blocks)


def check_ranges(data: np.ndarray, header: Sequence[str], ranges: dict, fail) -> None:
    """Raise ``fail(reason, row=, column=)`` at the first value (row by row) whose magnitude
    exceeds its column's ``ranges[column] = (limit, unit)``."""
    limits = np.array([ranges.get(h, (np.inf, ""))[0] for h in header])
    bad = np.abs(data) > limits
    if bad.any():
        r, c = (int(v) for v in np.argwhere(bad)[0])
        limit, unit = ranges[header[c]]
        raise fail(f"{data[r, c]:g} {unit} is beyond the physical range of the column, "
                   f"|{header[c]}| <= {limit:g} {unit}", row=r + 1, column=header[c])


def read_trajectory_csv(path: str | os.PathLike) -> Trajectory:
    """Read a trajectory CSV (docs/conventions.md).

    The file is UTF-8 text, with or without a byte-order mark, with LF, CRLF or CR line ends;
    blank lines at its end are ignored. It is read in chunks, up to
    :data:`TRAJECTORY_MAX_BYTES`, from a regular file only. Errors name the file, the data
    row (1-based, the header excluded: row ``k`` is sample ``k``) and the column; a value
    beyond :data:`VALUE_RANGES` is one.
    """
    path = Path(path)

    def fail(why, row=None, column=None):
        return TrajectoryError(why, row=row, column=column, path=path)

    rows = csv_rows(read_lines(path, fail, TRAJECTORY_MAX_BYTES, "a trajectory file"), fail)
    header = [h.strip() for h in next(rows)[1]]
    extra = _check_header(path, header)
    data = csv_values(rows, header, fail, max_rows=MAX_SAMPLES,
                      too_many="more than {max_rows:,} samples, the limit of a trajectory")
    check_ranges(data, header, VALUE_RANGES, fail)
    return _from_columns(path, data, extra)


def _check_header(path: Path, header: list[str]) -> list[str]:
    """The derivative columns after the pose columns; raises on any other header."""
    base = ["t", *POSE_COLUMNS]
    if header[:7] != base:
        raise TrajectoryError(f"header must start with {','.join(base)}, got "
                              f"{','.join(header)}", path=path)
    extra = header[7:]
    if extra not in ([], list(_D1), list(_D1) + list(_D2)):
        raise TrajectoryError(f"header: after the pose columns expect none, {','.join(_D1)} "
                              f"or both derivative groups; got {','.join(extra)}", path=path)
    return extra


def _from_columns(path: Path, data: np.ndarray, extra: list[str]) -> Trajectory:
    """The trajectory of parsed columns; missing derivatives from a cubic spline."""
    t, q = data[:, 0], data[:, 1:7]
    try:
        if not extra:
            return from_samples(t, q)
        qd = data[:, 7:13]
        if len(extra) == 6:
            if t.shape[0] < 4:
                raise TrajectoryError("at least 4 samples are needed to derive accelerations, "
                                      f"got {t.shape[0]}")
            qdd = _spline_derivative(t, qd, 1, _D2)
        else:
            qdd = data[:, 13:19]
        return Trajectory(t, q, qd, qdd)
    except TrajectoryError as err:
        raise err.in_file(path) from err


def _spline_derivative(t: np.ndarray, values: np.ndarray, order: int,
                       columns: Sequence[str]) -> np.ndarray:
    """Derivative ``order`` of the not-a-knot cubic spline through ``values`` at ``t``.

    Raises :class:`TrajectoryError` naming the first row and column where it is not finite
    (samples too close in time, or values too large).
    """
    with np.errstate(all="ignore"):
        try:
            from scipy.interpolate import CubicSpline

            d = CubicSpline(t, values, axis=0, bc_type="not-a-knot")(t, order)
        except ValueError:
            d = np.full_like(values, np.nan)
    bad = ~np.isfinite(d)
    if bad.any():
        r, c = np.argwhere(bad)[0]
        raise TrajectoryError("the derivative of the spline through the samples is not "
                              "finite (samples too close in time, or values too large)",
                              row=int(r) + 1, column=columns[c])
    return d


def write_trajectory_csv(traj: Trajectory, path: str | os.PathLike, derivatives: bool = True):
    """Write a trajectory CSV atomically (nothing is left behind on error)."""
    header = ["t", *POSE_COLUMNS] + (list(_D1) + list(_D2) if derivatives else [])
    cols = [traj.t[:, None], traj.q] + ([traj.qd, traj.qdd] if derivatives else [])
    write_csv_atomic(path, header, np.hstack(cols))


def write_csv_atomic(path: str | os.PathLike, header: Sequence[str], data: np.ndarray) -> None:
    """Write a numeric CSV with ``repr``-exact floats, via a temporary file and rename.

    The file gets the mode ``open()`` would give it (:func:`dynamics.textfile.write_text_atomic`).
    """
    write_text_atomic(path, csv_writer(header, data))


def csv_writer(header: Sequence[str], data: np.ndarray):
    """A function that writes ``header`` and the rows of ``data`` (``repr``-exact floats) as
    CSV to the text stream it is given (:meth:`dynamics.textfile.StagedFiles.write`)."""
    def write(fh) -> None:
        fh.write(",".join(header) + "\n")
        for row in data:
            fh.write(",".join(repr(float(v)) if math.isfinite(v) else "nan" for v in row))
            fh.write("\n")

    return write
