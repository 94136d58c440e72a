"""Wrench-feasible workspace slices: over a grid of platform poses along two chosen axes,
whether the legs can hold the static load (and optionally a stated acceleration) within their
bounds, and with what capacity margin.

At each pose of the grid (the other four coordinates at the base pose), the twist is zero and
the acceleration is the given one; the inverse dynamics gives ``J`` and the wrench ``b``, and
the capacity margin (:func:`allocator.capacity.capacity_margin`) says how much wrench the legs
have left there: positive inside the wrench-feasible workspace, negative outside, zero on its
boundary. A pose where a leg leaves its stroke or ``J`` is worse conditioned than the model
allows is unreachable. Each row of the grid (one value of the first axis) is one case of the
studies engine (:func:`studies.engine.run_cases`): on Dask, cached and resumable.
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass

import numpy as np

from .cases import case_key
from .cluster import CONNECT_TIMEOUT
from .engine import EngineReport, Task, run_cases

__all__ = ["AXES", "WorkspaceStudy", "WorkspaceResult", "run_workspace_study",
           "solve_workspace_row"]

_log = logging.getLogger(__name__)

AXES = ("x", "y", "z", "phi_x", "phi_y", "phi_z")
"""The pose coordinates a slice can span [m, m, m, rad, rad, rad]."""


@dataclass(frozen=True)
class WorkspaceStudy:
    """A slice of the wrench-feasible workspace.

    Parameters
    ----------
    model : dynamics.MCPM
    axes : (str, str)
        Two of :data:`AXES`.
    ranges : ((float, float), (float, float))
        Their ranges [m or rad], relative to ``pose``.
    points : (int, int)
        Grid points along each (at least 2).
    lower, upper : float or (n,) [N]
        Finite force bounds.
    pose : (6,) [m, rad], optional
        The base pose (default the model's home pose).
    acceleration : (6,) [m/s², rad/s²], optional
        ``qdd`` of every pose (default zero: the static load).
    """

    model: object
    axes: tuple = ("x", "y")
    ranges: tuple = ((-0.05, 0.05), (-0.05, 0.05))
    points: tuple = (21, 21)
    lower: object = -3000.0
    upper: object = 3000.0
    pose: object = None
    acceleration: object = None

    def __post_init__(self):
        if len(self.axes) != 2 or self.axes[0] == self.axes[1] or any(
                a not in AXES for a in self.axes):
            raise ValueError(f"axes: two different ones of {', '.join(AXES)}, got "
                             f"{self.axes!r}")
        for (lo, hi), name in zip(self.ranges, self.axes, strict=True):
            if not (np.isfinite(lo) and np.isfinite(hi) and lo < hi):
                raise ValueError(f"ranges: {name} needs a finite range lo < hi, got "
                                 f"({lo}, {hi})")
        if any(int(p) < 2 for p in self.points):
            raise ValueError(f"points: at least 2 along each axis, got {self.points!r}")
        n = self.model.n_legs
        for name in ("lower", "upper"):
            v = np.broadcast_to(np.asarray(getattr(self, name), float), (n,))
            if not np.isfinite(v).all():
                raise ValueError(f"{name}: the capacity margin needs finite force bounds")
        pose = self.model.home_pose if self.pose is None else self.pose
        object.__setattr__(self, "pose", np.asarray(pose, dtype=float).reshape(6))
        acc = np.zeros(6) if self.acceleration is None else self.acceleration
        object.__setattr__(self, "acceleration", np.asarray(acc, dtype=float).reshape(6))

    def grid(self):
        """``(values of the first axis, values of the second)`` [m or rad]."""
        return tuple(np.linspace(lo, hi, int(p)) for (lo, hi), p in
                     zip(self.ranges, self.points, strict=True))


@dataclass(frozen=True)
class WorkspaceResult:
    """A computed slice.

    Attributes
    ----------
    study : WorkspaceStudy
    u, v : (P,), (Q,)
        The grid along the two axes (relative to the base pose).
    margin : (P, Q) [N]
        Capacity margin (NaN where unreachable or not computed).
    reachable : (P, Q) bool
    engine : EngineReport
    """

    study: WorkspaceStudy
    u: np.ndarray
    v: np.ndarray
    margin: np.ndarray
    reachable: np.ndarray
    engine: EngineReport

    @property
    def feasible(self) -> np.ndarray:
        """Reachable poses where the load is within the bounds (margin >= 0)."""
        return self.reachable & (np.nan_to_num(self.margin, nan=-1.0) >= 0)


@dataclass(frozen=True)
class _Shared:
    model: object
    axes: tuple
    v: np.ndarray
    pose: np.ndarray
    acceleration: np.ndarray
    lower: np.ndarray
    upper: np.ndarray


def solve_workspace_row(u_value: float, shared: _Shared) -> dict:
    """One row of the grid (the first axis at ``u_value``): margins and reachability."""
    from allocator.capacity import capacity_margin
    from dynamics.inverse import inverse_dynamics
    from dynamics.kinematics import _condition_numbers, leg_kinematics
    from dynamics.trajectory import Trajectory

    model = shared.model
    i, j = (AXES.index(a) for a in shared.axes)
    Q = shared.v.size
    q = np.repeat(shared.pose[None], Q, axis=0)
    q[:, i] += u_value
    q[:, j] += shared.v
    traj = Trajectory(np.arange(float(Q)), q, np.zeros((Q, 6)),
                      np.repeat(shared.acceleration[None], Q, axis=0))
    kin = leg_kinematics(model, traj, check=False)
    leg = model.module.leg
    Js = kin.J.copy()
    Js[:, 3:, :] /= model.moment_scale
    ok = ((kin.L >= leg.min_length) & (kin.L <= leg.max_length)).all(axis=1) & (
        _condition_numbers(Js) <= model.max_condition)
    margin = np.full(Q, np.nan)
    if ok.any():
        sub = Trajectory(traj.t[ok], q[ok], traj.qd[ok], traj.qdd[ok])
        dyn = inverse_dynamics(model, sub, check=False)
        cap = capacity_margin(dyn.J, dyn.b, shared.lower, shared.upper,
                              moment_length=model.moment_scale)
        margin[ok] = cap.margin
    return {"u": float(u_value), "reachable": [bool(x) for x in ok],
            "margin_N": [None if not np.isfinite(m) else float(m) for m in margin]}


def run_workspace_study(study: WorkspaceStudy, cache_dir: str | os.PathLike | None = None, *,
                        scheduler: str | None = None, client=None, n_workers: int | None = None,
                        limit: int | None = None, progress=None, verbose: bool = False,
                        connect_timeout: float = CONNECT_TIMEOUT) -> WorkspaceResult:
    """Compute the slice on Dask, one case per row of the grid (arguments as
    :func:`studies.engine.run_cases`)."""
    from dynamics import model_to_dict

    u, v = study.grid()
    n = study.model.n_legs
    lower = np.broadcast_to(np.asarray(study.lower, float), (n,)).copy()
    upper = np.broadcast_to(np.asarray(study.upper, float), (n,)).copy()
    if np.any(lower > upper):
        raise ValueError("lower: a lower bound exceeds its upper bound")
    shared = _Shared(study.model, tuple(study.axes), v, study.pose, study.acceleration, lower,
                     upper)
    common = {"study": "workspace", "model": model_to_dict(study.model),
              "axes": list(study.axes), "v": [float(x) for x in v],
              "pose": [float(x) for x in study.pose],
              "acceleration": [float(x) for x in study.acceleration],
              "lower": [float(x) for x in lower], "upper": [float(x) for x in upper]}
    tasks = [Task(case_key({**common, "u": float(x)}), f"{study.axes[0]} = {x:.6g}", float(x),
                  {"u": float(x), "study": "workspace"}) for x in u]
    report = run_cases(tasks, solve_workspace_row, shared, cache_dir=cache_dir,
                       scheduler=scheduler, client=client, n_workers=n_workers, limit=limit,
                       progress=progress, verbose=verbose, connect_timeout=connect_timeout)
    margin = np.full((u.size, v.size), np.nan)
    reach = np.zeros((u.size, v.size), bool)
    for k, out in enumerate(report.outcomes):
        if out is not None and out.ok:
            margin[k] = [np.nan if m is None else m for m in out.row["margin_N"]]
            reach[k] = out.row["reachable"]
    return WorkspaceResult(study, u, v, margin, reach, report)
