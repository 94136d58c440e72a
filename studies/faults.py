"""Fault study: every single-leg and every module failure of a layout on one trajectory.

A failed leg is passive: its force is exactly 0. Its column is removed from every ``J_t``, the
remaining legs are allocated, and the force vector is put back together with a 0 in the
failed leg's place. A module failure makes its six legs passive at once. The study also
solves the intact machine (case ``none``) as the reference.

For each case (one row, :func:`solve_fault_case`):

* ``H_N``, ``U_N``, ``most_loaded``, ``peak_sample``: the exact per-sample min-max allocation
  of the remaining legs without the force bounds, so ``H_N`` is the peak force the remaining
  legs need (the smallest symmetric rating that carries the trajectory); the most loaded leg
  is the one that carries it, at sample ``peak_sample`` (counted from 1);
* ``feasible``: whether forces within the bounds exist at every sample; if not,
  ``first_infeasible_sample`` (from 1) and ``least_violation_N``, the largest over the
  samples of the least uniform violation of the bounds, ``max_t min delta_t`` s.t.
  ``J_t tau = b_t``, ``lower - delta_t <= tau <= upper + delta_t``: widening every bound by it
  makes the case feasible, and no smaller widening does. For bounds whose half-width is the
  same for every live leg (``-3000 .. 3000``, say) this is ``max(0, H'_t - r)``, with ``H'_t``
  the min-max of the forces about the bounds' centre and ``r`` the half-width; otherwise one
  HiGHS LP (:func:`allocator.feasibility.least_bound_violation`);
* on request the penalty form (``penalty_*``) and the constrained form (``constrained_*``),
  solved within the bounds when the case is feasible; their status says ``infeasible`` when
  the bounds (or ``U_t <= K``) cannot be met;
* on request (``capacity=True``, finite bounds) the capacity margin
  (:func:`allocator.capacity.capacity_margin`, the model's moment scale as the characteristic
  length): ``margin_N``, the smallest over the trajectory (negative where the case is
  infeasible), at ``margin_sample``, and the leg whose rating limits it most,
  ``margin_binding``.
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass, field

import numpy as np

from .cases import array_digest, case_key, settings_dict
from .cluster import CONNECT_TIMEOUT
from .engine import EngineReport, Task, run_cases

__all__ = ["FaultCase", "FaultStudy", "FaultStudyResult", "fault_cases", "fault_forces",
           "solve_fault_case",
           "run_fault_study", "FAULT_METHODS", "FAULT_COLUMNS"]

_log = logging.getLogger(__name__)

FAULT_METHODS = ("minmax", "penalty", "constrained")
"""Methods of a fault study; ``minmax`` always runs."""
FAULT_COLUMNS = ("case", "kind", "failed", "live_legs", "feasible", "first_infeasible_sample",
                 "least_violation_N", "H_N", "U_N", "most_loaded", "peak_sample")
"""The columns of every row (the optional methods add ``<method>_H_N``, ``<method>_U_N``,
``<method>_most_loaded``, ``<method>_status``), followed by ``status`` and ``error``."""


@dataclass(frozen=True)
class FaultCase:
    """One failure.

    Attributes
    ----------
    kind : {"none", "leg", "module"}
    name : str
        ``"none"``, the leg's label (``"f12_3"``) or the module's (``"12"``).
    failed : tuple of int
        Indices (0-based, force order) of the passive legs.
    """

    kind: str
    name: str
    failed: tuple[int, ...] = ()

    @property
    def label(self) -> str:
        """``"none"``, ``"leg f12_3"`` or ``"module 12"``."""
        return "none" if self.kind == "none" else f"{self.kind} {self.name}"


@dataclass(frozen=True)
class FaultStudy:
    """What a fault study covers.

    Parameters
    ----------
    model : dynamics.MCPM
    trajectory : dynamics.Trajectory
    lower, upper : float or (n,) [N], optional
        Force bounds of every leg (``None``: none on that side).
    methods : tuple of str
        ``"minmax"`` (always solved) and, on request, ``"penalty"`` and ``"constrained"``.
    w : float
        Penalty weight of ``penalty``.
    horizon : {"trajectory", "step"}
        Horizon of ``penalty``.
    max_mutation : float, optional [N]
        ``K`` of ``constrained`` (required with it).
    kinds : tuple of str
        Which failures: ``"leg"``, ``"module"`` (both by default); the intact case ``none``
        is always solved.
    capacity : bool
        Also the capacity margin of every case (needs finite bounds).
    settings : allocator.Settings, optional
        Default: ``Settings(parallel_stages=False)``, one thread per case.
    """

    model: object
    trajectory: object
    lower: object = None
    upper: object = None
    methods: tuple[str, ...] = ("minmax",)
    w: float = 500.0
    horizon: str = "trajectory"
    max_mutation: float | None = None
    kinds: tuple[str, ...] = ("leg", "module")
    capacity: bool = False
    settings: object = None

    def __post_init__(self):
        methods = tuple(dict.fromkeys(("minmax", *self.methods)))
        for m in methods:
            if m not in FAULT_METHODS:
                raise ValueError(f"methods: unknown {m!r}; one of {', '.join(FAULT_METHODS)}")
        if "constrained" in methods and self.max_mutation is None:
            raise ValueError("max_mutation: the constrained form needs K > 0")
        if self.max_mutation is not None and not float(self.max_mutation) > 0:
            raise ValueError(f"max_mutation: must be > 0, got {self.max_mutation!r}")
        if self.horizon not in ("trajectory", "step"):
            raise ValueError(f"horizon: must be 'trajectory' or 'step', got {self.horizon!r}")
        for k in self.kinds:
            if k not in ("leg", "module"):
                raise ValueError(f"kinds: unknown {k!r}; 'leg' or 'module'")
        object.__setattr__(self, "methods", methods)
        if self.settings is None:
            from allocator import Settings

            object.__setattr__(self, "settings", Settings(parallel_stages=False))


@dataclass(frozen=True)
class _Shared:
    """What every case of one study shares (sent to each worker once)."""

    J: np.ndarray
    b: np.ndarray
    labels: tuple[str, ...]
    lower: np.ndarray | None
    upper: np.ndarray | None
    methods: tuple[str, ...]
    w: float
    horizon: str
    max_mutation: float | None
    settings: object
    moment_length: float | None = None  # the capacity's characteristic length (None: off)


@dataclass(frozen=True)
class FaultStudyResult:
    """Rows of a fault study.

    Attributes
    ----------
    rows : tuple of dict
        One per case, in case order (``none``, legs, modules); a failed case has ``status``
        ``"error"`` and its ``error``; a case not run (``limit``) has ``status`` ``"pending"``.
    columns : tuple of str
    worst_leg, worst_module : dict or None
        The row of the single-leg (module) failure with the largest ``H_N``.
    engine : EngineReport
    study : FaultStudy
    """

    rows: tuple
    columns: tuple
    worst_leg: dict | None
    worst_module: dict | None
    engine: EngineReport
    study: FaultStudy = field(repr=False)


def _reason(err) -> str:
    """The message of an :class:`~allocator.InfeasibleError` on one line, without a leading
    ``infeasible:``."""
    text = " ".join(str(err).split())
    return text[len("infeasible: "):] if text.startswith("infeasible: ") else text


# ----------------------------------------------------------------------------- cases
def fault_cases(model, kinds=("leg", "module")) -> list[FaultCase]:
    """The intact case, then every single-leg failure (force order), then every module
    failure (row-major); a layout of one module has no module failure."""
    cases = [FaultCase("none", "none")]
    if "leg" in kinds:
        cases += [FaultCase("leg", lab, (k,)) for k, lab in enumerate(model.leg_labels)]
    if "module" in kinds and model.n_modules > 1:
        cases += [FaultCase("module", lab, tuple(range(6 * m, 6 * m + 6)))
                  for m, lab in enumerate(model.module_labels)]
    return cases


def _leg_bound(value, n: int, name: str) -> np.ndarray | None:
    if value is None:
        return None
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        arr = np.full(n, float(arr))
    if arr.shape != (n,) or np.isnan(arr).any():
        raise ValueError(f"{name}: expected a number or {n} numbers (one per leg)")
    return arr


CAPACITY_COLUMNS = ("margin_N", "margin_sample", "margin_binding")
"""The capacity columns of a study with ``capacity=True``."""


def _method_columns(methods) -> list[str]:
    cols = []
    for m in methods:
        if m != "minmax":
            cols += [f"{m}_H_N", f"{m}_U_N", f"{m}_most_loaded", f"{m}_status"]
    return cols


# ----------------------------------------------------------------------------- one case
def _peak(F: np.ndarray, labels) -> tuple[float, float, str, int]:
    """``(H, U, most loaded leg, sample from 1)`` of full force histories ``(T, n)``."""
    from allocator import mutation

    A = np.abs(F)
    t, k = np.unravel_index(int(np.argmax(A)), A.shape)
    return float(A[t, k]), float(mutation(F).max()), labels[k], int(t) + 1


def _least_violation(sh: _Shared, live: np.ndarray, J, minmax) -> np.ndarray:
    """Per sample, the least uniform violation of the bounds of the live legs [N]."""
    from allocator import AllocationProblem, allocate
    from allocator.feasibility import least_bound_violation

    lo = None if sh.lower is None else sh.lower[live]
    up = None if sh.upper is None else sh.upper[live]
    if lo is None and up is None:
        return np.zeros(J.shape[0])
    if lo is not None and up is not None and np.isfinite(lo).all() and np.isfinite(up).all():
        r = 0.5 * (up - lo)
        if np.ptp(r) <= 1e-12 * max(float(np.abs(r).max()), 1.0):
            c = 0.5 * (up + lo)
            if np.any(c != 0):  # the min-max of the forces about the bounds' centre
                shifted = AllocationProblem(J, sh.b - np.einsum("tik,k->ti", J, c))
                h = np.abs(allocate(shifted, "minmax", settings=sh.settings).forces).max(axis=1)
            else:
                h = np.abs(minmax.forces).max(axis=1)
            return np.maximum(h - float(r[0]), 0.0)
    return least_bound_violation(AllocationProblem(J, sh.b, lower=lo, upper=up))


def _solve_method(sh: _Shared, method: str, J, live, labels) -> dict:
    """One optional method within the bounds: its H, U, most loaded leg and status."""
    from allocator import AllocationProblem, InfeasibleError, allocate

    lo = None if sh.lower is None else sh.lower[live]
    up = None if sh.upper is None else sh.upper[live]
    problem = AllocationProblem(J, sh.b, lower=lo, upper=up)
    kw = ({"w": sh.w, "horizon": sh.horizon} if method == "penalty"
          else {"max_mutation": sh.max_mutation})
    out = {f"{method}_H_N": None, f"{method}_U_N": None, f"{method}_most_loaded": None}
    try:
        res = allocate(problem, method, settings=sh.settings, progress=False, **kw)
    except InfeasibleError as err:
        out[f"{method}_status"] = "infeasible: " + _reason(err)
        return out
    F = np.zeros((J.shape[0], len(labels)))
    F[:, live] = res.forces
    H, U, leg, _ = _peak(F, labels)
    out.update({f"{method}_H_N": H, f"{method}_U_N": U, f"{method}_most_loaded": leg,
                f"{method}_status": res.status.value})
    return out


def fault_forces(J, b, failed, settings=None):
    """The min-max forces of the legs that remain when ``failed`` are passive, without bounds.

    Parameters
    ----------
    J : (T, 6, n)
    b : (T, 6) [N, N·m]
    failed : sequence of int
        Indices (0-based) of the passive legs.
    settings : allocator.Settings, optional

    Returns
    -------
    forces : (T, n) [N]
        Every leg's force; exactly 0 in the columns of ``failed``.
    allocation : allocator.Allocation
        The min-max allocation of the remaining legs (``J`` without the failed columns).
    """
    from allocator import AllocationProblem, allocate

    n = J.shape[2]
    live = np.setdiff1d(np.arange(n), np.asarray(failed, dtype=int))
    res = allocate(AllocationProblem(np.ascontiguousarray(J[:, :, live]), b), "minmax",
                   settings=settings)
    F = np.zeros((J.shape[0], n))
    F[:, live] = res.forces
    return F, res


def solve_fault_case(case: FaultCase, shared: _Shared) -> dict:
    """Solve one failure exactly; returns its row (JSON data, see the module docstring).

    Raises whatever the allocator raises for a case it cannot solve (for example
    :class:`allocator.InvalidProblemError` when fewer than 6 legs remain); the engine reports
    it as a failed case.
    """
    n = len(shared.labels)
    live = np.setdiff1d(np.arange(n), np.asarray(case.failed, dtype=int))
    J = np.ascontiguousarray(shared.J[:, :, live])
    F, minmax = fault_forces(shared.J, shared.b, case.failed, shared.settings)
    H, U, leg, t_peak = _peak(F, shared.labels)
    viol = _least_violation(shared, live, J, minmax)
    tol = 1e-7 * max(float(np.abs(minmax.forces).max()), 1.0)
    bad = np.flatnonzero(viol > tol)
    feasible = bad.size == 0
    row = {"case": case.label, "kind": case.kind, "failed": case.name,
           "live_legs": int(live.size), "feasible": bool(feasible),
           "first_infeasible_sample": None if feasible else int(bad[0]) + 1,
           "least_violation_N": 0.0 if feasible else float(viol.max()),
           "H_N": H, "U_N": U, "most_loaded": leg, "peak_sample": t_peak}
    if shared.moment_length is not None:
        from allocator.capacity import capacity_margin

        cap = capacity_margin(shared.J, shared.b, shared.lower, shared.upper,
                              moment_length=shared.moment_length, passive=case.failed)
        w = cap.worst
        row.update({"margin_N": float(cap.margin[w]), "margin_sample": w + 1,
                    "margin_binding": (shared.labels[int(np.argmax(cap.sensitivity[w]))]
                                       if cap.binding[w].any() else None)})
    for m in shared.methods:
        if m == "minmax":
            continue
        if feasible:
            row.update(_solve_method(shared, m, J, live, shared.labels))
        else:
            row.update({f"{m}_H_N": None, f"{m}_U_N": None, f"{m}_most_loaded": None,
                        f"{m}_status": "infeasible: force bounds"})
    return row


# ----------------------------------------------------------------------------- the study
def _inputs(study: FaultStudy, dyn, lower, upper) -> dict:
    """What changes the answer of every case of the study (the cases add their legs)."""
    from dynamics import model_to_dict

    tr = study.trajectory
    return {"study": "faults", "model": model_to_dict(study.model),
            "trajectory": array_digest(tr.t, tr.q, tr.qd, tr.qdd),
            "dynamics": array_digest(dyn.J, dyn.b),
            "lower": lower, "upper": upper, "methods": list(study.methods),
            "w": float(study.w) if "penalty" in study.methods else None,
            "horizon": study.horizon if "penalty" in study.methods else None,
            "max_mutation": None if "constrained" not in study.methods
            else float(study.max_mutation),
            "settings": settings_dict(study.settings),
            **({"capacity": {"moment_length": float(study.model.moment_scale)}}
               if study.capacity else {})}


def _worst(rows, kind: str) -> dict | None:
    done = [r for r in rows if r.get("kind") == kind and r.get("status") == "ok"]
    return max(done, key=lambda r: r["H_N"]) if done else None


def run_fault_study(study: FaultStudy, cache_dir: str | os.PathLike | None = None, *,
                    scheduler: str | None = None, client=None, n_workers: int | None = None,
                    limit: int | None = None, progress=None,
                    verbose: bool = False,
                    connect_timeout: float = CONNECT_TIMEOUT) -> FaultStudyResult:
    """Run a fault study on Dask (:func:`studies.engine.run_cases`).

    Parameters
    ----------
    study : FaultStudy
    cache_dir : path, optional
        The case cache (a rerun computes only the cases missing from it).
    scheduler, client, n_workers, limit, progress, verbose, connect_timeout
        As :func:`studies.engine.run_cases`.

    Returns
    -------
    FaultStudyResult

    Raises
    ------
    dynamics.DynamicsError
        The trajectory is out of reach of the intact machine (checked before any case runs).
    """
    from dynamics import inverse_dynamics

    dyn = inverse_dynamics(study.model, study.trajectory)
    n = study.model.n_legs
    lower = _leg_bound(study.lower, n, "lower")
    upper = _leg_bound(study.upper, n, "upper")
    if lower is not None and upper is not None and (lower > upper).any():
        raise ValueError("lower: a lower bound exceeds its upper bound")
    if study.capacity and not (lower is not None and upper is not None
                               and np.isfinite(lower).all() and np.isfinite(upper).all()):
        raise ValueError("capacity: the capacity margin needs finite lower and upper bounds")
    shared = _Shared(dyn.J, dyn.b, tuple(dyn.labels), lower, upper, study.methods,
                     float(study.w), study.horizon,
                     None if study.max_mutation is None else float(study.max_mutation),
                     study.settings,
                     float(study.model.moment_scale) if study.capacity else None)
    common = _inputs(study, dyn, lower, upper)
    cases = fault_cases(study.model, study.kinds)
    tasks = []
    for c in cases:
        inputs = {**common, "case": {"kind": c.kind, "name": c.name, "failed": list(c.failed)}}
        tasks.append(Task(case_key(inputs), c.label, c,
                          {"case": inputs["case"], "study": "faults"}))
    report = run_cases(tasks, solve_fault_case, shared, cache_dir=cache_dir,
                       scheduler=scheduler, client=client, n_workers=n_workers, limit=limit,
                       progress=progress, verbose=verbose, connect_timeout=connect_timeout)
    columns = (*FAULT_COLUMNS, *(CAPACITY_COLUMNS if study.capacity else ()),
               *_method_columns(study.methods), "status", "error")
    rows = []
    for c, out in zip(cases, report.outcomes, strict=True):
        base = {"case": c.label, "kind": c.kind, "failed": c.name,
                "live_legs": n - len(c.failed)}
        if out is None:
            row = {**base, "status": "pending", "error": None}
        elif out.ok:
            row = {**out.row, "status": "ok", "error": None}
        else:
            row = {**base, "status": "error", "error": out.error}
        rows.append({col: row.get(col) for col in columns})
    return FaultStudyResult(tuple(rows), columns, _worst(rows, "leg"), _worst(rows, "module"),
                            report, study)
