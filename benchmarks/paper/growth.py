"""The growth study: time and peak memory of the exact penalty allocation as the trajectory
(T up to 100,000) and the layout (up to 6 x 6) grow, each case in a fresh spawned process.

Inside ``mcpm bench paper`` the study runs under a time budget and cases that would not fit
are estimated (:func:`estimate`); :func:`run_growth_benchmark` (``mcpm bench growth``)
measures every case.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import replace

from ..common import (
    Progress,
    Reporter,
    load_problem,
    machine_info,
    maxrss_mb,
    prepare_out_dir,
    run_in_subprocess,
    timed,
    write_summary,
)
from .config import COARSE_SAMPLES, FAST_GAP, GROWTH_GAP_TOL, BenchmarkConfig
from .reports import growth_markdown
from .stages import growth_cases, growth_works

__all__ = ["MEMORY_NOTE", "growth_case", "growth_cases", "run_growth", "estimate",
           "run_growth_benchmark"]

MEMORY_NOTE = ("peak RSS (resource.getrusage ru_maxrss) of a fresh spawned process minus its "
               "value after imports; includes trajectory resampling, inverse dynamics, "
               "null-space split and the solve")
"""How the memory column is measured (quoted in the tables)."""


def growth_case(layout: str, T: int, horizon: str, w: float,
                fast_gap: float = FAST_GAP) -> dict:
    """One growth case, meant to run in a fresh process: build, allocate, time, peak memory.

    One-time costs of a fresh process (numba kernels loaded from their cache or compiled) are
    paid on an 8-sample problem first and reported apart (``warmup_s``). ``fast_gap`` is the
    target gap of the ``fast`` and ``coarse`` horizons.
    """
    from allocator import Settings, allocate

    kw = ({"solver": "ipm", "settings": Settings(gap_tol=GROWTH_GAP_TOL), "progress": False}
          if horizon == "trajectory" else {})
    if horizon == "fast":  # the target-gap mode: coarse problems, stage 1 only
        kw = {"gap": fast_gap}
    hz = "trajectory" if horizon in ("fast", "coarse") else horizon
    t0 = time.perf_counter()
    allocate(load_problem(layout, prefix=8), "penalty", w=w, horizon=hz, **kw)
    t_warm = time.perf_counter() - t0
    base = maxrss_mb()
    prob, t_build = timed(load_problem, layout, T)
    if horizon == "coarse":  # one coarse problem of COARSE_SAMPLES samples, certified
        from allocator.coarse import solve_coarse

        stride = math.ceil(T / COARSE_SAMPLES)
        a, t_solve = timed(solve_coarse, prob, w, stride, Settings(gap_tol=fast_gap))
        a.info["stride"] = stride
    else:
        a, t_solve = timed(allocate, prob, "penalty", w=w, horizon=hz, **kw)
    report = a.trajectory
    if horizon in ("fast", "coarse"):
        its = f"stride {a.info['stride']}: {a.info['iterations']}"
    else:
        its = (None if report is None
               else f"{report.stage1.iterations}+{report.stage2.iterations}")
    return {"layout": layout, "T": T, "horizon": horizon, "n": prob.J.shape[2],
            "build_s": t_build, "solve_s": t_solve, "peak_rss_delta_mb": maxrss_mb() - base,
            "H": a.H, "U": a.U, "V": a.V, "gap": a.gap, "solver": a.solver,
            "gap2": None if report is None else report.stage2.gap,
            "iterations": its,
            "parallel_stages": None if report is None else report.parallel_stages,
            "warmup_s": t_warm}


def estimate(done: dict, horizon: str, T: int, n: int) -> dict | None:
    """Extrapolate a case from the measured case nearest in ``n`` (then in ``T``).

    Time and memory scale like ``T n^2`` for the step horizon and like ``T (n - 4)^3`` /
    ``T (n - 4)^2`` for the banded trajectory IPM (dense per-sample blocks of size
    ``p = n - 4``). The trajectory time grows faster than ``T`` (the IPM's iteration count
    rises with ``T``): when two lengths of the same layout were measured, time is extrapolated
    with the power of ``T`` they show (at least 1).

    Parameters
    ----------
    done : dict
        ``{(horizon, T, n): growth_case result}`` of the measured cases.
    horizon : {"step", "trajectory"}
    T, n : int

    Returns
    -------
    dict or None
        ``solve_s``, ``peak_rss_delta_mb`` and ``estimated_from``; ``None`` if no case of the
        same horizon was measured.
    """
    same = [(k, v) for k, v in done.items() if k[0] == horizon]
    if not same:
        return None
    # the measured case nearest in layout (then in T): the cost is far from linear in n
    (_, T0, n0), r = min(same, key=lambda kv: (abs(math.log(kv[0][2] / n)),
                                               abs(math.log(kv[0][1] / T))))
    p, p0 = max(n - 4, 1), max(n0 - 4, 1)
    if horizon == "step":
        ft = fm = (T / T0) * (n / n0) ** 2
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


def run_growth(cfg: BenchmarkConfig, rep: Reporter, deadline: float,
               on_case: Callable[[dict], None] | None = None) -> dict:
    """Run (or estimate) every growth case of ``cfg`` within ``cfg.growth_budget_s`` and
    ``deadline`` (a ``time.perf_counter()`` value; ``inf`` for none).

    ``on_case``, if given, receives the result so far (as returned) after every case.

    Returns
    -------
    dict
        ``w``, ``cases`` (one entry per case, ``status`` "measured", "not run ..." or
        "not completed ..."), ``budget_s``, ``case_timeout_s`` and ``memory``.
    """
    w = cfg.perf_w
    budget_end = min(time.perf_counter() + cfg.growth_budget_s, deadline)
    done, results = {}, []
    cases = growth_cases(cfg)
    works = growth_works(cfg, cfg.growth_budget_s)
    for layout, T, hz in cases:
        results.append(_run_case(cfg, rep, done, budget_end, layout, T, hz, w,
                                 works[(layout, T, hz)]))
        if on_case is not None:
            on_case(_growth_result(cfg, w, results, len(cases)))
    return _growth_result(cfg, w, results, len(cases))


def _run_case(cfg, rep, done, budget_end, layout, T, hz, w, work: float) -> dict:
    """Run (or estimate) one case, a stage of weight ``work`` of ``rep``; a measured case is
    added to ``done``."""
    M, N = (int(s) for s in layout.split("x"))
    n = 6 * M * N
    est = estimate(done, hz, T, n)
    timeout = min(cfg.growth_case_timeout_s, budget_end - time.perf_counter())
    entry = {"layout": layout, "T": T, "horizon": hz, "n": n, "w": w}
    if timeout < 5:
        entry.update(status="not run (growth budget exhausted)"
                     + (", estimated" if est else ""), **(est or {}))
        rep.skip(1, work)
        return entry
    if est is not None and est["solve_s"] * 1.5 + 3 > timeout:
        entry.update(status=f"not run (estimate exceeds the {timeout:.0f} s left), "
                     "estimated", **est)
        rep.skip(0, work)  # the stage takes no time: its work leaves the total
        rep(f"growth: {layout} T = {T} {hz}: not run (estimated {est['solve_s']:.0f} s)", 0.0)
        return entry
    rep(f"growth: {layout} T = {T} horizon {hz} (timeout {timeout:.0f} s)", work)
    status, res = run_in_subprocess(growth_case, (layout, T, hz, w), timeout)
    if status == "ok":
        entry.update(status="measured", **res)
        done[(hz, T, n)] = res
    elif status == "timeout":
        entry.update(status=f"not completed within {timeout:.0f} s, estimated", **(est or {}))
    else:
        entry.update(status=f"failed: {res[:150]}", **(est or {}))
    return entry


def _growth_result(cfg: BenchmarkConfig, w: float, results: list, total: int) -> dict:
    budget = None if math.isinf(cfg.growth_budget_s) else cfg.growth_budget_s
    return {"w": w, "cases": list(results), "total_cases": total, "budget_s": budget,
            "case_timeout_s": cfg.growth_case_timeout_s, "memory": MEMORY_NOTE}


def run_growth_benchmark(out_dir=None, case_timeout_s: float = 3600.0,
                         progress: Progress = True, config: BenchmarkConfig | None = None
                         ) -> dict:
    """Run the whole growth study, every case measured (``mcpm bench growth``).

    Each case runs in a fresh spawned process. The trajectory cases of 2 x 2 at T = 100,000
    and of 6 x 6 dominate the time; the progress tells each case (off a terminal at most a
    line every few seconds). The tables are written after every case, so an interrupted run
    keeps the cases it finished.

    Parameters
    ----------
    out_dir : path, optional
        Output folder (default ``./mcpm-bench/growth``); ``growth_full.md`` and
        ``growth_full.json`` are written into it.
    case_timeout_s : float [s]
        Timeout of one case.
    progress : bool or callable
        ``True``: timestamped lines on stderr (:class:`benchmarks.common.StageLines`), with
        the case number, the total and an ETA from the expected work of the cases
        (:func:`benchmarks.paper.stages.growth_case_work`); a callable receives each message
        (:class:`benchmarks.common.Reporter`).
    config : BenchmarkConfig, optional
        The cases (``growth_T_layout``, ``growth_T``, ``growth_layouts``, ``perf_w``);
        default :meth:`BenchmarkConfig.full`.

    Returns
    -------
    dict
        ``machine``, ``growth`` (as :func:`run_growth`) and ``wall_time_s``; also written to
        ``growth_full.json``.
    """
    cfg = replace(config or BenchmarkConfig.full(), growth_budget_s=math.inf,
                  growth_case_timeout_s=case_timeout_s)
    out = prepare_out_dir(out_dir, "growth")
    t0 = time.perf_counter()
    machine = machine_info()

    def write(growth: dict) -> dict:
        summary = {"machine": machine, "growth": growth,
                   "wall_time_s": time.perf_counter() - t0}
        write_summary(out, "growth_full", summary, growth_markdown(summary))
        return summary

    works = growth_works(cfg)
    with Reporter(progress, total=len(works), work=sum(works.values())) as rep:
        summary = write(run_growth(cfg, rep, math.inf, on_case=write))
        rep.done(f"done in {summary['wall_time_s']:.1f} s; results in {out}")
    return summary
