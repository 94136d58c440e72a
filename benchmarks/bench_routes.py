"""Routes for large layouts: the leg-space factor of the normal matrix against the banded IPM's
block Cholesky, on the same interior-point iterates.

Usage::

    python -m benchmarks.bench_routes [--layouts 2x2 4x4] [--samples 628]
        [--timing-layout 6x6] [--out benchmarks/results/routes]

Stage 1 of the penalty form (paper trajectory, ``w = 500``) is solved by the banded IPM with
its own factor (:class:`~allocator.backends.banded_ipm.block_cholesky.BlockFactor`). At every
factorisation the leg-space factor (:mod:`benchmarks.leg_recursion`) is built from the same
weights ``D``; both are timed and both solve the same seeded right-hand side, whose relative
residual ``|A^T D A dz - r| / |r|`` (products by the IPM's own operator) says how accurate each
factor is. The IPM's path is the block factor's, so the two are compared on identical systems.
The timing layout (6 x 6 by default) runs the first few iterations only, for the cost of one
factorisation at that size. Writes ``routes.md`` and ``routes.json``.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from .common import Reporter, machine_info, machine_markdown, prepare_out_dir, write_summary

__all__ = ["ACCURATE", "compare_factors", "run", "ties", "vertex_distance"]

W = 500.0
ACCURATE = 1e-6
"""A factor whose relative residual is at most this counts as accurate in the summary."""


def _slp(layout: str, T: int):
    from allocator import AllocationProblem
    from allocator.formulations.staged import build_penalty_trajectory
    from dynamics import inverse_dynamics, paper_model, paper_trajectory

    traj = paper_trajectory() if T == 628 else paper_trajectory().resample(T)
    d = inverse_dynamics(paper_model(layout), traj)
    return build_penalty_trajectory(AllocationProblem(d.J, d.b), W)


def compare_factors(layout: str, T: int, max_iter: int | None = None) -> dict:
    """Solve stage 1 with the block factor, building and testing the leg-space factor beside it
    at every factorisation."""
    from allocator.backends.banded_ipm import leg_kernels, solve_staged
    from allocator.ipm_options import IPMOptions

    from .leg_recursion import LegRecursionFactor, complement_basis

    slp = _slp(layout, T)
    rows = []
    rng = np.random.default_rng(0)
    original = leg_kernels.LegKernelOperator.factor

    def factor(op, D, reg=1e-13):
        t0 = time.perf_counter()
        block = original(op, D, reg)
        t1 = time.perf_counter()
        if not hasattr(op, "_complement"):
            op._complement = complement_basis(op.C1)
        t2 = time.perf_counter()
        try:
            leg = LegRecursionFactor(op, op._complement, D, reg)
            err = None
        except Exception as exc:  # noqa: BLE001 - recorded as the row's outcome
            leg, err = None, f"{type(exc).__name__}: {exc}"
        t3 = time.perf_counter()
        ry = rng.standard_normal((op.T, op.p))
        rs = 1.0

        def residual(f):
            with np.errstate(all="ignore"):  # a singular last iterate gives inf, reported
                dy, ds = f.solve(ry, rs)
                My, Ms = op.apply_t(D * op.apply(dy, ds))
                e = float(max(np.max(np.abs(My - ry)), abs(Ms - rs)) / np.max(np.abs(ry)))
            return e if np.isfinite(e) else float("inf")

        rows.append({"reg": float(reg), "D_max": float(D.max()), "D_min": float(D.min()),
                     "block_s": t1 - t0, "leg_s": t3 - t2,
                     "block_residual": residual(block),
                     "leg_residual": None if leg is None else residual(leg), "leg_error": err})
        return block

    # compile both factors outside the timed loop
    small = _slp(layout, 8)
    from allocator.backends.banded_ipm.leg_kernels import LegKernelOperator

    op = LegKernelOperator(small)
    LegRecursionFactor(op, complement_basis(op.C1), np.ones((op.T, op.r)))
    options = IPMOptions() if max_iter is None else IPMOptions(max_iter=max_iter)
    leg_kernels.LegKernelOperator.factor = factor
    try:
        t0 = time.perf_counter()
        with np.errstate(all="ignore"):  # an iteration cap can stop on a singular end game
            sol = solve_staged(slp, options)
        elapsed = time.perf_counter() - t0
    finally:
        leg_kernels.LegKernelOperator.factor = original
    n = slp.legs.basis.shape[1]
    # the iterates' factorisations (the start and the end game's projections use other reg)
    rows = [r for r in rows if r["reg"] == options.factor_reg]
    return {"layout": layout, "n": n, "T": T, "iterations": sol.iterations,
            "status": str(sol.status), "solve_s": elapsed, "rows": rows}


def ties(F: np.ndarray, rel: float = 1e-6) -> np.ndarray:
    """Which epigraph row each leg sits on, per sample: ``+-1`` at ``+-H_t``, ``+-2`` on a
    mutation row ``tau_tk - tau_(t-1)k = +-U_t`` (and not at ``H_t``), 0 on neither; ``F`` is
    ``(T, n)`` [N], ``rel`` the tolerance relative to the peak force."""
    tol = rel * float(np.max(np.abs(F)))
    H = np.max(np.abs(F), axis=1, keepdims=True)
    out = np.where(np.abs(F) >= H - tol, np.sign(F), 0.0)
    dF = np.zeros_like(F)
    dF[1:] = F[1:] - F[:-1]
    U = np.max(np.abs(dF), axis=1, keepdims=True)
    on_u = (np.abs(dF) >= U - tol) & (U > tol) & (out == 0)
    out[on_u] = 2.0 * np.sign(dF[on_u])
    return out.astype(int)


def vertex_distance(layout: str, T: int) -> dict:
    """How far the step horizon's vertex is from the whole-trajectory optimum (both stages):
    the leg-samples whose epigraph row differs, and the free legs per sample of each."""
    from allocator import AllocationProblem, allocate
    from dynamics import inverse_dynamics, paper_model, paper_trajectory

    traj = paper_trajectory() if T == 628 else paper_trajectory().resample(T)
    d = inverse_dynamics(paper_model(layout), traj)
    problem = AllocationProblem(d.J, d.b)
    step = allocate(problem, "penalty", w=W, horizon="step")
    best = allocate(problem, "penalty", w=W, horizon="trajectory", progress=False)
    a, b = ties(step.forces), ties(best.forces)
    free_a, free_b = (a == 0).sum(axis=1), (b == 0).sum(axis=1)
    return {"layout": layout, "n": problem.n_forces, "T": T,
            "differ": int((a != b).sum()), "leg_samples": int(a.size),
            "free_step_median": float(np.median(free_a)),
            "free_opt_median": float(np.median(free_b)), "free_opt_max": int(free_b.max()),
            "V_step": step.V, "V_opt": best.V}


def _summary_row(case: dict) -> str:
    rows = case["rows"]
    block = np.median([r["block_s"] for r in rows])
    leg = np.median([r["leg_s"] for r in rows])
    acc = [r for r in rows if r["leg_residual"] is not None and r["leg_residual"] <= ACCURATE]
    reach = max((r["D_max"] for r in acc), default=float("nan"))
    built = [r["leg_residual"] for r in rows if r["leg_residual"] is not None]
    failed = len(rows) - len(built)
    worst = f"{max(built):.1e}" if built else "n/a"
    return (f"| {case['layout']} | {case['n']} | {case['T']} | {len(rows)} | {block:.4f} | "
            f"{leg:.4f} | {block / leg:.1f}x | {len(acc)} of {len(rows)} | {reach:.1e} | "
            f"{max(r['block_residual'] for r in rows):.1e} | {worst} | {failed} |")


def _markdown(summary: dict) -> str:
    out = ["# Routes: the leg-space factor against the block Cholesky", ""]
    out += machine_markdown(summary["machine"])
    out += ["Stage 1 of the penalty form, paper trajectory, w = 500. At every factorisation of "
            "the banded IPM both factors are built from the same weights D and solve the same "
            "seeded right-hand side; residual = |A^T D A dz - r| / |r|. Accurate: residual at "
            f"most {ACCURATE:g}. The timing layout runs the first iterations only. Command: "
            "`python -m benchmarks.bench_routes --out benchmarks/results/routes`.", "",
            "| layout | n | T | factorisations | block factor [s] (median) | leg factor [s] "
            "(median) | ratio | leg factor accurate | largest D where accurate | worst block "
            "residual | worst leg residual | leg factor not built |",
            "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    out += [_summary_row(c) for c in summary["cases"]]
    if summary.get("vertices"):
        out += ["", "From the step horizon's vertex to the whole-trajectory optimum (both stages): "
                "the leg-samples whose epigraph row differs (+-H_t, a mutation row at +-U_t, or "
                "neither; tolerance 1e-6 of the peak force; a tighter tolerance counts a few more "
                "ties as free). A pivot of an active-set method started there changes at most "
                "two of them, so it needs at least half that many pivots. And the free legs per "
                "sample:", "",
                "| layout | n | T | rows that differ | of leg-samples | free legs, step (median) "
                "| free legs, optimum (median / max) | V step [N] | V optimum [N] |",
                "|---|---|---|---|---|---|---|---|---|"]
        for v in summary["vertices"]:
            out.append(f"| {v['layout']} | {v['n']} | {v['T']} | {v['differ']} | "
                       f"{v['differ'] / v['leg_samples']:.1%} | {v['free_step_median']:.0f} | "
                       f"{v['free_opt_median']:.0f} / {v['free_opt_max']} | {v['V_step']:.2f} | "
                       f"{v['V_opt']:.2f} |")
    detail = summary["cases"][min(summary.get("detail", 0), len(summary["cases"]) - 1)]
    out += ["", f"Every factorisation of {detail['layout']} (T = {detail['T']}, "
            f"{detail['iterations']} iterations):", "",
            "| # | max D | block residual | leg residual |", "|---|---|---|---|"]
    for i, r in enumerate(detail["rows"]):
        leg = r["leg_error"] if r["leg_residual"] is None else f"{r['leg_residual']:.1e}"
        out.append(f"| {i} | {r['D_max']:.1e} | {r['block_residual']:.1e} | {leg} |")
    return "\n".join(out + [""]) + "\n"


def run(layouts=("2x2", "4x4"), T: int = 628, timing_layout: str | None = "6x6",
        timing_iterations: int = 4, out_dir=None, progress=True) -> dict:
    """The factor comparison on each layout (and the first ``timing_iterations`` of
    ``timing_layout``), then the vertex distance of each layout; ``routes.md`` and
    ``routes.json`` after every case (default folder ``./mcpm-bench/routes``)."""
    out = prepare_out_dir(out_dir, "routes")
    plan = [(L, T, None) for L in layouts]
    if timing_layout:
        plan.append((timing_layout, T, timing_iterations))
    cases, vertices = [], []
    with Reporter(progress, total=len(plan) + len(layouts)) as rep:
        for L, n_samples, it in plan:
            rep(f"routes: {L}, T = {n_samples}" + ("" if it is None else f", {it} iterations"))
            cases.append(compare_factors(L, n_samples, it))
            summary = {"machine": machine_info(), "w": W, "cases": cases,
                       "detail": len(layouts) - 1, "vertices": vertices}
            write_summary(out, "routes", summary, _markdown(summary))
        for L in layouts:
            rep(f"routes: {L}, vertex distance")
            vertices.append(vertex_distance(L, T))
            write_summary(out, "routes", summary, _markdown(summary))
        rep.done(f"results in {out}")
    return summary


def main() -> None:
    """``python -m benchmarks.bench_routes``."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--layouts", nargs="+", default=["2x2", "4x4"])
    ap.add_argument("--samples", type=int, default=628)
    ap.add_argument("--timing-layout", default="6x6")
    ap.add_argument("--timing-iterations", type=int, default=4)
    ap.add_argument("--out", default=None)
    a = ap.parse_args()
    run(tuple(a.layouts), a.samples, a.timing_layout or None, a.timing_iterations, a.out)


if __name__ == "__main__":
    main()
