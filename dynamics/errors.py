"""Exception hierarchy of :mod:`dynamics`: one root, specific subclasses that say where."""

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


class TrajectoryError(DynamicsError, ValueError):
    """A trajectory is malformed: NaN/inf, non-increasing time, bad columns.

    Attributes
    ----------
    row : int or None
        Data row (1-based, header excluded) or sample index, when known.
    column : str or None
        Column name, when known.
    """

    def __init__(self, message: str, row: int | None = None, column: str | None = None):
        self.row = row
        self.column = column
        where = []
        if row is not None:
            where.append(f"row {row}")
        if column is not None:
            where.append(f"column {column!r}")
        super().__init__(f"{', '.join(where)}: {message}" if where else message)


class PoseError(DynamicsError, ValueError):
    """A pose is unreachable: a leg is degenerate or outside its stroke.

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


class ForceFileError(DynamicsError, ValueError):
    """A force file does not match the model or the trajectory: its leg columns (layout, leg
    count), its time base, or a value.

    Attributes
    ----------
    row : int or None
        Data row (1-based, header excluded), when known.
    column : str or None
        Column name, when known.
    """

    def __init__(self, message: str, row: int | None = None, column: str | None = None):
        self.row = row
        self.column = column
        where = []
        if row is not None:
            where.append(f"row {row}")
        if column is not None:
            where.append(f"column {column!r}")
        super().__init__(f"{', '.join(where)}: {message}" if where else message)
