"""The per-layout runs of the paper benchmark: every method at every ``w``, PSO's gap to the
exact per-sample optimum, and the exact mutation-constrained front ``H*(K)``."""

from __future__ import annotations

import time

import numpy as np

from ..common import Reporter, load_problem, timed
from .config import METHOD_LABELS, BenchmarkConfig
from .stages import (
    EXACT_STEP_WORK,
    LEAST_NORM_MINMAX_WORK,
    exact_trajectory_work,
    front_point_work,
    front_search_work,
    pso_work,
)

__all__ = ["exact_step_given_previous", "trajectory_allocation", "run_layout"]

_TRAJECTORY_GAP_TOL = 1e-7
"""Gap every trajectory answer of the paper runs is certified to (the library default)."""
_HIGHS_MAX_SIZE = 12 * 628
"""HiGHS is tried after the banded IPM only up to this many ``T n`` (1 x 2 at 628 samples);
beyond, it takes minutes."""


def exact_step_given_previous(problem, forces: np.ndarray, w: float) -> np.ndarray:
    """Exact per-sample optimum ``V_t*`` given the forces ``forces[t-1]`` of the sample before.

    For ``t = 0`` it is ``min H_1``. Comparing ``V_t(forces)`` with it isolates each sample's
    optimisation error (both sides see the same predecessor).

    Parameters
    ----------
    problem : allocator.AllocationProblem
    forces : (T, n) [N]
        The allocation whose predecessors are used.
    w : float
        Penalty weight.

    Returns
    -------
    (T,) ndarray [N]
    """
    from allocator import StepAllocator

    T, _, n = problem.J.shape
    alloc = StepAllocator(n, w, force_scale=problem.force_scale)
    out = np.empty(T)
    for t in range(T):
        alloc.set_previous(None if t == 0 else forces[t - 1])
        out[t] = alloc.step(problem.J[t], problem.b[t]).V
    return out


def trajectory_allocation(problem, notes: list, deadline: float | None = None, **kw):
    """Trajectory-horizon ``allocate``: banded IPM, then HiGHS (up to 1 x 2's size) if it fails.

    Every answer is certified at a gap of 1e-7. Returns ``(allocation, wall seconds)``;
    appends what happened to ``notes``; raises the last error if every solver fails (or
    ``deadline``, a ``time.perf_counter`` value, has passed), and ``InfeasibleError`` at once.
    """
    from allocator import NotOptimalError, Settings, SolverError, allocate

    settings = Settings(gap_tol=_TRAJECTORY_GAP_TOL)
    chain = ["ipm"]
    if problem.J.shape[0] * problem.J.shape[2] <= _HIGHS_MAX_SIZE:
        chain.append("highs")
    last = None
    for solver in chain:
        if last is not None and deadline is not None and time.perf_counter() > deadline:
            break
        try:
            out = timed(allocate, problem, solver=solver, settings=settings, progress=False,
                        **kw)
            if last is not None:
                notes.append(f"{solver} used")
            return out
        except (NotOptimalError, SolverError) as err:
            last = err
            notes.append(f"{solver} failed ({str(err)[:110]})")
    raise last


def _failed_row(layout, method, w, note) -> dict:
    nan = float("nan")
    return {"layout": layout, "method": method, "label": METHOD_LABELS[method],
            "horizon": "trajectory", "optimizer": "exact", "solver": "none", "w": float(w),
            "K": None, "H": nan, "U": nan, "V": nan, "time_s": nan, "gap": None,
            "status": "failed", "note": note}


def _row(layout, method, a, wall, w=None, K=None, note="") -> dict:
    w = a.w if w is None else w
    return {
        "layout": layout, "method": method, "label": METHOD_LABELS[method],
        "horizon": a.horizon, "optimizer": "pso" if a.solver == "pso" else "exact",
        "solver": a.solver, "w": float(w), "K": None if K is None else float(K),
        "H": a.H, "U": a.U, "V": float(a.V_t(w).max()), "time_s": wall,
        "gap": a.gap, "status": a.status.value, "note": note,
    }


def _curve(a) -> dict:
    return {"H_t": a.H_t.tolist(), "U_t": a.U_t.tolist()}


def _coarse_to_fine(n: int) -> list[int]:
    """Indices 0..n-1, ends first, then midpoints of ever finer halvings."""
    if n <= 2:
        return list(range(n))
    order, seen = [0, n - 1], {0, n - 1}
    step = n - 1
    while len(order) < n:
        step = max(step // 2, 1)
        for i in range(0, n, step):
            if i not in seen:
                seen.add(i)
                order.append(i)
    return order


def _pso_gap(layout, w, ps, st, tr, prob, pso_time) -> dict:
    Vstar = exact_step_given_previous(prob, ps.forces, w)
    rel = (ps.V_t(w) - Vstar) / np.maximum(Vstar, 1.0)
    Vtr = float("nan") if tr is None else tr.V
    return {
        "layout": layout, "w": w, "mean_rel_gap": float(rel.mean()),
        "median_rel_gap": float(np.median(rel)), "max_rel_gap": float(rel.max()),
        "min_rel_gap": float(rel.min()), "V_pso": ps.V, "V_exact_step": st.V,
        "V_exact_traj": Vtr, "traj_V_gap_vs_step": (ps.V - st.V) / st.V,
        "traj_V_gap_vs_traj": (ps.V - Vtr) / Vtr, "pso_time_s": pso_time,
    }


def _front(layout, prob, cfg: BenchmarkConfig, K0: float, K_minmax: float, rep, deadline,
           notes: list) -> tuple[list, float, float | None]:
    """The exact front over ``K`` from the smallest feasible ``K`` found below ``K0`` to
    min-max's ``U``; returns ``(rows sorted by K, smallest feasible K, infeasible K)``."""
    from allocator import InfeasibleError, NotOptimalError, SolverError

    rep(f"{layout}: front: smallest feasible K below {K0:.4g} N", front_search_work(layout))
    feasible, infeasible = K0, None
    for k in range(1, 4):
        K = K0 * (1.0 - 0.03 * k)
        try:
            trajectory_allocation(prob, [], deadline, method="constrained", max_mutation=K)
            feasible = K
        except InfeasibleError:
            infeasible = K
            break
        except (NotOptimalError, SolverError) as err:
            notes.append(f"{layout} front K={K:.6g}: {str(err)[:100]}")
            break
    Ks = np.geomspace(feasible, max(K_minmax, feasible * 1.01), cfg.front_points)
    front = []
    t_front = time.perf_counter()
    reported = 0
    for i in _coarse_to_fine(len(Ks)):
        if time.perf_counter() - t_front > cfg.front_budget_s or time.perf_counter() > deadline:
            notes.append(f"{layout} front: stopped after {len(front)} of {len(Ks)} points "
                         f"(front budget {cfg.front_budget_s:g} s)")
            break
        K = float(Ks[i])
        reported += 1
        rep(f"{layout}: front point {reported}/{len(Ks)}: K = {K:.4g} N",
            front_point_work(layout))
        tn = []
        try:
            c, wall = trajectory_allocation(prob, tn, deadline, method="constrained",
                                            max_mutation=K)
        except (InfeasibleError, NotOptimalError, SolverError) as err:
            notes.append(f"{layout} front K={K:.6g}: {type(err).__name__}: {str(err)[:100]}")
            continue
        notes += [f"{layout} front K={K:.6g}: {s}" for s in tn]
        front.append(_row(layout, "front", c, wall, w=0.0, K=K, note="; ".join(tn)))
    rep.skip(len(Ks) - reported, (len(Ks) - reported) * front_point_work(layout))
    front.sort(key=lambda r: r["K"])
    return front, feasible, infeasible


def run_layout(layout: str, cfg: BenchmarkConfig, seed: int, rep: Reporter,
               deadline: float) -> dict:
    """Every method of the paper benchmark on ``layout`` (628 samples).

    Returns
    -------
    dict
        ``layout``, ``T``, ``n``, ``t`` (sample times), ``rows`` (one per method and ``w``),
        ``front`` (rows of the constrained front), ``front_K_feasible``,
        ``front_K_infeasible``, ``pso_gaps``, ``curves`` (``H_t`` and ``U_t`` per method key)
        and ``notes``.
    """
    from allocator import NotOptimalError, SolverError, allocate
    from allocator.pso import PSOOptions

    prob = load_problem(layout)
    rows, curves, notes, pso_gaps = [], {}, [], []
    rep(f"{layout}: least norm, min-max", LEAST_NORM_MINMAX_WORK)
    a, wall = timed(allocate, prob, "least_norm")
    rows.append(_row(layout, "least_norm", a, wall))
    curves["least_norm"] = _curve(a)
    mm, wall = timed(allocate, prob, "minmax")
    rows.append(_row(layout, "minmax", mm, wall))
    curves["minmax"] = _curve(mm)
    opts = PSOOptions(**cfg.pso_options)
    for w in cfg.w_values:
        rep(f"{layout}: w = {w:g}: exact step", EXACT_STEP_WORK)
        st, wall = timed(allocate, prob, "penalty", w=w, horizon="step")
        rows.append(_row(layout, "exact_step", st, wall))
        curves[f"exact_step/{w:g}"] = _curve(st)
        rep(f"{layout}: w = {w:g}: PSO step ({opts.swarm_size} particles, "
            f"<= {opts.max_iterations} iterations)", pso_work(cfg))
        ps, pso_time = timed(allocate, prob, "penalty", w=w, horizon="step", optimizer="pso",
                             seed=seed, pso_options=opts, progress=False)
        rows.append(_row(layout, "pso_step", ps, pso_time))
        curves[f"pso_step/{w:g}"] = _curve(ps)
        rep(f"{layout}: w = {w:g}: exact trajectory", exact_trajectory_work(layout))
        tn = []
        try:
            tr, wall = trajectory_allocation(prob, tn, deadline, method="penalty", w=w,
                                             horizon="trajectory")
            rows.append(_row(layout, "exact_traj", tr, wall, note="; ".join(tn)))
            curves[f"exact_traj/{w:g}"] = _curve(tr)
        except (NotOptimalError, SolverError) as err:
            tn.append(f"every trajectory solver failed: {str(err)[:100]}")
            rows.append(_failed_row(layout, "exact_traj", w, "; ".join(tn)))
            nan = np.full(prob.J.shape[0], np.nan)
            curves[f"exact_traj/{w:g}"] = {"H_t": nan.tolist(), "U_t": nan.tolist()}
            tr = None
        notes += [f"{layout} w={w:g}: {s}" for s in tn]
        pso_gaps.append(_pso_gap(layout, w, ps, st, tr, prob, pso_time))
    # every allocation above satisfies U_t <= its own U: the smallest is a feasible K
    K0 = float(np.nanmin([r["U"] for r in rows]))
    front, feasible, infeasible = _front(layout, prob, cfg, K0, mm.U, rep, deadline, notes)
    return {"layout": layout, "T": int(prob.J.shape[0]), "n": int(prob.J.shape[2]),
            "t": np.asarray(prob.t).tolist(), "rows": rows, "front": front,
            "front_K_feasible": feasible, "front_K_infeasible": infeasible,
            "pso_gaps": pso_gaps, "curves": curves, "notes": notes}
