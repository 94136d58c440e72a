"""Anchors: the banded IPM against PIQP, HiGHS's IPM and OR-Tools PDLP on the same LP, as the
trajectory and the layout grow.

Usage::

    python -m benchmarks.bench_anchors [--lengths 628 2000 10000] [--layouts 2x2]
        [--solvers ...] [--timeout 600] [--pdlp-time 300] [--out benchmarks/results/anchors]

Stage 1 of the penalty form (the paper trajectory resampled to each length, ``w = 500``),
each case in a fresh process, its peak memory measured:

* the banded IPM (``allocator.stage.solve_stage``, null-space form, certified stop);
* PIQP on the sparse direct form (forces as variables, ``J_t tau_t = b_t`` as equalities),
  columns and rows ordered sample by sample so that its ``sparse_multistage`` KKT solver finds
  the block-tridiagonal structure with the global scalar as an arrow (and, beside it, its
  general ``sparse_ldlt``);
* HiGHS's interpolating IPM on the same direct form, with crossover off and on (presolve on,
  its default thread count);
* OR-Tools PDLP (primal-dual hybrid gradient, default restarts and scaling, 2 threads) on the
  same direct form, forces in units of the force scale, stopped at 1e-8 relative optimality or
  at its time limit, whichever comes first;
* the banded IPM's target-gap mode (``allocate(..., gap=1e-4)``: coarse problems, certified to
  the target gap, stage 1 only).

With several layouts the table states the exponent of the banded IPM's time in the number of
legs ``n`` (least squares on ``log time`` against ``log n`` from 2 x 2 on).

Every solver's answer is certified the same way: its forces are projected onto
``J_t tau_t = b_t`` (least-norm correction per sample), their ``V`` is the upper bound, and the
lower bound is :func:`allocator.bound.trajectory_bound` of the solver's own multipliers (rows
of the equalities, the force rows and the mutation rows; the relative sign of the equality
multipliers is tried both ways, each a valid bound). Writes ``anchors.md`` and
``anchors.json``.
"""

from __future__ import annotations

import argparse
import time

from .common import (
    Reporter,
    case_outcome,
    machine_info,
    prepare_out_dir,
    run_in_subprocess,
    write_summary,
)

__all__ = ["LAYOUTS", "LAYOUT_SOLVERS", "SOLVERS", "TARGET_GAP", "anchor_case", "run",
           "time_exponent"]

W = 500.0
TARGET_GAP = 1e-4
"""Target of the ``banded-ipm-gap`` case."""
SOLVERS = ("banded-ipm", "banded-ipm-gap", "piqp-multistage", "piqp-ldlt", "highs-ipm",
           "highs-ipm-crossover", "pdlp")
LAYOUTS = ("1x2", "2x2", "3x3", "4x4", "6x6")
"""The layouts of ``mcpm bench layouts``."""
LAYOUT_SOLVERS = ("banded-ipm", "banded-ipm-gap", "piqp-ldlt", "pdlp")
"""The solvers of ``mcpm bench layouts`` (HiGHS's IPM and PIQP's multistage solver are too slow
beyond 2 x 2 to be worth their time limit)."""


def _problem(T: int, layout: str = "2x2"):
    from allocator import AllocationProblem
    from dynamics import inverse_dynamics, paper_model, paper_trajectory

    traj = paper_trajectory() if T == 628 else paper_trajectory().resample(T)
    d = inverse_dynamics(paper_model(layout), traj)
    return AllocationProblem(d.J, d.b)


def _certify(problem, F, y, force_duals, mutation_duals):
    """Certified gap of forces ``F`` (T, n) [N] with multipliers from a direct-form solve."""
    import numpy as np

    from allocator.bound import Multipliers, trajectory_bound
    from allocator.coarse import interpolate_forces
    from allocator.metrics import penalty_values

    T = problem.n_samples
    F = interpolate_forces(problem, np.arange(T), F)  # only the projection onto J F = b
    V = float(penalty_values(F, W).max())
    lb = -np.inf
    if force_duals is not None:
        # the solver's own dynamics multipliers (either sign convention), and the ones that fit
        # the force and mutation multipliers best (least squares): every choice is a valid bound
        for dyn in ((None,) if y is None else (y, -y, None)):
            mult = Multipliers(force_duals, mutation_duals, dynamics=dyn)
            lb = max(lb, trajectory_bound(problem, "penalty", mult, w=W, price=V))
    return V, lb, (V - lb) / V


def _direct_parts(lp, T, n):
    """Column and row orders by sample, and the row blocks of the direct penalty LP."""
    import numpy as np

    nt = T * n
    stage_of_col = np.empty(lp.c.size, dtype=int)
    stage_of_col[:nt] = np.repeat(np.arange(T), n)
    stage_of_col[nt:nt + T] = np.arange(T)
    stage_of_col[nt + T:nt + 2 * T] = np.arange(T)
    stage_of_col[-1] = T  # the global scalar last (the arrow)
    cols = np.argsort(stage_of_col, kind="stable")
    A = lp.A_ub.tocsr()
    row_stage = np.array([stage_of_col[A.indices[A.indptr[i]:A.indptr[i + 1]]].max()
                          if A.indptr[i + 1] > A.indptr[i] else 0 for i in range(A.shape[0])])
    # the coupling rows h_t + v_t - s <= 0 touch s: order them by their sample instead
    coupling = slice(A.shape[0] - T, A.shape[0])
    row_stage[coupling] = np.arange(T)
    rows = np.argsort(row_stage, kind="stable")
    return cols, rows


def _split_duals(lam, T, n):
    """Force-row and mutation-row weights (T, n) from the inequality duals (original order)."""
    import numpy as np

    nt = T * n
    a = (lam[:nt] - lam[nt:2 * nt]).reshape(T, n)
    m = (T - 1) * n
    beta = np.zeros((T, n))
    beta[1:] = (lam[2 * nt:2 * nt + m] - lam[2 * nt + m:2 * nt + 2 * m]).reshape(T - 1, n)
    return a, beta


def anchor_case(T: int, solver: str, layout: str = "2x2", pdlp_time_s: float = 300.0) -> dict:
    """One solve in a fresh process: time, iterations, certified gap, peak memory."""
    from .common import maxrss_mb

    base = maxrss_mb()
    res = _anchor_case(T, solver, layout, pdlp_time_s)
    return {"layout": layout, "n": 6 * _modules(layout), **res,
            "peak_rss_delta_mb": maxrss_mb() - base}


def _modules(layout: str) -> int:
    from dynamics.model import parse_layout

    M, N = parse_layout(layout)
    return M * N


def _anchor_case(T: int, solver: str, layout: str, pdlp_time_s: float) -> dict:
    import numpy as np

    from allocator import Settings

    problem = _problem(T, layout)
    n = problem.n_forces
    fs = problem.force_scale
    if solver == "banded-ipm-gap":
        from allocator import AllocationProblem, allocate

        allocate(AllocationProblem(problem.J[:8], problem.b[:8]), "penalty", w=W,
                 horizon="trajectory", gap=TARGET_GAP)  # kernels loaded, not timed
        t0 = time.perf_counter()
        a = allocate(problem, "penalty", w=W, horizon="trajectory", gap=TARGET_GAP)
        elapsed = time.perf_counter() - t0
        return {"T": T, "solver": solver, "time_s": elapsed,
                "iterations": f"stride {a.info['stride']}: {a.info['iterations']}",
                "V": a.V, "bound": a.V * (1 - a.gap), "gap": a.gap, "status": "certified"}
    if solver == "banded-ipm":
        from allocator import AllocationProblem
        from allocator.stage import TrajectoryObjective, solve_stage

        # the compiled kernels load once per process: on 8 samples first, not timed
        solve_stage(AllocationProblem(problem.J[:8], problem.b[:8]),
                    TrajectoryObjective("penalty", W), 1, "ipm", Settings())
        t0 = time.perf_counter()
        res = solve_stage(problem, TrajectoryObjective("penalty", W), 1, "ipm", Settings())
        elapsed = time.perf_counter() - t0
        V = float(TrajectoryObjective("penalty", W).values(res.forces).max())
        lb = res.lower_bound()
        return {"T": T, "solver": solver, "time_s": elapsed, "iterations": res.iterations,
                "V": V, "bound": lb, "gap": (V - lb) / V, "status": res.status.value}
    from allocator.formulations.direct import build_direct_trajectory

    lp = build_direct_trajectory(problem, "penalty", w=W, stage=1)
    cols, rows = _direct_parts(lp, T, n)
    inv_cols = np.empty_like(cols)
    inv_cols[cols] = np.arange(cols.size)
    if solver.startswith("piqp"):
        import piqp
        import scipy.sparse as sp

        N = lp.c.size
        s = piqp.SparseSolver()
        s.settings.kkt_solver = (piqp.KKTSolver.sparse_multistage if solver.endswith("multistage")
                                 else piqp.KKTSolver.sparse_ldlt)
        s.settings.eps_abs = 1e-9
        s.settings.eps_rel = 1e-10
        s.settings.max_iter = 500
        G = lp.A_ub.tocsr()[rows][:, cols].tocsc()
        A = lp.A_eq.tocsc()[:, cols]
        t0 = time.perf_counter()
        s.setup(sp.csc_matrix((N, N)), lp.c[cols], A, lp.b_eq, G, None, lp.b_ub[rows],
                lp.lb[cols], lp.ub[cols])
        status = s.solve()
        elapsed = time.perf_counter() - t0
        x = np.asarray(s.result.x)[inv_cols]
        z = np.empty(rows.size)
        z[rows] = np.asarray(s.result.z_u) - np.asarray(s.result.z_l)
        y = np.asarray(s.result.y).reshape(T, 6)
        its = int(s.result.info.iter)
        status = str(status)
    elif solver == "pdlp":
        x, y, z, its, status, elapsed = _pdlp(lp, pdlp_time_s)
    else:
        import highspy

        h = highspy.Highs()
        h.setOptionValue("output_flag", False)
        h.setOptionValue("solver", "ipm")
        h.setOptionValue("run_crossover", "on" if solver.endswith("crossover") else "off")
        h.setOptionValue("ipm_optimality_tolerance", 1e-10)
        h.setOptionValue("primal_feasibility_tolerance", 1e-10)
        h.setOptionValue("dual_feasibility_tolerance", 1e-10)
        import scipy.sparse as sp

        M = sp.vstack([lp.A_eq, lp.A_ub]).tocsr()[:, cols].tocsr()
        inf = highspy.kHighsInf
        lo = np.r_[lp.b_eq, np.full(lp.b_ub.size, -inf)]
        hi = np.r_[lp.b_eq, lp.b_ub]
        model = highspy.HighsLp()
        model.num_col_, model.num_row_ = M.shape[1], M.shape[0]
        model.col_cost_ = lp.c[cols]
        model.col_lower_ = np.where(np.isfinite(lp.lb[cols]), lp.lb[cols], -inf)
        model.col_upper_ = np.where(np.isfinite(lp.ub[cols]), lp.ub[cols], inf)
        model.row_lower_, model.row_upper_ = lo, hi
        model.a_matrix_.format_ = highspy.MatrixFormat.kRowwise
        model.a_matrix_.start_ = M.indptr
        model.a_matrix_.index_ = M.indices
        model.a_matrix_.value_ = M.data
        h.passModel(model)
        t0 = time.perf_counter()
        h.run()
        elapsed = time.perf_counter() - t0
        sol = h.getSolution()
        x = np.asarray(sol.col_value)[inv_cols]
        rd = np.asarray(sol.row_dual)
        y = rd[:6 * T].reshape(T, 6)
        z = -rd[6 * T:]
        info = h.getInfo()
        its = int(info.ipm_iteration_count)
        status = h.modelStatusToString(h.getModelStatus())
    F = x[:T * n].reshape(T, n) * fs
    a, beta = _split_duals(z, T, n)
    V, lb, gap = _certify(problem, F, y, a, beta)
    return {"T": T, "solver": solver, "time_s": elapsed, "iterations": its, "V": V,
            "bound": lb, "gap": gap, "status": status}


def _pdlp(lp, time_limit_s: float):
    """Stage 1 by OR-Tools PDLP: ``(x, y, z, iterations, status, seconds)`` with ``y`` the
    equality multipliers ``(T, 6)`` and ``z >= 0`` those of the ``A_ub`` rows."""
    import numpy as np
    import scipy.sparse as sp
    from ortools.pdlp import solve_log_pb2, solvers_pb2
    from ortools.pdlp.python import pdlp

    qp = pdlp.QuadraticProgram()
    qp.objective_vector = lp.c
    qp.constraint_matrix = sp.vstack([lp.A_eq, lp.A_ub]).tocsc()
    qp.constraint_lower_bounds = np.r_[lp.b_eq, np.full(lp.b_ub.size, -np.inf)]
    qp.constraint_upper_bounds = np.r_[lp.b_eq, lp.b_ub]
    qp.variable_lower_bounds = lp.lb
    qp.variable_upper_bounds = lp.ub
    params = solvers_pb2.PrimalDualHybridGradientParams()
    crit = params.termination_criteria.simple_optimality_criteria
    crit.eps_optimal_relative = 1e-8
    crit.eps_optimal_absolute = 1e-8
    params.termination_criteria.time_sec_limit = float(time_limit_s)
    params.num_threads = 2
    params.verbosity_level = 0
    t0 = time.perf_counter()
    result = pdlp.primal_dual_hybrid_gradient(qp, params)
    elapsed = time.perf_counter() - t0
    log = result.solve_log
    if isinstance(log, bytes | str):
        log = solve_log_pb2.SolveLog.FromString(log)
    status = solve_log_pb2.TerminationReason.Name(log.termination_reason)
    dual = np.asarray(result.dual_solution)
    m_eq = lp.b_eq.size
    # PDLP's Lagrangian is c^T x - y^T A x: an active upper side has y <= 0
    return (np.asarray(result.primal_solution), dual[:m_eq].reshape(-1, 6),
            np.maximum(-dual[m_eq:], 0.0), int(log.iteration_count), status, elapsed)


def run(lengths=(628, 2000, 10000), timeout: float = 600.0, out_dir=None,
        progress=True, layouts=("2x2",), solvers=SOLVERS, pdlp_time_s: float = 300.0,
        suite: str = "anchors") -> dict:
    """Every (layout, length, solver) case in a fresh process; ``anchors.md`` and
    ``anchors.json`` after every case (default folder ``./mcpm-bench/<suite>``)."""
    out = prepare_out_dir(out_dir, suite)
    cases = [(L, T, s) for L in layouts for T in lengths for s in solvers]
    results = []
    with Reporter(progress, total=len(cases)) as rep:
        for L, T, s in cases:
            rep(f"anchors: {L}, T = {T}, {s}")
            status, res = run_in_subprocess(anchor_case, (T, s, L, pdlp_time_s), timeout)
            results.append(case_outcome(status, res, timeout, T=T, solver=s, layout=L,
                                        n=6 * _modules(L)))
            summary = {"machine": machine_info(), "w": W, "pdlp_time_s": pdlp_time_s,
                       "cases": results}
            write_summary(out, "anchors", summary, _markdown(summary))
        rep.done(f"results in {out}")
    return summary


def _fit_points(cases: list, solver: str, T: int) -> list:
    return [(c["n"], c["time_s"], c.get("layout")) for c in cases if c.get("solver") == solver
            and c.get("T") == T and c.get("time_s") and c.get("n", 0) >= 24]


def time_exponent(cases: list, solver: str = "banded-ipm", T: int = 628) -> float | None:
    """Least-squares slope of ``log time`` against ``log n`` over the measured layouts of
    ``solver`` at length ``T`` with at least 24 legs (``None`` with fewer than two)."""
    import numpy as np

    pts = _fit_points(cases, solver, T)
    if len({n for n, _, _ in pts}) < 2:
        return None
    x, y = np.log([p[0] for p in pts]), np.log([p[1] for p in pts])
    return float(np.polyfit(x, y, 1)[0])


def _markdown(summary: dict) -> str:
    from .common import machine_markdown

    rows = ["# Anchors: the trajectory LP by the banded IPM, PIQP, HiGHS and PDLP", ""]
    rows += machine_markdown(summary["machine"])
    rows += ["", "Stage 1 of the penalty form, w = 500, the paper trajectory resampled to T "
             "samples. Gap: certified the same way for every solver (forces projected onto "
             "J_t tau_t = b_t; bound from the solver's own multipliers by "
             "`allocator.bound.trajectory_bound`); banded-ipm-gap is the target-gap mode at "
             f"{TARGET_GAP:g}. PDLP's time limit: {summary.get('pdlp_time_s', 300):g} s. "
             "Memory: peak RSS of the case's fresh process minus its value before the problem "
             "is built. Commands: `python -m benchmarks.bench_anchors --lengths 628 2000 --timeout "
             "300 --solvers banded-ipm piqp-multistage piqp-ldlt highs-ipm highs-ipm-crossover "
             "--out benchmarks/results/anchors` (lengths); `mcpm bench layouts --out "
             "benchmarks/results/anchors/layouts` (layouts; the same as `python -m "
             "benchmarks.bench_anchors --lengths 628 --layouts 1x2 2x2 3x3 4x4 6x6 --solvers "
             "banded-ipm banded-ipm-gap piqp-ldlt pdlp --pdlp-time 120 --timeout 900`).", "",
             "| layout | n | T | solver | time [s] | time / banded IPM | iterations | V [N] | "
             "certified gap | peak memory [MB] | status |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    ref = {(c.get("layout", "2x2"), c["T"]): c.get("time_s") for c in summary["cases"]
           if c["solver"] == "banded-ipm"}
    for c in summary["cases"]:
        t = c.get("time_s")
        key = (c.get("layout", "2x2"), c["T"])
        stopped = "TIME_LIMIT" in str(c.get("status")) or "MAX_ITER" in str(c.get("status"))
        ratio = ("n/a (stopped)" if stopped else
                 f"{t / ref[key]:.2f}x" if t is not None and ref.get(key) else "n/a")
        mem = c.get("peak_rss_delta_mb")
        rows.append(f"| {key[0]} | {c.get('n', 'n/a')} | {c['T']} | {c['solver']} | "
                    f"{'n/a' if t is None else f'{t:.2f}'} | {ratio} | "
                    f"{c.get('iterations', 'n/a')} | "
                    f"{'n/a' if c.get('V') is None else format(c['V'], '.4f')} | "
                    f"{'n/a' if c.get('gap') is None else format(c['gap'], '.1e')} | "
                    f"{'n/a' if mem is None else f'{mem:.0f}'} | {c['status']} |")
    for T in sorted({c["T"] for c in summary["cases"]}):
        for solver in ("banded-ipm", "banded-ipm-gap"):
            e = time_exponent(summary["cases"], solver, T)
            if e is not None:
                used = ", ".join(p[2] for p in _fit_points(summary["cases"], solver, T))
                rows += ["", f"Exponent of the {solver} time in n (T = {T}; fitted on {used}): "
                         f"{e:.2f}."]
    return "\n".join(rows + [""]) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--lengths", type=int, nargs="+", default=[628, 2000, 10000])
    ap.add_argument("--layouts", nargs="+", default=["2x2"])
    ap.add_argument("--solvers", nargs="+", default=list(SOLVERS), choices=SOLVERS)
    ap.add_argument("--timeout", type=float, default=600.0)
    ap.add_argument("--pdlp-time", type=float, default=300.0)
    ap.add_argument("--out", default=None)
    a = ap.parse_args()
    run(tuple(a.lengths), a.timeout, a.out, layouts=tuple(a.layouts), solvers=tuple(a.solvers),
        pdlp_time_s=a.pdlp_time)


if __name__ == "__main__":
    main()
