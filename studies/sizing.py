"""Sizing study: which layout and actuator rating carry a payload along a trajectory.

A grid over layouts, payload mass, a trajectory speed factor and the mutation bound ``K``. One
cell (:func:`solve_sizing_cell`) builds the machine and the trajectory of its values and solves
two exact allocations without force bounds:

* ``minmax_H_N``: the per-sample min-max peak force, the smallest rating that carries the
  trajectory with any mutation;
* ``constrained_H_N``: ``min H`` s.t. ``U_t <= K``, the smallest rating that carries it with
  the mutation under ``K`` (``constrained_status`` ``infeasible`` when no forces meet ``K``).

Against the actuator rating (applied after the solves, so a change of rating reuses every
cached cell) ``minmax_ok`` is ``minmax_H_N <= rating`` and ``constrained_ok`` is
``constrained_H_N <= rating``.

* Payload: the load's mass is set to the cell's value and its inertia scaled in proportion
  (``I * m / m0``, a denser load of the same shape); its centroid stays.
* Speed factor ``s``: the same poses in ``1/s`` of the time, ``t -> t / s``,
  ``q' -> s q'``, ``q'' -> s^2 q''``.
* Layout: the model's module, load and gravity on ``M x N`` modules; the integrated
  platform follows the layout (Table 2 for 1 x 2, the plate rule otherwise,
  :meth:`dynamics.MCPM.with_layout`).
"""

from __future__ import annotations

import itertools
import math
import os
from dataclasses import dataclass, field, replace

import numpy as np

from .cases import array_digest, case_key, settings_dict
from .cluster import CONNECT_TIMEOUT
from .engine import EngineReport, Task, run_cases

__all__ = ["SizingCell", "SizingStudy", "SizingStudyResult", "sizing_cells", "solve_sizing_cell",
           "run_sizing_study", "SIZING_COLUMNS", "scaled_trajectory", "scaled_model"]

SIZING_COLUMNS = ("layout", "payload_kg", "speed", "K_N", "minmax_H_N", "minmax_U_N",
                  "constrained_H_N", "constrained_U_N", "most_loaded", "constrained_status",
                  "rating_N", "minmax_ok", "constrained_ok", "status", "error")
"""Columns of the sizing table."""


@dataclass(frozen=True)
class SizingCell:
    """One cell of the grid: layout ``(M, N)``, payload mass [kg], speed factor, ``K`` [N]."""

    layout: tuple[int, int]
    payload_kg: float
    speed: float
    K: float

    @property
    def label(self) -> str:
        """``"2x3 m=1000 s=1 K=3"``."""
        return (f"{self.layout[0]}x{self.layout[1]} m={self.payload_kg:g} s={self.speed:g} "
                f"K={self.K:g}")


@dataclass(frozen=True)
class SizingStudy:
    """What a sizing study covers.

    Parameters
    ----------
    model : dynamics.MCPM
        Module, load and gravity (its layout is replaced by each cell's).
    trajectory : dynamics.Trajectory
        At speed factor 1.
    layouts : tuple of (int, int)
    payload_kg : tuple of float
        Load masses [kg] (``>= 0``).
    speed : tuple of float
        Speed factors (``> 0``).
    max_mutation : tuple of float
        Values of ``K`` [N] (``> 0``).
    rating : float [N]
        Actuator rating: the largest force a leg may carry (``> 0``).
    settings : allocator.Settings, optional
        Default: ``Settings(parallel_stages=False)``, one thread per cell.
    """

    model: object
    trajectory: object
    layouts: tuple = ((1, 2), (2, 2), (2, 3))
    payload_kg: tuple = (1000.0,)
    speed: tuple = (1.0,)
    max_mutation: tuple = (3.0,)
    rating: float = 3000.0
    settings: object = None

    def __post_init__(self):
        def values(name, seq, check, what):
            seq = tuple(float(v) for v in seq)
            if not seq:
                raise ValueError(f"{name}: give at least one value")
            for v in seq:
                if not (math.isfinite(v) and check(v)):
                    raise ValueError(f"{name}: every value must be {what}, got {v!r}")
            return tuple(dict.fromkeys(seq))

        lays = tuple(dict.fromkeys((int(r), int(c)) for r, c in self.layouts))
        if not lays or any(r < 1 or c < 1 for r, c in lays):
            raise ValueError("layouts: give layouts M x N with M, N >= 1")
        object.__setattr__(self, "layouts", lays)
        object.__setattr__(self, "payload_kg", values("payload_kg", self.payload_kg,
                                                      lambda v: v >= 0, "finite and >= 0"))
        object.__setattr__(self, "speed", values("speed", self.speed, lambda v: v > 0,
                                                 "finite and > 0"))
        object.__setattr__(self, "max_mutation", values("max_mutation", self.max_mutation,
                                                        lambda v: v > 0, "finite and > 0"))
        rating = float(self.rating)
        if not (math.isfinite(rating) and rating > 0):
            raise ValueError(f"rating: must be finite and > 0, got {self.rating!r}")
        object.__setattr__(self, "rating", rating)
        if self.settings is None:
            from allocator import Settings

            object.__setattr__(self, "settings", Settings(parallel_stages=False))


@dataclass(frozen=True)
class _Shared:
    model: object
    trajectory: object
    settings: object


@dataclass(frozen=True)
class SizingStudyResult:
    """Rows of a sizing study, one per cell in grid order (layout, payload, speed, K).

    Attributes
    ----------
    rows : tuple of dict
    columns : tuple of str
    engine : EngineReport
    study : SizingStudy
    """

    rows: tuple
    columns: tuple
    engine: EngineReport
    study: SizingStudy = field(repr=False)


def _reason(err) -> str:
    """The message of an :class:`~allocator.InfeasibleError` on one line, without a leading
    ``infeasible:``."""
    text = " ".join(str(err).split())
    return text[len("infeasible: "):] if text.startswith("infeasible: ") else text


def sizing_cells(study: SizingStudy) -> list[SizingCell]:
    """Every cell of the grid, layouts slowest, ``K`` fastest."""
    return [SizingCell(lay, m, s, K) for lay, m, s, K in itertools.product(
        study.layouts, study.payload_kg, study.speed, study.max_mutation)]


def scaled_trajectory(traj, speed: float):
    """The same poses ``speed`` times as fast: ``t / s``, ``s q'``, ``s^2 q''``."""
    from dynamics import Trajectory

    s = float(speed)
    return Trajectory(traj.t / s, traj.q, traj.qd * s, traj.qdd * s * s)


def scaled_model(model, layout: tuple[int, int], payload_kg: float):
    """``model`` on ``layout`` with the load's mass set and its inertia scaled with it."""
    m0 = model.load.mass
    inertia = model.load.inertia * (payload_kg / m0) if m0 > 0 else model.load.inertia
    load = replace(model.load, mass=float(payload_kg), inertia=inertia)
    return replace(model.with_layout(*layout), load=load)


def solve_sizing_cell(cell: SizingCell, shared: _Shared) -> dict:
    """Solve one cell (min-max and constrained at ``K``, no force bounds); returns its row
    without the rating columns."""
    from allocator import AllocationProblem, InfeasibleError, allocate, mutation
    from dynamics import inverse_dynamics

    model = scaled_model(shared.model, cell.layout, cell.payload_kg)
    dyn = inverse_dynamics(model, scaled_trajectory(shared.trajectory, cell.speed))
    problem = AllocationProblem(dyn.J, dyn.b)
    mm = allocate(problem, "minmax", settings=shared.settings)
    row = {"layout": f"{cell.layout[0]}x{cell.layout[1]}", "payload_kg": cell.payload_kg,
           "speed": cell.speed, "K_N": cell.K,
           "minmax_H_N": float(np.abs(mm.forces).max()),
           "minmax_U_N": float(mutation(mm.forces).max()),
           "constrained_H_N": None, "constrained_U_N": None, "most_loaded": None}
    try:
        res = allocate(problem, "constrained", max_mutation=cell.K, settings=shared.settings,
                       progress=False)
    except InfeasibleError as err:
        row["constrained_status"] = "infeasible: " + _reason(err)
        return row
    A = np.abs(res.forces)
    row.update({"constrained_H_N": float(A.max()),
                "constrained_U_N": float(mutation(res.forces).max()),
                "most_loaded": dyn.labels[int(np.argmax(A.max(axis=0)))],
                "constrained_status": res.status.value})
    return row


def _rated(row: dict, rating: float) -> dict:
    out = dict(row)
    out["rating_N"] = rating
    h1, h2 = out.get("minmax_H_N"), out.get("constrained_H_N")
    out["minmax_ok"] = None if h1 is None else bool(h1 <= rating)
    out["constrained_ok"] = (None if out.get("status") != "ok" else
                             bool(h2 is not None and h2 <= rating))
    return out


def run_sizing_study(study: SizingStudy, cache_dir: str | os.PathLike | None = None, *,
                     scheduler: str | None = None, client=None, n_workers: int | None = None,
                     limit: int | None = None, progress=None,
                     verbose: bool = False,
                     connect_timeout: float = CONNECT_TIMEOUT) -> SizingStudyResult:
    """Run a sizing study on Dask (:func:`studies.engine.run_cases`), one task per cell.

    Parameters as :func:`studies.faults.run_fault_study`. A cell whose machine cannot follow
    its trajectory (a leg out of stroke, a singular ``J_t``, a wrench that overflows) is a
    failed cell with its error; the others complete.
    """
    from dynamics import model_to_dict

    tr = study.trajectory
    common = {"study": "sizing", "model": model_to_dict(study.model),
              "trajectory": array_digest(tr.t, tr.q, tr.qd, tr.qdd),
              "settings": settings_dict(study.settings)}
    cells = sizing_cells(study)
    tasks = []
    for c in cells:
        inputs = {**common, "cell": {"layout": list(c.layout), "payload_kg": c.payload_kg,
                                     "speed": c.speed, "K": c.K}}
        tasks.append(Task(case_key(inputs), c.label, c, {"cell": inputs["cell"],
                                                         "study": "sizing"}))
    report = run_cases(tasks, solve_sizing_cell, _Shared(study.model, tr, study.settings),
                       cache_dir=cache_dir, scheduler=scheduler, client=client,
                       n_workers=n_workers, limit=limit, progress=progress, verbose=verbose,
                       connect_timeout=connect_timeout)
    rows = []
    for c, out in zip(cells, report.outcomes, strict=True):
        base = {"layout": f"{c.layout[0]}x{c.layout[1]}", "payload_kg": c.payload_kg,
                "speed": c.speed, "K_N": c.K}
        if out is None:
            row = {**base, "status": "pending", "error": None}
        elif out.ok:
            row = {**out.row, "status": "ok", "error": None}
        else:
            row = {**base, "status": "error", "error": out.error}
        row = _rated(row, study.rating)
        rows.append({col: row.get(col) for col in SIZING_COLUMNS})
    return SizingStudyResult(tuple(rows), SIZING_COLUMNS, report, study)
