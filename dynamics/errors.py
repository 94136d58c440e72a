"""Exception hierarchy of :mod:`dynamics`: one root, specific subclasses that say where.

Messages count samples and data rows from 1 (sample ``k`` is data row ``k`` of a trajectory
CSV); the ``sample`` and ``leg`` attributes are 0-based indices (docs/conventions.md).
"""

from __future__ import annotations

__all__ = [
    "DynamicsError",
    "ConfigError",
    "TrajectoryError",
    "PoseError",
    "SingularityError",
    "CosimError",
    "SimulationError",
    "ForceFileError",
    "NonFiniteError",
]


class DynamicsError(Exception):
    """Root of every error raised by :mod:`dynamics`."""


class ConfigError(DynamicsError, ValueError):
    """A model parameter or configuration file is malformed or non-physical.

    Attributes
    ----------
    key : str
        Dotted key of the offending entry (e.g. ``"load.inertia"``).
    """

    def __init__(self, key: str, message: str):
        self.key = key
        super().__init__(f"{key}: {message}")


def _located(message: str, row: int | None, column: str | None, path) -> str:
    """``"<path>: row <row>, column '<column>': <message>"``, leaving out what is unknown."""
    where = []
    if row is not None:
        where.append(f"row {row}")
    if column is not None:
        where.append(f"column {column!r}")
    text = f"{', '.join(where)}: {message}" if where else message
    return f"{path}: {text}" if path is not None else text


class _LocatedError(DynamicsError, ValueError):
    """An error in a file or table that names the file, the data row and the column."""

    def __init__(self, message: str, row: int | None = None, column: str | None = None,
                 path=None):
        self.row = row
        self.column = column
        self.path = None if path is None else str(path)
        self.reason = message
        super().__init__(_located(message, row, column, self.path))

    def in_file(self, path):
        """The same error naming ``path`` (itself if it names a file already)."""
        if self.path is not None:
            return self
        return type(self)(self.reason, self.row, self.column, path)


class TrajectoryError(_LocatedError):
    """A trajectory is malformed: NaN/inf, non-increasing time, bad columns, undecodable file.

    Attributes
    ----------
    row : int or None
        Data row, 1-based with the header excluded, which is also the sample number of
        messages (row ``k`` is sample ``k``, index ``k - 1``), when known.
    column : str or None
        Column name, when known.
    path : str or None
        The file, when the trajectory was read from one.
    """


class PoseError(DynamicsError, ValueError):
    """A pose is unreachable: a leg is degenerate or outside its stroke.

    The message counts samples from 1 (sample ``k`` is data row ``k`` of a trajectory CSV)
    and names the leg by its label (``MCPM.leg_labels``).

    Attributes
    ----------
    sample : int
        Sample index (0-based).
    leg : int
        Leg index in force order (0-based).
    """

    def __init__(self, message: str, sample: int, leg: int | None = None):
        self.sample = sample
        self.leg = leg
        super().__init__(message)


class SingularityError(PoseError):
    """``J_t`` is singular or worse conditioned than the configured threshold."""


class CosimError(DynamicsError, ValueError):
    """A co-simulation cannot be set up as asked: forces of the wrong shape or time base, not
    exactly six motion-driven legs, an ill-conditioned motion Jacobian."""


class SimulationError(DynamicsError):
    """The physics engine failed during a run (a diverged or reset simulation)."""


class ForceFileError(_LocatedError):
    """A force file does not match the model or the trajectory: its leg columns (layout, leg
    count), its time base, a value, or it is not a text file.

    Attributes
    ----------
    row : int or None
        Data row (1-based, header excluded), when known.
    column : str or None
        Column name, when known.
    path : str or None
        The file.
    """


class NonFiniteError(DynamicsError, ValueError):
    """The kinematics or dynamics of a sample are not finite: a value of the trajectory or of
    the model is so large that the computation overflows.

    Attributes
    ----------
    sample : int
        Sample index (0-based; messages count samples from 1).
    """

    def __init__(self, message: str, sample: int):
        self.sample = sample
        super().__init__(message)
