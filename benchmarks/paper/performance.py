"""Solver ratios measured side by side in the paper run: PSO against the exact step and
trajectory allocations, the banded IPM against ``scipy.optimize.linprog`` on the same LP, the
trajectory-horizon target case under each IPM variant, and DAQP against HiGHS per sample."""

from __future__ import annotations

import statistics
import time

from ..common import Reporter, load_problem, run_in_subprocess, timed
from .config import BenchmarkConfig
from .stages import linprog_work, step_backends_work, target_work

__all__ = ["TARGET_S", "run_performance", "trajectory_target"]

TARGET_S = 0.5
"""Wall-clock target [s] of the trajectory-horizon case (2 x 2, T = 628, both stages)."""

_TARGET_VARIANTS = (
    ("ipm, compiled kernels, stages in parallel (default)", True, "numba"),
    ("ipm, compiled kernels, stages in sequence", False, "numba"),
    ("ipm, numpy kernels, stages in sequence", False, "numpy"),
)
"""(label, ``Settings.parallel_stages``, ``Settings.kernels``) of each timed IPM variant."""


def _linprog_case(layout: str, prefix: int, w: float) -> dict:
    """Stage 1 of the penalty trajectory LP solved by scipy.optimize.linprog (fresh process)."""
    from allocator.backends import solve_lp
    from allocator.formulations.staged import build_penalty_trajectory

    prob = load_problem(layout, prefix=prefix)
    slp = build_penalty_trajectory(prob, w, stage=1)
    lp = slp.to_linear_program()
    raw, wall = timed(solve_lp, lp, "linprog")
    return {"time_s": wall, "objective": raw.objective * slp.objective_scale,
            "status": raw.status.value, "n_vars": lp.n_variables,
            "n_rows": lp.n_inequalities + lp.n_equalities}


def _methods(layouts: dict, w: float) -> list[dict]:
    out = []
    for layout, res in layouts.items():
        by = {(r["method"], r["w"]): r for r in res["rows"]}
        key = w if ("exact_step", w) in by else max(r["w"] for r in res["rows"])
        ps, st, tr = (by[(m, key)] for m in ("pso_step", "exact_step", "exact_traj"))
        out.append({
            "layout": layout, "w": key, "T": res["T"],
            "pso_s": ps["time_s"], "exact_step_s": st["time_s"], "exact_traj_s": tr["time_s"],
            "pso_over_step": ps["time_s"] / st["time_s"],
            "traj_over_step": tr["time_s"] / st["time_s"],
            "pso_over_traj": ps["time_s"] / tr["time_s"], "traj_solver": tr["solver"],
            "V_pso": ps["V"], "V_step": st["V"], "V_traj": tr["V"]})
    return out


def _lp_case(layout: str, prefix: int, w: float, timeout: float) -> dict:
    from allocator.backends.banded_ipm import solve_staged
    from allocator.formulations.staged import build_penalty_trajectory

    prob = load_problem(layout, prefix=prefix)
    slp = build_penalty_trajectory(prob, w, stage=1)
    sol, t_ipm = timed(solve_staged, slp)
    entry = {"layout": layout, "T": prefix, "ipm_s": t_ipm, "ipm_status": sol.status.value,
             "ipm_objective": sol.objective}
    status, lin = run_in_subprocess(_linprog_case, (layout, prefix, w), timeout)
    if status == "ok":
        entry.update(linprog_s=lin["time_s"], linprog_status=lin["status"],
                     linprog_objective=lin["objective"], n_vars=lin["n_vars"],
                     n_rows=lin["n_rows"], ratio=lin["time_s"] / t_ipm,
                     objective_rel_diff=abs(lin["objective"] - sol.objective)
                     / max(abs(lin["objective"]), 1.0))
    else:
        entry.update(linprog_s=None, ratio=None,
                     linprog_status=f"not completed within {timeout:.0f} s"
                     if status == "timeout" else str(lin))
    return entry


def trajectory_target(cfg: BenchmarkConfig) -> dict:
    """The trajectory-horizon target case timed side by side.

    ``allocate(problem, "penalty", w, horizon="trajectory")`` (both stages, certified) with
    the default settings (compiled kernels, stages in two threads), with the stages in
    sequence (``Settings(parallel_stages=False)``), with the numpy kernels in sequence
    (``Settings(kernels="numpy")``), and stage 1 alone through Clarabel on the sparse direct
    LP. Median, min and max of ``cfg.target_repeats`` runs after one warm-up run each.
    """
    from allocator import Settings, allocate
    from allocator.backends import solve_lp
    from allocator.formulations.direct import build_direct_trajectory

    layout, w = cfg.target_layout, cfg.perf_w
    prob = load_problem(layout)
    rows = []
    for label, parallel, kernels in _TARGET_VARIANTS:
        settings = Settings(parallel_stages=parallel, kernels=kernels)
        times, a = [], None
        for i in range(cfg.target_repeats + 1):
            a, wall = timed(allocate, prob, "penalty", w=w, horizon="trajectory",
                            settings=settings, progress=False)
            if i:
                times.append(wall)
        report = a.trajectory
        rows.append({"variant": label, "median_s": statistics.median(times),
                     "min_s": min(times), "max_s": max(times), "runs": len(times),
                     "iterations": f"{report.stage1.iterations}+{report.stage2.iterations}",
                     "V": a.V, "gap": a.gap})
    lp = build_direct_trajectory(prob, "penalty", w=w, stage=1)
    raw, t_cl = timed(solve_lp, lp, "clarabel", 1e-8)
    clar = {"variant": "Clarabel direct, sparse LP, stage 1 only (tol 1e-8)", "median_s": t_cl,
            "min_s": t_cl, "max_s": t_cl, "runs": 1, "iterations": str(raw.iterations),
            "V": raw.objective * lp.objective_scale if raw.objective is not None else None,
            "gap": None, "status": raw.native_status}
    base = rows[0]["median_s"]
    for r in [*rows, clar]:
        r["over_default"] = r["median_s"] / base
    return {"layout": layout, "w": w, "T": prob.n_samples, "target_s": TARGET_S,
            "rows": [*rows, clar]}


def _step_backends(layout: str, w: float) -> list[dict]:
    from allocator import allocate

    prob = load_problem(layout)
    out = []
    for backend in ("active_set", "daqp", "highs"):
        a, wall = timed(allocate, prob, "penalty", w=w, horizon="step", solver=backend)
        out.append({"layout": layout, "backend": backend, "T": prob.J.shape[0],
                    "time_s": wall, "samples_per_s": prob.J.shape[0] / wall, "V": a.V})
    return out


def _lp_note(entry: dict) -> str:
    """The progress line at the end of a linprog comparison."""
    head = f"performance: linprog, {entry['layout']}, T = {entry['T']}: "
    if entry["linprog_s"] is None:
        return head + f"{entry['linprog_status']} (banded IPM {entry['ipm_s']:.3f} s)"
    return head + (f"{entry['linprog_s']:.1f} s against {entry['ipm_s']:.3f} s for the banded "
                   f"IPM ({entry['ratio']:.0f} x)")


def run_performance(cfg: BenchmarkConfig, layouts: dict, rep: Reporter,
                    deadline: float) -> dict:
    """Every comparison of ``performance.md``.

    Parameters
    ----------
    cfg : BenchmarkConfig
    layouts : dict
        The per-layout results of :func:`benchmarks.paper.runs.run_layout` (their timings).
    rep : Reporter
    deadline : float
        ``time.perf_counter()`` value after which the linprog cases get 5 s each.

    Returns
    -------
    dict
        ``w``, ``methods``, ``lp``, ``trajectory_target``, ``step_backends`` and
        ``daqp_over_highs_speed``.
    """
    w = cfg.perf_w
    out = {"w": w, "methods": _methods(layouts, w), "lp": [], "step_backends": []}
    for layout, prefix in cfg.linprog_cases:
        timeout = min(cfg.linprog_timeout_s, max(deadline - time.perf_counter(), 5.0))
        rep(f"performance: banded IPM vs scipy linprog, {layout}, T = {prefix} "
            f"(linprog in a fresh process, timeout {timeout:.0f} s)",
            linprog_work(cfg, layout, prefix))
        entry = _lp_case(layout, prefix, w, timeout)
        out["lp"].append(entry)
        rep.note(_lp_note(entry))
    rep(f"performance: trajectory target ({cfg.target_layout}, w = {w:g}, both stages), "
        "repeated", target_work(cfg))
    out["trajectory_target"] = trajectory_target(cfg)
    rep(f"performance: step horizon, active set vs DAQP vs HiGHS, {cfg.step_backend_layout}",
        step_backends_work(cfg))
    out["step_backends"] = _step_backends(cfg.step_backend_layout, w)
    a, d, h = out["step_backends"]
    out["daqp_over_highs_speed"] = d["samples_per_s"] / h["samples_per_s"]
    out["active_set_over_daqp_speed"] = a["samples_per_s"] / d["samples_per_s"]
    from ..bench_step import measure_layout

    out["step_latency"] = measure_layout(cfg.step_backend_layout, ("active_set", "daqp"))
    return out
