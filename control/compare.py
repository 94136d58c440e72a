"""The closed-loop comparison: every allocation method under every actuator condition.

Conditions (:data:`CONDITIONS`), on one layout along one trajectory:

* ``ideal``: actuators without lag;
* ``lag``: the same first-order lag on every leg;
* ``spread``: the lag with a seeded per-leg spread;
* ``failure``: the spread, and one leg fails halfway; the time to return is measured against
  the ``spread`` run of the same method.

:func:`run_comparison` also sweeps the spread for a few methods (at what spread does the
allocation start to matter). Each run is one :func:`dynamics.closed_loop.closed_loop`.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field, replace

import numpy as np

from allocator import AllocationProblem, allocate
from dynamics import inverse_dynamics
from dynamics.closed_loop import Actuators, Controller, LegFailure, closed_loop
from dynamics.cosim import DivergenceError

from .policies import POLICIES, make_policy

__all__ = ["CONDITIONS", "Comparison", "ComparisonRow", "run_comparison", "failure_leg"]

CONDITIONS = ("ideal", "lag", "spread", "failure")
"""Actuator conditions of the comparison."""

_log = logging.getLogger(__name__)


@dataclass(frozen=True)
class ComparisonRow:
    """One run: a method under a condition (``summary``: :meth:`ClosedLoopResult.summary`)."""

    layout: str
    method: str
    condition: str
    spread: float
    summary: dict


@dataclass(frozen=True)
class Comparison:
    """The comparison of one layout.

    Attributes
    ----------
    layout : str
    rows : list of ComparisonRow
        Methods x conditions.
    sweep : list of ComparisonRow
        The spread sweep (condition ``spread`` at each spread).
    attitude : dict
        ``{method: (t (K,), attitude error (K,) [rad])}`` of the ``spread`` runs, for the
        figure.
    settings : dict
        Duration, actuator, controller and allocation settings.
    wall_time : float [s]
    """

    layout: str
    rows: list
    sweep: list
    attitude: dict
    settings: dict
    wall_time: float
    failure: dict = field(default_factory=dict)

    def row(self, method: str, condition: str) -> ComparisonRow:
        return next(r for r in self.rows if r.method == method and r.condition == condition)


def failure_leg(model, traj, t_fail: float) -> int:
    """The leg with the largest least-norm force at ``t_fail`` [s] (the sample nearest it):
    the failure that takes the most load away."""
    i = int(np.argmin(np.abs(traj.t - t_fail)))
    dyn = inverse_dynamics(model, type(traj)(traj.t[i:i + 1], traj.q[i:i + 1],
                                             traj.qd[i:i + 1], traj.qdd[i:i + 1]), check=False)
    return int(np.argmax(np.abs(dyn.least_norm()[0])))


def run_comparison(model, traj, layout: str, *, methods=POLICIES, conditions=CONDITIONS,
                   duration: float | None = None, actuators: Actuators | None = None,
                   controller: Controller | None = None, w: float = 500.0,
                   max_mutation: float = 100.0, lower=None, upper=None,
                   fail_leg: int | None = None, fail_time: float | None = None,
                   sweep_methods=("least_norm", "minmax", "penalty"),
                   sweep_spreads=(0.0, 0.01, 0.03, 0.1, 0.3), settings=None,
                   progress=None) -> Comparison:
    """Run every method under every condition, and the spread sweep.

    Parameters
    ----------
    model, traj
        The machine and the reference.
    layout : str
        Its name (recorded).
    methods : sequence of str
        :data:`control.policies.POLICIES`.
    conditions : sequence of str
        :data:`CONDITIONS`.
    duration : float [s], optional
        Simulated time from the first sample (default: the whole trajectory).
    actuators : Actuators, optional
        The lag and spread of the ``lag``/``spread`` conditions (default 5 ms, +-10 %).
    controller : Controller, optional
    w, max_mutation : float
        The penalty and the mutation bound of the allocation, per trajectory sample.
    lower, upper : float or (n,) [N], optional
        The allocation's force bounds (default none).
    fail_leg, fail_time : optional
        The failure (default: halfway through the run, the most loaded leg there).
    sweep_methods, sweep_spreads
        The spread sweep (empty: none).
    settings : dynamics.cosim.CosimSettings, optional
    progress : callable, optional
        ``progress(done, total)`` after every run.
    """
    t_start = time.perf_counter()
    actuators = actuators or Actuators()
    controller = controller or Controller()
    n = model.n_legs
    span = (traj.t[-1] - traj.t[0]) if duration is None else float(duration)
    t_fail = float(traj.t[0] + 0.5 * span) if fail_time is None else float(fail_time)
    leg = failure_leg(model, traj, t_fail) if fail_leg is None else int(fail_leg)
    plan = None
    if "plan" in methods:
        dyn = inverse_dynamics(model, traj)
        prob = AllocationProblem(dyn.J, dyn.b, lower=lower, upper=upper)
    lower = -np.inf if lower is None else lower
    upper = np.inf if upper is None else upper
    if "plan" in methods:
        res = allocate(prob, "penalty", w=w, horizon="trajectory", progress=False)
        plan = (traj.t, res.forces)
    dt = float(np.median(np.diff(traj.t)))

    def policy(method):
        return make_policy(method, n, w=w, max_mutation=max_mutation, lower=lower,
                           upper=upper, sample_period=dt, control_period=controller.period,
                           plan=plan)

    cond_act = {"ideal": replace(actuators, time_constant=0.0),
                "lag": replace(actuators, spread=0.0),
                "spread": actuators, "failure": actuators}
    jobs = [(m, c) for m in methods for c in conditions]
    sweep_jobs = [(m, s) for m in sweep_methods for s in sweep_spreads]
    total, done = len(jobs) + len(sweep_jobs), 0
    results, rows, attitude = {}, [], {}
    failure = LegFailure(leg, t_fail)
    order = sorted(jobs, key=lambda j: j[1] == "failure")  # intact runs first: the reference
    for method, cond in order:
        fl = failure if cond == "failure" else None
        r = _run(model, traj, policy(method), cond_act[cond], controller, fl, duration, settings)
        results[method, cond] = r
        ref = results.get((method, "spread")) if cond == "failure" else None
        rows.append(ComparisonRow(layout, method, cond, cond_act[cond].spread
                                  if cond != "ideal" else 0.0, r.summary(ref)))
        if cond == "spread":
            attitude[method] = (r.t, r.attitude_error)
        done += 1
        if progress is not None:
            progress(done, total)
    rows.sort(key=lambda r: (methods.index(r.method), conditions.index(r.condition)))
    sweep = []
    for method, s in sweep_jobs:
        if (method, "spread") in results and s == actuators.spread:
            r = results[method, "spread"]
        elif (method, "lag") in results and s == 0.0:
            r = results[method, "lag"]
        else:
            r = _run(model, traj, policy(method), replace(actuators, spread=s), controller,
                     None, duration, settings)
        sweep.append(ComparisonRow(layout, method, "spread", s, r.summary()))
        done += 1
        if progress is not None:
            progress(done, total)
    cfg = {"duration_s": float(span), "time_constant_s": actuators.time_constant,
           "spread": actuators.spread, "seed": actuators.seed,
           "bandwidth_hz": controller.bandwidth, "control_rate_hz": controller.rate,
           "integral": controller.integral, "w": w, "max_mutation_N": max_mutation,
           "lower_N": _jsonable(lower), "upper_N": _jsonable(upper)}
    fail = {"leg": leg, "label": model.leg_labels[leg], "time_s": t_fail,
            "detection_delay_s": failure.detection_delay}
    return Comparison(layout, rows, sweep, attitude, cfg, time.perf_counter() - t_start, fail)


def _run(model, traj, policy, actuators, controller, failure, duration, settings):
    """One closed-loop run; a diverged one is returned with ``stopped`` set."""
    try:
        return closed_loop(model, traj, policy, actuators=actuators, controller=controller,
                           failure=failure, duration=duration, settings=settings)
    except DivergenceError as err:
        _log.info("closed loop %s: %s", getattr(policy, "name", "?"), err)
        return err.result


def _jsonable(v):
    a = np.asarray(v, dtype=float)
    if a.ndim == 0:
        return float(a) if np.isfinite(a) else None
    return [float(x) for x in a]
