r"""The paper benchmark (Jiang et al. 2023, Section 5.2, Figs. 8-13), reproduced and extended.

On the built-in paper models (layouts 1 x 2 and 2 x 2, trajectory Eq. (27), 628 samples) and
``w`` in {0, 30, 50, 100, 200, 300, 500, 800} it runs

* least norm (Moore-Penrose, the paper's "M-P") and min-max (``min H_t`` per sample);
* the penalty form ``V_t = H_t + w U_t``: by PSO (horizon step, as the paper), exactly with
  horizon step (one LP per sample) and exactly with horizon trajectory (``min max_t V_t``);
* the exact mutation-constrained front ``H*(K) = min H s.t. U_t <= K``;

and writes figures, Markdown tables, a CSV, ``summary.json`` and ``findings.md`` (generated
from ``summary.json``) to ``benchmarks/results/``. ``performance.md`` holds solver ratios
measured in the same run and ``growth.md`` the scaling study (T up to 100,000, layouts up to
6 x 6; each case in a fresh spawned process, peak memory as the ``ru_maxrss`` delta over the
process's post-import baseline).

Only the public API is used (``dynamics``, ``allocator``, ``allocator.formulations.staged``,
``allocator.backends``).

Entry points: :func:`run_paper_benchmark` and ``mcpm bench paper [--quick] [--skip-growth]``.
"""

from __future__ import annotations

import csv
import json
import math
import multiprocessing as mp
import os
import platform
import resource
import sys
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

__all__ = [
    "W_VALUES",
    "LAYOUTS",
    "PSO_OPTIONS",
    "QUICK_PSO_OPTIONS",
    "BenchmarkConfig",
    "run_paper_benchmark",
    "exact_step_given_previous",
    "load_problem",
    "write_findings",
]

W_VALUES = (0.0, 30.0, 50.0, 100.0, 200.0, 300.0, 500.0, 800.0)
LAYOUTS = ("1x2", "2x2")
RESULTS_DIR = Path(__file__).resolve().parent / "results"

# PSO budget: ~5 ms per sample on 2x2, so 2 layouts x 8 w x 628 samples take ~1 min.
PSO_OPTIONS = dict(swarm_size=20, max_iterations=100, stall_iterations=20)
QUICK_PSO_OPTIONS = dict(swarm_size=10, max_iterations=30, stall_iterations=10)

METHOD_LABELS = {
    "least_norm": "least norm (M-P)",
    "minmax": "min-max",
    "pso_step": "penalty, PSO, step",
    "exact_step": "penalty, exact, step",
    "exact_traj": "penalty, exact, trajectory",
    "front": "constrained front (exact)",
}


GROWTH_GAP_TOL = 1e-7
"""Certified gap required of the trajectory rows of the growth study: the library default."""


@dataclass(frozen=True)
class BenchmarkConfig:
    """What a run covers; :meth:`full` is ``mcpm bench paper``, :meth:`quick` the smoke test."""

    layouts: tuple = LAYOUTS
    w_values: tuple = W_VALUES
    pso_options: dict = field(default_factory=lambda: dict(PSO_OPTIONS))
    front_points: int = 25
    front_budget_s: float = 90.0  # per layout; points are taken coarse-to-fine
    linprog_cases: tuple = (("2x2", 100), ("2x2", 200), ("1x2", 628))
    linprog_timeout_s: float = 60.0
    step_backend_layout: str = "2x2"
    growth_T_layout: str = "2x2"
    growth_T: tuple = (628, 10_000, 100_000)
    growth_layouts: tuple = ("1x2", "2x2", "3x3", "4x4", "6x6")
    growth_budget_s: float = 260.0
    growth_case_timeout_s: float = 150.0
    perf_w: float = 500.0
    target_layout: str = "2x2"
    target_repeats: int = 7

    @classmethod
    def full(cls) -> BenchmarkConfig:
        return cls()

    @classmethod
    def quick(cls) -> BenchmarkConfig:
        return cls(layouts=("1x2",), w_values=(0.0, 500.0),
                   pso_options=dict(QUICK_PSO_OPTIONS), front_points=5, front_budget_s=15.0,
                   linprog_cases=(("1x2", 50),), linprog_timeout_s=20.0,
                   step_backend_layout="1x2", growth_T_layout="1x2", growth_T=(628, 2000),
                   growth_layouts=("1x2",), target_layout="1x2", target_repeats=2,
                   growth_budget_s=20.0, growth_case_timeout_s=15.0)


# ----------------------------------------------------------------------------- progress
class _Reporter:
    def __init__(self, progress):
        self.t0 = time.perf_counter()
        if callable(progress):
            self.func = progress
        elif progress:
            self.func = lambda msg: print(f"[{time.perf_counter() - self.t0:7.1f} s] {msg}",
                                          file=sys.stderr, flush=True)
        else:
            self.func = None

    def __call__(self, msg: str) -> None:
        if self.func is not None:
            self.func(msg)

    def elapsed(self) -> float:
        return time.perf_counter() - self.t0


# ----------------------------------------------------------------------------- helpers
def load_problem(layout: str, T: int | None = None, prefix: int | None = None):
    """The paper's problem for ``layout`` (trajectory resampled to ``T`` / cut to ``prefix``)."""
    from allocator import AllocationProblem
    from dynamics import inverse_dynamics, paper_model, paper_trajectory

    traj = paper_trajectory()
    if T is not None and T != len(traj):
        traj = traj.resample(T)
    dyn = inverse_dynamics(paper_model(layout), traj)
    J, b, t = dyn.J, dyn.b, dyn.t
    if prefix is not None:
        J, b, t = J[:prefix], b[:prefix], t[:prefix]
    return AllocationProblem(J, b, t=t)


def exact_step_given_previous(problem, forces: np.ndarray, w: float) -> np.ndarray:
    """Exact per-sample optimum ``V_t*`` given the previous forces ``forces[t-1]`` [N].

    For ``t = 0`` it is ``min H_1``. Comparing ``V_t(forces)`` with it isolates each sample's
    optimisation error (both sides see the same predecessor).
    """
    from allocator import StepAllocator

    T, _, n = problem.J.shape
    alloc = StepAllocator(n, w, force_scale=problem.force_scale)
    out = np.empty(T)
    for t in range(T):
        alloc.set_previous(None if t == 0 else forces[t - 1])
        out[t] = alloc.step(problem.J[t], problem.b[t]).V
    return out


def _timed(func, *args, **kwargs):
    t0 = time.perf_counter()
    out = func(*args, **kwargs)
    return out, time.perf_counter() - t0


def _trajectory(problem, notes: list, deadline: float | None = None, **kw):
    """Trajectory-horizon allocation: banded IPM, then HiGHS (1x2 only) if it fails.

    Every answer is certified at the library's gap tolerance (1e-7); raises the last error if
    every solver fails (or time is up); ``InfeasibleError`` at once.
    """
    from allocator import NotOptimalError, SolverError, allocate

    last = None
    chain = [("ipm", 1e-7)]
    if problem.J.shape[0] * problem.J.shape[2] <= 12 * 628:  # HiGHS takes minutes beyond 1x2
        chain.append(("highs", 1e-7))
    for solver, tol in chain:
        if last is not None and deadline is not None and time.perf_counter() > deadline:
            break
        try:
            out = _timed(allocate, problem, solver=solver, gap_tol=tol, progress=False, **kw)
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
    return {
        "layout": layout, "method": method, "label": METHOD_LABELS[method],
        "horizon": a.horizon, "optimizer": "pso" if a.solver == "pso" else "exact",
        "solver": a.solver, "w": float(a.w if w is None else w),
        "K": None if K is None else float(K), "H": a.H, "U": a.U,
        "V": float(a.V_t(a.w if w is None else w).max()), "time_s": wall,
        "gap": a.gap, "status": a.status.value, "note": note,
    }


def _curve(a, w=None) -> dict:
    return {"H_t": a.H_t.tolist(), "U_t": a.U_t.tolist()}


# ----------------------------------------------------------------------------- child runs
def _child_main(conn, name, args):
    try:
        conn.send(("ok", globals()[name](*args)))
    except Exception as err:  # noqa: BLE001 - reported to the parent
        conn.send(("error", f"{type(err).__name__}: {err}"))
    finally:
        conn.close()


def _in_child(name: str, args: tuple, timeout: float):
    """Run ``name(*args)`` of this module in a spawned process; ``("timeout", None)`` if slow."""
    ctx = mp.get_context("spawn")
    rx, tx = ctx.Pipe(duplex=False)
    proc = ctx.Process(target=_child_main, args=(tx, name, args), daemon=True)
    proc.start()
    tx.close()
    try:
        out = rx.recv() if rx.poll(timeout) else ("timeout", None)
    except EOFError:
        out = ("error", f"child exited with code {proc.exitcode}")
    proc.join(2.0)
    if proc.is_alive():
        proc.kill()
        proc.join()
    return out


def _maxrss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # Linux: KiB


def _growth_case(layout: str, T: int, horizon: str, w: float) -> dict:
    """One growth case (run in a fresh process): build, allocate, time and peak memory."""
    from allocator import allocate

    # one-time costs of a fresh process (numba kernels loaded from their cache, or compiled)
    # are paid on a tiny problem first and reported apart
    t_jit = time.perf_counter()
    kw = ({"solver": "ipm", "gap_tol": GROWTH_GAP_TOL, "progress": False}
          if horizon == "trajectory" else {})
    allocate(load_problem(layout, prefix=8), "penalty", w=w, horizon=horizon, **kw)
    t_jit = time.perf_counter() - t_jit
    base = _maxrss_mb()
    prob, t_build = _timed(load_problem, layout, T)
    a, t_solve = _timed(allocate, prob, "penalty", w=w, horizon=horizon, **kw)
    its = None
    if horizon == "trajectory":
        its = f"{a.info['stage1']['iterations']}+{a.info['stage2']['iterations']}"
    return {"layout": layout, "T": T, "horizon": horizon, "n": prob.J.shape[2],
            "build_s": t_build, "solve_s": t_solve, "peak_rss_delta_mb": _maxrss_mb() - base,
            "H": a.H, "U": a.U, "V": a.V, "gap": a.gap, "solver": a.solver,
            "iterations": its, "parallel_stages": a.info.get("parallel_stages"),
            "warmup_s": t_jit}


def _linprog_case(layout: str, prefix: int, w: float) -> dict:
    """Stage 1 of the penalty trajectory LP solved by scipy.optimize.linprog (fresh process)."""
    from allocator.backends import solve_lp
    from allocator.formulations.staged import build_penalty_trajectory

    prob = load_problem(layout, prefix=prefix)
    slp = build_penalty_trajectory(prob, w, stage=1)
    lp = slp.to_linear_program()
    raw, wall = _timed(solve_lp, lp, "linprog")
    return {"time_s": wall, "objective": raw.objective * slp.objective_scale,
            "status": raw.status.value, "n_vars": lp.n_variables,
            "n_rows": lp.n_inequalities + lp.n_equalities}


# ----------------------------------------------------------------------------- main parts
def _run_layout(layout, cfg: BenchmarkConfig, seed, rep, deadline) -> dict:
    from allocator import InfeasibleError, NotOptimalError, SolverError, allocate
    from allocator.pso import PSOOptions

    prob = load_problem(layout)
    rows, curves, notes, pso_gaps, front = [], {}, [], [], []
    rep(f"{layout}: least norm, min-max")
    a, wall = _timed(allocate, prob, "least_norm")
    rows.append(_row(layout, "least_norm", a, wall))
    curves["least_norm"] = _curve(a)
    mm, wall = _timed(allocate, prob, "minmax")
    rows.append(_row(layout, "minmax", mm, wall))
    curves["minmax"] = _curve(mm)
    opts = PSOOptions(**cfg.pso_options)
    traj = {}
    for w in cfg.w_values:
        rep(f"{layout}: w = {w:g}: exact step")
        st, wall = _timed(allocate, prob, "penalty", w=w, horizon="step")
        rows.append(_row(layout, "exact_step", st, wall))
        curves[f"exact_step/{w:g}"] = _curve(st)
        rep(f"{layout}: w = {w:g}: PSO step ({opts.swarm_size} particles, "
            f"<= {opts.max_iterations} iterations)")
        ps, wall = _timed(allocate, prob, "penalty", w=w, horizon="step", optimizer="pso",
                          seed=seed, pso_options=opts, progress=False)
        Vstar = exact_step_given_previous(prob, ps.forces, w)
        Vp = ps.V_t(w)
        rel = (Vp - Vstar) / np.maximum(Vstar, 1.0)
        rows.append(_row(layout, "pso_step", ps, wall))
        curves[f"pso_step/{w:g}"] = _curve(ps)
        rep(f"{layout}: w = {w:g}: exact trajectory")
        tn = []
        try:
            tr, wall = _trajectory(prob, tn, deadline, method="penalty", w=w,
                                   horizon="trajectory")
            traj[w] = tr
            rows.append(_row(layout, "exact_traj", tr, wall, note="; ".join(tn)))
            curves[f"exact_traj/{w:g}"] = _curve(tr)
        except (NotOptimalError, SolverError) as err:
            tn.append(f"every trajectory solver failed: {str(err)[:100]}")
            rows.append(_failed_row(layout, "exact_traj", w, "; ".join(tn)))
            nan = np.full(prob.J.shape[0], np.nan)
            curves[f"exact_traj/{w:g}"] = {"H_t": nan.tolist(), "U_t": nan.tolist()}
            tr = None
        notes += [f"{layout} w={w:g}: {s}" for s in tn]
        Vtr = float("nan") if tr is None else tr.V
        pso_gaps.append({
            "layout": layout, "w": w, "mean_rel_gap": float(rel.mean()),
            "median_rel_gap": float(np.median(rel)), "max_rel_gap": float(rel.max()),
            "min_rel_gap": float(rel.min()), "V_pso": ps.V, "V_exact_step": st.V,
            "V_exact_traj": Vtr, "traj_V_gap_vs_step": (ps.V - st.V) / st.V,
            "traj_V_gap_vs_traj": (ps.V - Vtr) / Vtr,
            "pso_time_s": rows[-2]["time_s"],
        })

    # ---- exact mutation-constrained front
    # every allocation above satisfies U_t <= its own U: the smallest is a feasible K
    K0 = float(np.nanmin([r["U"] for r in rows]))
    rep(f"{layout}: front: smallest feasible K below {K0:.4g} N")
    feasible, infeasible = K0, None
    for k in range(1, 4):
        K = K0 * (1.0 - 0.03 * k)
        try:
            tn = []
            _trajectory(prob, tn, deadline, method="constrained", max_mutation=K)
            feasible = K
        except InfeasibleError:
            infeasible = K
            break
        except (NotOptimalError, SolverError) as err:
            notes.append(f"{layout} front K={K:.6g}: {str(err)[:100]}")
            break
    K_hi = max(mm.U, feasible * 1.01)
    Ks = np.geomspace(feasible, K_hi, cfg.front_points)
    order = _coarse_to_fine(len(Ks))
    t_front = time.perf_counter()
    for i in order:
        if time.perf_counter() - t_front > cfg.front_budget_s or time.perf_counter() > deadline:
            notes.append(f"{layout} front: stopped after {len(front)} of {len(Ks)} points "
                         f"(front budget {cfg.front_budget_s:g} s)")
            break
        K = float(Ks[i])
        rep(f"{layout}: front point {len(front) + 1}/{len(Ks)}: K = {K:.4g} N")
        tn = []
        try:
            c, wall = _trajectory(prob, tn, deadline, method="constrained", max_mutation=K)
        except (InfeasibleError, NotOptimalError, SolverError) as err:
            notes.append(f"{layout} front K={K:.6g}: {type(err).__name__}: {str(err)[:100]}")
            continue
        notes += [f"{layout} front K={K:.6g}: {s}" for s in tn]
        front.append(_row(layout, "front", c, wall, w=0.0, K=K, note="; ".join(tn)))
    front.sort(key=lambda r: r["K"])
    return {"layout": layout, "T": int(prob.J.shape[0]), "n": int(prob.J.shape[2]),
            "t": np.asarray(prob.t).tolist(), "rows": rows, "front": front,
            "front_K_feasible": feasible, "front_K_infeasible": infeasible,
            "pso_gaps": pso_gaps, "curves": curves, "notes": notes}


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


def _run_performance(cfg: BenchmarkConfig, layouts: dict, rep, deadline) -> dict:
    from allocator import allocate
    from allocator.backends.banded_ipm import solve_staged
    from allocator.formulations.staged import build_penalty_trajectory

    w = cfg.perf_w
    out = {"w": w, "methods": [], "lp": [], "step_backends": []}
    for layout, res in layouts.items():
        by = {(r["method"], r["w"]): r for r in res["rows"]}
        key = w if (("exact_step", w) in by) else max(r["w"] for r in res["rows"])
        ps, st, tr = (by[(m, key)] for m in ("pso_step", "exact_step", "exact_traj"))
        out["methods"].append({
            "layout": layout, "w": key, "T": res["T"],
            "pso_s": ps["time_s"], "exact_step_s": st["time_s"], "exact_traj_s": tr["time_s"],
            "pso_over_step": ps["time_s"] / st["time_s"],
            "traj_over_step": tr["time_s"] / st["time_s"],
            "pso_over_traj": ps["time_s"] / tr["time_s"], "traj_solver": tr["solver"],
            "V_pso": ps["V"], "V_step": st["V"], "V_traj": tr["V"]})
    for layout, prefix in cfg.linprog_cases:
        rep(f"performance: banded IPM vs scipy linprog, {layout}, T = {prefix}")
        prob = load_problem(layout, prefix=prefix)
        slp = build_penalty_trajectory(prob, w, stage=1)
        sol, t_ipm = _timed(solve_staged, slp)
        entry = {"layout": layout, "T": prefix, "ipm_s": t_ipm, "ipm_status": sol.status,
                 "ipm_objective": sol.objective}
        timeout = min(cfg.linprog_timeout_s, max(deadline - time.perf_counter(), 5.0))
        status, lin = _in_child("_linprog_case", (layout, prefix, w), timeout)
        if status == "ok":
            entry.update(linprog_s=lin["time_s"], linprog_status=lin["status"],
                         linprog_objective=lin["objective"], n_vars=lin["n_vars"],
                         n_rows=lin["n_rows"], ratio=lin["time_s"] / t_ipm,
                         objective_rel_diff=abs(lin["objective"] - sol.objective)
                         / max(abs(lin["objective"]), 1.0))
        else:
            entry.update(linprog_s=None, ratio=None,
                         linprog_status=f"not completed within {timeout:.0f} s" if
                         status == "timeout" else str(lin))
        out["lp"].append(entry)
    rep(f"performance: trajectory target ({cfg.target_layout}, w = {cfg.perf_w:g}, both "
        "stages), repeated")
    out["trajectory_target"] = _trajectory_target(cfg)
    layout = cfg.step_backend_layout
    rep(f"performance: step horizon DAQP vs HiGHS, {layout}")
    prob = load_problem(layout)
    for backend in ("daqp", "highs"):
        a, wall = _timed(allocate, prob, "penalty", w=w, horizon="step", solver=backend)
        out["step_backends"].append({"layout": layout, "backend": backend, "T": prob.J.shape[0],
                                     "time_s": wall, "samples_per_s": prob.J.shape[0] / wall,
                                     "V": a.V})
    d, h = out["step_backends"]
    out["daqp_over_highs_speed"] = d["samples_per_s"] / h["samples_per_s"]
    return out


def _trajectory_target(cfg: BenchmarkConfig) -> dict:
    """The issue's target case timed side by side: ``allocate`` (both stages, certified) with
    the default IPM (compiled kernels, stages in two threads), with the stages in sequence,
    with the numpy kernels in sequence (the previous implementation's linear algebra), and
    stage 1 alone through Clarabel on the sparse direct LP. Median and min of
    ``cfg.target_repeats`` runs (after one warm-up run each)."""
    import statistics

    from allocator import allocate, exact
    from allocator.backends import solve_lp
    from allocator.formulations.direct import build_direct_trajectory

    layout, w = cfg.target_layout, cfg.perf_w
    prob = load_problem(layout)
    variants = (("ipm, compiled kernels, stages in parallel (default)", True, "numba"),
                ("ipm, compiled kernels, stages in sequence", False, "numba"),
                ("ipm, numpy kernels, stages in sequence", False, "numpy"))
    rows = []
    saved_par, saved_env = exact.PARALLEL_STAGES, os.environ.get("MCPM_IPM_KERNELS")
    try:
        for label, par, kern in variants:
            exact.PARALLEL_STAGES = par
            os.environ["MCPM_IPM_KERNELS"] = kern
            times, a = [], None
            for i in range(cfg.target_repeats + 1):
                a, wall = _timed(allocate, prob, "penalty", w=w, horizon="trajectory",
                                 progress=False)
                if i:
                    times.append(wall)
            rows.append({"variant": label, "median_s": statistics.median(times),
                         "min_s": min(times), "max_s": max(times), "runs": len(times),
                         "iterations": f"{a.info['stage1']['iterations']}+"
                                       f"{a.info['stage2']['iterations']}",
                         "V": a.V, "gap": a.gap})
    finally:
        exact.PARALLEL_STAGES = saved_par
        if saved_env is None:
            os.environ.pop("MCPM_IPM_KERNELS", None)
        else:
            os.environ["MCPM_IPM_KERNELS"] = saved_env
    lp = build_direct_trajectory(prob, "penalty", w, stage=1)
    raw, t_cl = _timed(solve_lp, lp, "clarabel", 1e-8)
    clar = {"variant": "Clarabel direct, sparse LP, stage 1 only (tol 1e-8)", "median_s": t_cl,
            "min_s": t_cl, "max_s": t_cl, "runs": 1, "iterations": str(raw.iterations),
            "V": raw.objective * lp.objective_scale if raw.objective is not None else None,
            "gap": None, "status": raw.native_status}
    base = rows[0]["median_s"]
    for r in [*rows, clar]:
        r["over_default"] = r["median_s"] / base
    return {"layout": layout, "w": w, "T": prob.n_samples, "target_s": 0.5,
            "rows": [*rows, clar]}


def _run_growth(cfg: BenchmarkConfig, rep, deadline) -> dict:
    w = cfg.perf_w
    tl = cfg.growth_T_layout
    cases = [(tl, T, hz) for T in cfg.growth_T for hz in ("step", "trajectory")]
    cases += [(lay, 628, hz) for lay in cfg.growth_layouts for hz in ("step", "trajectory")
              if lay != tl or 628 not in cfg.growth_T]
    start = time.perf_counter()
    budget_end = min(start + cfg.growth_budget_s, deadline)
    done, results = {}, []
    for layout, T, hz in cases:
        M, N = (int(s) for s in layout.split("x"))
        n = 6 * M * N
        est = _estimate(done, hz, T, n)
        left = budget_end - time.perf_counter()
        timeout = min(cfg.growth_case_timeout_s, left)
        entry = {"layout": layout, "T": T, "horizon": hz, "n": n, "w": w}
        if timeout < 5:
            entry.update(status="not run (growth budget exhausted)"
                         + (", estimated" if est else ""), **(est or {}))
            results.append(entry)
            continue
        if est is not None and est["solve_s"] * 1.5 + 3 > timeout:
            entry.update(status=f"not run (estimate exceeds the {timeout:.0f} s left), "
                         "estimated", **est)
            results.append(entry)
            rep(f"growth: {layout} T = {T} {hz}: not run (estimated {est['solve_s']:.0f} s)")
            continue
        rep(f"growth: {layout} T = {T} horizon {hz} (timeout {timeout:.0f} s)")
        status, res = _in_child("_growth_case", (layout, T, hz, w), timeout)
        if status == "ok":
            entry.update(status="measured", **res)
            done[(hz, T, n)] = res
        elif status == "timeout":
            entry.update(status=f"not completed within {timeout:.0f} s, estimated",
                         **(est or {}))
        else:
            entry.update(status=f"failed: {res[:150]}", **(est or {}))
        results.append(entry)
    return {"w": w, "cases": results, "budget_s": cfg.growth_budget_s,
            "case_timeout_s": cfg.growth_case_timeout_s,
            "memory": "peak RSS (resource.getrusage ru_maxrss) of a fresh spawned process minus "
                      "its value after imports; includes trajectory resampling, inverse "
                      "dynamics, null-space split and the solve"}


def _estimate(done: dict, hz: str, T: int, n: int) -> dict | None:
    """Extrapolate from the largest measured case of the same horizon.

    Time and memory scale like T for the step horizon and like T (n - 4)^3 / T (n - 4)^2
    for the banded trajectory IPM (dense per-sample blocks of size p = n - 4). The trajectory
    time grows faster than T (the IPM's iteration count rises with T): when two lengths of the
    same layout were measured, time is extrapolated with the power of T they show (at least 1).
    """
    same = [(k, v) for k, v in done.items() if k[0] == hz]
    if not same:
        return None
    # the measured case nearest in layout (then in T): the cost is far from linear in n
    (_, T0, n0), r = min(same, key=lambda kv: (abs(math.log(kv[0][2] / n)),
                                               abs(math.log(kv[0][1] / T))))
    p, p0 = max(n - 4, 1), max(n0 - 4, 1)
    if hz == "step":
        ft, fm = (T / T0) * (n / n0) ** 2, (T / T0) * (n / n0) ** 2
    else:
        ft, fm = (T / T0) * (p / p0) ** 3, (T / T0) * (p / p0) ** 2
        runs = sorted((k[1], v["solve_s"]) for k, v in same if k[2] == n0 and k[1] != T0)
        if T > T0 and runs and r["solve_s"] > 0:
            T1, s1 = runs[0] if runs[0][0] < T0 else runs[-1]
            if s1 > 0:
                power = max(1.0, math.log(r["solve_s"] / s1) / math.log(T0 / T1))
                ft = (T / T0) ** power * (p / p0) ** 3
    return {"solve_s": r["solve_s"] * ft, "peak_rss_delta_mb": r["peak_rss_delta_mb"] * fm,
            "estimated_from": f"T={T0}, n={n0}"}


# ----------------------------------------------------------------------------- machine
def machine_info() -> dict:
    model = "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:
        cores = os.cpu_count()
    versions = {}
    from importlib import metadata

    for pkg in ("numpy", "scipy", "daqp", "clarabel", "highspy", "matplotlib", "mcpm-alloc"):
        try:
            versions[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            versions[pkg] = "not installed"
    return {"cpu_model": model, "cores_available": cores, "cpu_count": os.cpu_count(),
            "python": platform.python_version(), "platform": platform.platform(),
            "packages": versions}


# ----------------------------------------------------------------------------- figures
def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _w_colors(ws):
    plt = _plt()
    cmap = plt.get_cmap("viridis")
    return {w: cmap(i / max(len(ws) - 1, 1)) for i, w in enumerate(ws)}


def _fig_series(res: dict, key: str, ws, path: Path, w_cmp: float) -> None:
    plt = _plt()
    t = np.asarray(res["t"])
    cur = res["curves"]
    unit = "H_t = max_k |F_tk| [N]" if key == "H_t" else "U_t = max_k |F_tk - F_(t-1)k| [N]"
    sl = slice(0, None) if key == "H_t" else slice(1, None)
    colors = _w_colors(ws)
    fig, axes = plt.subplots(3, 1, figsize=(10, 11))
    zoom = (t >= 20) & (t <= 30) if t[-1] > 30 else np.ones_like(t, bool)
    for ax, mask, title in ((axes[0], np.ones_like(t, bool), "(A) overall view, exact step"),
                            (axes[1], zoom, "(B) partial enlarged view, exact step")):
        m = mask.copy()
        m[: sl.start or 0] = False
        ax.plot(t[m], np.asarray(cur["least_norm"][key])[m], "k-", lw=1.4,
                label=METHOD_LABELS["least_norm"])
        ax.plot(t[m], np.asarray(cur["minmax"][key])[m], "r-", lw=1.2,
                label=METHOD_LABELS["minmax"])
        for w in ws:
            if w == 0:
                continue
            ax.plot(t[m], np.asarray(cur[f"exact_step/{w:g}"][key])[m], color=colors[w], lw=0.9,
                    label=f"penalty step, w = {w:g}")
        ax.set_title(title)
    ax = axes[2]
    m = np.ones_like(t, bool)
    m[: sl.start or 0] = False
    ax.plot(t[m], np.asarray(cur["least_norm"][key])[m], "k-", lw=1.2,
            label=METHOD_LABELS["least_norm"])
    ax.plot(t[m], np.asarray(cur["minmax"][key])[m], "r-", lw=1.0, label=METHOD_LABELS["minmax"])
    for meth, style in (("pso_step", "C1-"), ("exact_step", "C0-"), ("exact_traj", "C2--")):
        ax.plot(t[m], np.asarray(cur[f"{meth}/{w_cmp:g}"][key])[m], style, lw=1.0,
                label=f"{METHOD_LABELS[meth]}, w = {w_cmp:g}")
    ax.set_title(f"(C) methods compared at w = {w_cmp:g}")
    for ax in axes:
        ax.set_xlabel("time t [s]")
        ax.set_ylabel(unit)
        if key == "U_t":
            ax.set_yscale("log")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, ncol=2)
    what = "Largest leg force" if key == "H_t" else "Force mutation"
    fig.suptitle(f"{what} per sample, layout {res['layout']} (paper Eq. 27 trajectory)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _fig_bars(res: dict, ws, path: Path) -> None:
    plt = _plt()
    by = {(r["method"], r["w"]): r for r in res["rows"]}
    meths = ("pso_step", "exact_step", "exact_traj")
    fig, axes = plt.subplots(2, 1, figsize=(10, 8))
    x = np.arange(len(ws))
    width = 0.27
    for ax, q, lab in ((axes[0], "H", "(A) maximum driving force H = max_t H_t [N]"),
                       (axes[1], "U", "(B) maximum force mutation U = max_t U_t [N]")):
        for i, meth in enumerate(meths):
            vals = [by[(meth, w)][q] for w in ws]
            ax.bar(x + (i - 1) * width, vals, width, label=METHOD_LABELS[meth])
        ax.axhline(by[("least_norm", 0.0)][q], color="k", ls="-", lw=1.2,
                   label=f"{METHOD_LABELS['least_norm']} = {by[('least_norm', 0.0)][q]:.4g} N")
        ax.axhline(by[("minmax", 0.0)][q], color="r", ls="--", lw=1.2,
                   label=f"{METHOD_LABELS['minmax']} = {by[('minmax', 0.0)][q]:.4g} N")
        ax.set_xticks(x, [f"w = {w:g}" for w in ws])
        ax.set_ylabel(f"{q} [N]")
        ax.set_title(lab)
        if q == "U":
            ax.set_yscale("log")
        else:
            lo = min(min(by[(m, w)][q] for m in meths for w in ws), by[("minmax", 0.0)][q])
            ax.set_ylim(0.9 * lo, None)
        ax.grid(alpha=0.3, axis="y")
        ax.legend(fontsize=7)
    fig.suptitle(f"Whole-trajectory results, layout {res['layout']} (cf. paper Figs. 12-13)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _fig_pareto(res: dict, ws, path: Path) -> None:
    plt = _plt()
    fig, ax = plt.subplots(figsize=(9, 6.5))
    fr = res["front"]
    if fr:
        ax.plot([r["U"] for r in fr], [r["H"] for r in fr], "k.-", lw=1.5,
                label="exact front H*(K): min H s.t. U_t <= K")
    markers = {"pso_step": "^", "exact_step": "o", "exact_traj": "s"}
    colors = _w_colors(ws)
    for r in res["rows"]:
        if r["method"] in markers:
            ax.scatter(r["U"], r["H"], marker=markers[r["method"]], color=colors[r["w"]],
                       edgecolor="k", s=45, zorder=3)
    for meth, mk in (("least_norm", "*"), ("minmax", "D")):
        r = next(r for r in res["rows"] if r["method"] == meth)
        ax.scatter(r["U"], r["H"], marker=mk, color="red", s=120, zorder=4,
                   label=METHOD_LABELS[meth])
    for meth, mk in markers.items():
        ax.scatter([], [], marker=mk, color="w", edgecolor="k", label=METHOD_LABELS[meth])
    for w in ws:
        ax.scatter([], [], marker="o", color=colors[w], label=f"w = {w:g}")
    ax.set_xscale("log")
    ax.set_xlabel("U = max_t max_k |F_tk - F_(t-1)k|  [N]")
    ax.set_ylabel("H = max_t max_k |F_tk|  [N]")
    ax.set_title(f"Peak force against peak mutation, layout {res['layout']}")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


# ----------------------------------------------------------------------------- tables
def _f(x, fmt=".4f"):
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "n/a"
    return format(x, fmt)


def _results_md(summary: dict) -> str:
    out = ["# Paper benchmark: results", "",
           f"Seed {summary['seed']}, {'quick' if summary['quick'] else 'full'} run. Trajectory "
           "Eq. (27), 628 samples (t = 0.1 k s). H = max_t max_k |F_tk|, U = max_t max_k "
           "|F_tk - F_(t-1)k|, V = max_t (H_t + w U_t), all in N. Time: wall clock of the "
           "allocation call [s]. Gap: certified relative optimality gap of the method's own "
           "objective (dual bound; step horizon: worst sample); PSO has none (see its table).",
           f"PSO options: `{summary['pso_options']}`.", ""]
    for lay in summary["layouts"].values():
        out += [f"## Layout {lay['layout']} (n = {lay['n']} legs)", "",
                "| method | horizon | w | H [N] | U [N] | V [N] | time [s] | gap | solver |",
                "|---|---|---|---|---|---|---|---|---|"]
        for r in lay["rows"]:
            out.append(f"| {r['label']} | {r['horizon']} | {r['w']:g} | {r['H']:.3f} | "
                       f"{r['U']:.4f} | {r['V']:.3f} | {r['time_s']:.3f} | "
                       f"{_f(r['gap'], '.1e')} | {r['solver']} |")
        out += ["", f"### PSO's gap to the exact optimum, layout {lay['layout']}", "",
                "Per sample: (V_t(PSO) - V_t*) / V_t*, V_t* the exact step optimum given "
                "PSO's own previous forces. Trajectory: V = max_t V_t of PSO's sequence "
                "against the exact step sequence and the whole-trajectory optimum.", "",
                "| w | mean gap | median gap | max gap | V PSO [N] | V exact step [N] | "
                "V exact traj [N] | V gap vs step | V gap vs traj | PSO time [s] |",
                "|---|---|---|---|---|---|---|---|---|---|"]
        for g in lay["pso_gaps"]:
            out.append(f"| {g['w']:g} | {g['mean_rel_gap']:.2e} | {g['median_rel_gap']:.2e} | "
                       f"{g['max_rel_gap']:.2e} | {g['V_pso']:.3f} | {g['V_exact_step']:.3f} | "
                       f"{g['V_exact_traj']:.3f} | {g['traj_V_gap_vs_step']:+.2e} | "
                       f"{g['traj_V_gap_vs_traj']:+.2e} | {g['pso_time_s']:.2f} |")
        out += ["", f"### Exact mutation-constrained front, layout {lay['layout']}", "",
                f"Smallest K tried feasible: {lay['front_K_feasible']:.5g} N; first infeasible "
                f"tried: {_f(lay['front_K_infeasible'], '.5g')} N.", "",
                "| K [N] | H*(K) [N] | U [N] | time [s] | gap | solver |",
                "|---|---|---|---|---|---|"]
        for r in lay["front"]:
            out.append(f"| {r['K']:.4f} | {r['H']:.3f} | {r['U']:.4f} | {r['time_s']:.2f} | "
                       f"{_f(r['gap'], '.1e')} | {r['solver']} |")
        if lay["notes"]:
            out += ["", "Notes:", ""] + [f"- {n}" for n in lay["notes"]]
        out.append("")
    return "\n".join(out) + "\n"


def _machine_md(m: dict) -> list[str]:
    pk = ", ".join(f"{k} {v}" for k, v in m["packages"].items())
    return [f"Machine: {m['cpu_model']}, {m['cores_available']} cores available "
            f"({m['cpu_count']} reported), Python {m['python']}, {m['platform']}.",
            f"Packages: {pk}.", ""]


def _performance_md(summary: dict) -> str:
    p = summary["performance"]
    out = ["# Performance (measured in the same run)", ""] + _machine_md(summary["machine"])
    out += [f"## PSO vs exact step vs exact trajectory (w = {p['w']:g}, T = 628)", "",
            "| layout | PSO [s] | exact step [s] | exact trajectory [s] | PSO / step | "
            "trajectory / step | PSO / trajectory | trajectory solver | V PSO | V step | "
            "V traj |", "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in p["methods"]:
        out.append(f"| {r['layout']} | {r['pso_s']:.3f} | {r['exact_step_s']:.4f} | "
                   f"{r['exact_traj_s']:.3f} | {r['pso_over_step']:.0f} | "
                   f"{r['traj_over_step']:.0f} | {r['pso_over_traj']:.2f} | {r['traj_solver']} |"
                   f" {r['V_pso']:.2f} | {r['V_step']:.2f} | {r['V_traj']:.2f} |")
    out += ["", f"## Our banded IPM vs scipy.optimize.linprog on the same LP (w = {p['w']:g}, "
            "stage 1 of the trajectory penalty LP)", "",
            "`allocator.backends.banded_ipm.solve_staged(slp)` against "
            "`allocator.backends.solve_lp(slp.to_linear_program(), \"linprog\")` (HiGHS inside "
            "SciPy), linprog in a spawned process with a timeout. Prefixes of the paper "
            "trajectory (first T samples) are used where linprog on all 628 samples of 2x2 "
            "would exceed the timeout.", "",
            "| layout | T | LP vars | LP rows | IPM [s] | linprog [s] | linprog / IPM | "
            "objective rel. diff | IPM status | linprog status |",
            "|---|---|---|---|---|---|---|---|---|---|"]
    for r in p["lp"]:
        out.append(f"| {r['layout']} | {r['T']} | {r.get('n_vars', 'n/a')} | "
                   f"{r.get('n_rows', 'n/a')} | {r['ipm_s']:.3f} | {_f(r['linprog_s'], '.3f')} |"
                   f" {_f(r['ratio'], '.1f')} | {_f(r.get('objective_rel_diff'), '.1e')} | "
                   f"{r['ipm_status']} | {r['linprog_status']} |")
    tt = p.get("trajectory_target")
    if tt:
        out += ["", f"## Trajectory horizon target: {tt['layout']}, T = {tt['T']}, "
                f"w = {tt['w']:g}, both stages, certified (target {tt['target_s']:g} s)", "",
                "`allocate(problem, 'penalty', w=500, horizon='trajectory')` wall clock (build, "
                "both stages, certification and verification included), repeated in this run; "
                "the ratio is each variant's median over the default's.", "",
                "| variant | median [s] | min [s] | max [s] | runs | IPM iterations | "
                "/ default | V [N] | gap |", "|---|---|---|---|---|---|---|---|---|"]
        for r in tt["rows"]:
            out.append(f"| {r['variant']} | {r['median_s']:.3f} | {r['min_s']:.3f} | "
                       f"{r['max_s']:.3f} | {r['runs']} | {r['iterations']} | "
                       f"{r['over_default']:.2f} | {_f(r['V'], '.6f')} | "
                       f"{_f(r['gap'], '.1e')} |")
    out += ["", f"## Step horizon: DAQP vs HiGHS per sample (w = {p['w']:g})", "",
            "| layout | backend | T | time [s] | samples/s | V [N] |", "|---|---|---|---|---|---|"]
    for r in p["step_backends"]:
        out.append(f"| {r['layout']} | {r['backend']} | {r['T']} | {r['time_s']:.3f} | "
                   f"{r['samples_per_s']:.0f} | {r['V']:.3f} |")
    out += ["", f"DAQP / HiGHS throughput: {p['daqp_over_highs_speed']:.1f}x.", ""]
    return "\n".join(out) + "\n"


def _growth_md(summary: dict) -> str:
    g = summary.get("growth")
    out = ["# Growth study", ""] + _machine_md(summary["machine"])
    if g is None:
        return "\n".join(out + ["Not run (`--skip-growth`).", ""]) + "\n"
    out += [f"Penalty allocation, w = {g['w']:g}; horizon step (DAQP per sample) and trajectory "
            "(banded IPM, both stages). Trajectory T > 628: the paper trajectory resampled "
            "(`paper_trajectory().resample(T)`). Time: build = resampling + inverse dynamics + "
            "problem; solve = `allocate` wall clock. Trajectory rows are certified to a gap of "
            f"{GROWTH_GAP_TOL:g} (the library default; the gap column shows the gap reached).",
            f"Memory: {g['memory']}.",
            f"Budget: {g['budget_s']:g} s for the whole study, {g['case_timeout_s']:g} s per "
            "case; a case whose extrapolated time exceeds what is left is not run and its "
            "estimate (from the largest measured case: time ~ T n^2 step, ~ T (n-4)^3 "
            "trajectory; memory ~ T n^2 / T (n-4)^2) is shown in italics. `mcpm bench growth` "
            "measures every case without a budget (`growth_full.md`).", "",
            "| layout | n | T | horizon | status | build [s] | solve [s] | solve / sample [ms] |"
            " IPM iterations (stage 1+2) | stages in parallel | peak RSS delta [MB] |"
            " H [N] | U [N] | gap |",
            "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for c in g["cases"]:
        meas = c["status"].startswith("measured")
        s = _f(c.get("solve_s"), ".2f")
        m = _f(c.get("peak_rss_delta_mb"), ".0f")
        per = (_f(1e3 * c["solve_s"] / c["T"], ".3f") if c.get("solve_s") is not None
               else "n/a")
        if not meas and c.get("solve_s") is not None:
            s, m, per = f"*~{s}*", f"*~{m}*", f"*~{per}*"
        par = c.get("parallel_stages")
        par = "n/a" if par is None else ("yes" if par else "no")
        out.append(f"| {c['layout']} | {c['n']} | {c['T']} | {c['horizon']} | {c['status']} | "
                   f"{_f(c.get('build_s'), '.2f')} | {s} | {per} | "
                   f"{c.get('iterations') or 'n/a'} | {par} | {m} | "
                   f"{_f(c.get('H'), '.2f')} | {_f(c.get('U'), '.4f')} | "
                   f"{_f(c.get('gap'), '.1e')} |")
    return "\n".join(out + [""]) + "\n"


def _write_csv(path: Path, summary: dict) -> None:
    cols = ["layout", "method", "label", "horizon", "optimizer", "solver", "w", "K", "H", "U",
            "V", "time_s", "gap", "status", "note"]
    with open(path, "w", newline="") as fh:
        wr = csv.DictWriter(fh, fieldnames=cols)
        wr.writeheader()
        for lay in summary["layouts"].values():
            for r in lay["rows"] + lay["front"]:
                wr.writerow({k: ("" if r[k] is None else r[k]) for k in cols})


# ----------------------------------------------------------------------------- findings
def write_findings(summary: dict, path: Path) -> str:
    """``findings.md`` from ``summary.json``'s content; every number is quoted from it."""
    out = ["# Findings (generated from summary.json by benchmarks/paper.py)", ""]
    for lay in summary["layouts"].values():
        L = lay["layout"]
        by = {(r["method"], r["w"]): r for r in lay["rows"]}
        ws = sorted({r["w"] for r in lay["rows"] if r["method"] == "exact_step"})
        ln, mm = by[("least_norm", 0.0)], by[("minmax", 0.0)]
        out += [f"## Layout {L}", ""]
        for meth in ("exact_step", "pso_step", "exact_traj"):
            H = [by[(meth, w)]["H"] for w in ws]
            U = [by[(meth, w)]["U"] for w in ws]
            h_up = all(b >= a - 1e-6 * abs(a) for a, b in zip(H, H[1:], strict=False))
            u_dn = all(b <= a + 1e-6 * abs(a) for a, b in zip(U, U[1:], strict=False))
            out.append(f"- {METHOD_LABELS[meth]}: as w goes {ws[0]:g} -> {ws[-1]:g}, H goes "
                       f"{H[0]:.2f} -> {H[-1]:.2f} N "
                       f"({'non-decreasing' if h_up else 'not monotone'}), "
                       f"U goes {U[0]:.4f} -> {U[-1]:.4f} N "
                       f"({'non-increasing' if u_dn else 'not monotone'}).")
        out.append(f"- Least norm: H = {ln['H']:.2f} N, U = {ln['U']:.4f} N; min-max: "
                   f"H = {mm['H']:.2f} N, U = {mm['U']:.4f} N.")
        for meth in ("exact_step", "pso_step", "exact_traj"):
            beat = [w for w in ws if by[(meth, w)]["H"] < ln["H"] and by[(meth, w)]["U"] < ln["U"]]
            hi = [w for w in ws if w >= 300]
            both = all(w in beat for w in hi) if hi else False
            out.append(f"- {METHOD_LABELS[meth]} beats least norm on both H and U for w in "
                       f"{{{', '.join(f'{w:g}' for w in beat) or 'none'}}}"
                       + (f"; for every w >= 300: {'yes' if both else 'no'}" if hi else "") + ".")
        common = [w for w in ws if w > 0]
        if common:
            w = max(common)
            st, tr = by[("exact_step", w)], by[("exact_traj", w)]
            out.append(f"- Whole trajectory vs step at w = {w:g}: V {tr['V']:.2f} vs "
                       f"{st['V']:.2f} N ({100 * (st['V'] - tr['V']) / st['V']:.2f} % lower), "
                       f"H {tr['H']:.2f} vs {st['H']:.2f} N, U {tr['U']:.4f} vs "
                       f"{st['U']:.4f} N.")
            fr = lay["front"]
            if fr:
                near = [r for r in fr if r["K"] <= st["U"] * (1 + 1e-9)]
                if near:
                    r = max(near, key=lambda r: r["K"])
                    out.append(f"- The exact front at K = {r['K']:.4f} N (<= step U "
                               f"{st['U']:.4f} N at w = {w:g}) gives H*(K) = {r['H']:.2f} N, "
                               f"{abs(st['H'] - r['H']):.2f} N "
                               f"({100 * abs(st['H'] - r['H']) / st['H']:.1f}"
                               f" %) {'below' if r['H'] <= st['H'] else 'above'} the step "
                               "allocation's H; min-max's H is "
                               f"{mm['H']:.2f} N.")
                out.append(f"- Front spans K = {fr[0]['K']:.4f} .. {fr[-1]['K']:.4f} N with "
                           f"H* = {fr[0]['H']:.2f} .. {fr[-1]['H']:.2f} N ({len(fr)} points).")
        g = lay["pso_gaps"]
        if g:
            worst = max(g, key=lambda x: x["max_rel_gap"])
            mean = float(np.mean([x["mean_rel_gap"] for x in g]))
            tv = max(g, key=lambda x: x["traj_V_gap_vs_step"])
            out.append(f"- PSO (per sample, same predecessor): mean relative gap {mean:.2e} "
                       f"over all w, worst sample {worst['max_rel_gap']:.2e} (w = "
                       f"{worst['w']:g}); trajectory V of PSO's sequence up to "
                       f"{100 * tv['traj_V_gap_vs_step']:+.2f} % vs the exact step sequence "
                       f"(w = {tv['w']:g}) and "
                       f"{100 * max(x['traj_V_gap_vs_traj'] for x in g):+.2f} % vs the "
                       "whole-trajectory optimum at worst.")
        out.append("")
    p = summary.get("performance")
    if p:
        for r in p["methods"]:
            out.append(f"- Time, {r['layout']}, w = {r['w']:g}: PSO {r['pso_s']:.2f} s, exact "
                       f"step {r['exact_step_s']:.3f} s ({r['pso_over_step']:.0f}x faster than "
                       f"PSO), exact trajectory {r['exact_traj_s']:.2f} s ({r['traj_solver']}).")
        out.append(f"- Step horizon: DAQP {p['daqp_over_highs_speed']:.1f}x the throughput of "
                   "HiGHS.")
        out.append("")
    text = "\n".join(out) + "\n"
    Path(path).write_text(text)
    return text


# ----------------------------------------------------------------------------- entry point
def run_paper_benchmark(out_dir=RESULTS_DIR, seed: int = 0, quick: bool = False,
                        skip_growth: bool = False, progress: bool | Callable = True,
                        time_budget_s: float = 540.0, config: BenchmarkConfig | None = None
                        ) -> dict:
    """Run the paper benchmark and write every output file into ``out_dir``.

    Parameters
    ----------
    out_dir : path
    seed : int
        PSO seed; all other parts are deterministic.
    quick : bool
        Small subset (1 x 2, w in {0, 500}, small PSO, 5 front points, tiny growth): < 60 s.
    skip_growth : bool
    progress : bool or callable
        ``True``: one line per stage on stderr; a callable receives each stage's message.
    time_budget_s : float
        Soft wall-clock budget; the front and the growth study shrink to fit it.

    Returns
    -------
    dict
        The summary also written to ``summary.json`` (without the per-sample curves).
    """
    cfg = config or (BenchmarkConfig.quick() if quick else BenchmarkConfig.full())
    rep = _Reporter(progress)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()
    deadline = t_start + time_budget_s
    summary = {"seed": seed, "quick": quick, "config": asdict(cfg),
               "pso_options": cfg.pso_options, "machine": machine_info(), "layouts": {}}
    for layout in cfg.layouts:
        summary["layouts"][layout] = _run_layout(layout, cfg, seed, rep, deadline)
    summary["performance"] = _run_performance(cfg, summary["layouts"], rep, deadline)
    if not skip_growth:
        summary["growth"] = _run_growth(cfg, rep, deadline - 15)
    rep("writing figures and tables")
    ws = list(cfg.w_values)
    w_cmp = 500.0 if 500.0 in ws else max(ws)
    for layout, res in summary["layouts"].items():
        _fig_series(res, "H_t", ws, out / f"fig_Ht_{layout}.png", w_cmp)
        _fig_series(res, "U_t", ws, out / f"fig_Ut_{layout}.png", w_cmp)
        _fig_bars(res, ws, out / f"fig_bars_{layout}.png")
        _fig_pareto(res, ws, out / f"fig_pareto_{layout}.png")
    summary["wall_time_s"] = time.perf_counter() - t_start
    (out / "results.md").write_text(_results_md(summary))
    _write_csv(out / "results.csv", summary)
    (out / "performance.md").write_text(_performance_md(summary))
    (out / "growth.md").write_text(_growth_md(summary))
    slim = {**summary, "layouts": {k: {kk: vv for kk, vv in v.items() if kk not in ("curves", "t")}
                                   for k, v in summary["layouts"].items()}}
    (out / "summary.json").write_text(json.dumps(slim, indent=1, default=_json_default))
    write_findings(json.loads((out / "summary.json").read_text()), out / "findings.md")
    rep(f"done in {summary['wall_time_s']:.1f} s; results in {out}")
    return slim


def run_growth_benchmark(out_dir=RESULTS_DIR, case_timeout_s: float = 3600.0,
                         progress: bool | Callable = True, config: BenchmarkConfig | None = None
                         ) -> dict:
    """Run the whole growth study, every case measured (no overall budget): ``mcpm bench
    growth``. Writes ``growth_full.md`` and ``growth_full.json`` into ``out_dir``.

    Each case runs in a fresh process with ``case_timeout_s``; on this 2-core machine the
    whole study takes 20-25 min (measured: 20 min 17 s, and 25 min 22 s with the machine about
    15 % slower), dominated by the 2 x 2 trajectory at T = 100,000 (12-15 min) and 6 x 6
    (7-9 min).
    """
    cfg = config or BenchmarkConfig.full()
    cfg = replace(cfg, growth_budget_s=1e9, growth_case_timeout_s=case_timeout_s)
    rep = _Reporter(progress)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    summary = {"machine": machine_info(), "growth": _run_growth(cfg, rep, float("inf"))}
    summary["wall_time_s"] = time.perf_counter() - t0
    (out / "growth_full.md").write_text(_growth_md(summary))
    (out / "growth_full.json").write_text(json.dumps(summary, indent=1, default=_json_default))
    rep(f"done in {summary['wall_time_s']:.1f} s; results in {out}")
    return summary


def _json_default(o):
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    return str(o)


if __name__ == "__main__":
    import argparse

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(RESULTS_DIR))
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--skip-growth", action="store_true")
    a = ap.parse_args()
    run_paper_benchmark(a.out, a.seed, a.quick, a.skip_growth)
