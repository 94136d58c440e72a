"""Whole-trajectory LPs: banded interior-point method vs Clarabel on the same instance.

Usage::

    python -m benchmarks.bench_trajectory_lp [--w 500] [--quick] [--threads 1]
        [--sweep-T 628,2000,10000,100000] [--sweep-n 24,54,120,216] [--clarabel-max-T 2000]

Prints, for both stages of the penalty form: solve times, iterations, objectives [N] and
relative gaps; writes no files. The first case is the paper's 2x2 model (synthetic data
shaped like it if the dynamics cannot be computed); the sweeps use seeded synthetic problems
(:func:`allocator.synthetic.synthetic_problem`: forces ~1e3 N, weight ~1e4 N). ``--threads``
sets the BLAS thread count before numpy loads (the IPM's BLAS calls are small; one thread is
fastest on a busy 2-core machine).
"""

from __future__ import annotations

import argparse
import os
import time


def _parse() -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--w", type=float, default=500.0)
    ap.add_argument("--tol", type=float, default=1e-8, help="IPM tolerance")
    ap.add_argument("--quick", action="store_true", help="small sweeps only")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--sweep-T", default="628,2000,10000,100000")
    ap.add_argument("--sweep-n", default="24,54,120,216")
    ap.add_argument("--n-T", type=int, default=60, help="T of the n sweep")
    ap.add_argument("--clarabel-max-T", type=int, default=2000)
    ap.add_argument("--clarabel-max-n", type=int, default=54)
    return ap.parse_args()


ARGS = _parse() if __name__ == "__main__" else None
if ARGS is not None:
    for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, str(ARGS.threads))

import clarabel  # noqa: E402
import numpy as np  # noqa: E402
import scipy.sparse as sp  # noqa: E402

from allocator.backends.banded_ipm import solve_staged  # noqa: E402
from allocator.formulations.staged import build_penalty_trajectory, staged_forces  # noqa: E402
from allocator.metrics import penalty_values  # noqa: E402
from allocator.problem import AllocationProblem  # noqa: E402
from allocator.settings import Settings  # noqa: E402
from allocator.synthetic import synthetic_problem  # noqa: E402


def paper_problem() -> tuple[AllocationProblem, str]:
    try:
        from dynamics import inverse_dynamics, paper_model, paper_trajectory

        inv = inverse_dynamics(paper_model("2x2"), paper_trajectory())
        return AllocationProblem(inv.J, inv.b), "paper 2x2 (inverse_dynamics)"
    except Exception as err:  # noqa: BLE001 - any failure means: fall back to synthetic data
        label = f"synthetic T=628 n=24 (paper data unavailable: {err!r:.60})"
        return synthetic_problem(628, 24), label


def clarabel_solve(slp, tol: float = 1e-8):
    lp = slp.to_linear_program()
    P = sp.csc_matrix((lp.n_variables, lp.n_variables))
    st = clarabel.DefaultSettings()
    st.verbose = False
    st.tol_gap_abs = st.tol_gap_rel = st.tol_feas = tol
    t0 = time.perf_counter()
    sol = clarabel.DefaultSolver(
        P, lp.c, lp.A_ub, lp.b_ub, [clarabel.NonnegativeConeT(lp.A_ub.shape[0])], st
    ).solve()
    elapsed = time.perf_counter() - t0
    sc = lp.objective_scale
    p, d = sol.obj_val * sc, sol.obj_val_dual * sc
    return {
        "time": elapsed,
        "it": sol.iterations,
        "obj": p,
        "gap": (p - d) / max(abs(p), 1e-300),
        "status": str(sol.status),
        "z": np.asarray(sol.x),
    }


def ipm_solve(slp, tol: float):
    options = Settings().ipm_options(slp.n_samples).replace(tol=tol)
    sol = solve_staged(slp, options)
    return {
        "time": sol.solve_time,
        "it": sol.iterations,
        "obj": sol.objective,
        "gap": sol.relative_gap,
        "status": sol.status.value + ("" if sol.certified else "*"),
        "y": sol.y,
    }


def row(label: str, r: dict) -> str:
    return (
        f"  {label:<9} {r['time']:8.3f} s  {r['it']:4d} it  obj {r['obj']:.10e} N  "
        f"gap {r['gap']:+.1e}  {r['status']}"
    )


def two_stages(problem: AllocationProblem, w: float, tol: float, with_clarabel: bool):
    """Both stages with the IPM (stage-2 cap from the IPM's stage-1 forces) and Clarabel."""
    out = {}
    slp1 = build_penalty_trajectory(problem, w)
    r1 = ipm_solve(slp1, tol)
    V1 = penalty_values(staged_forces(problem, slp1, r1["y"]), w).max()
    slp2 = build_penalty_trajectory(problem, w, stage=2, cap=V1 * (1 + 1e-8))
    r2 = ipm_solve(slp2, tol)
    out["ipm"] = (r1, r2)
    if with_clarabel:
        out["clarabel"] = (clarabel_solve(slp1), clarabel_solve(slp2))
    return out


def report(title: str, res: dict) -> None:
    print(title)
    for stage in (0, 1):
        print(f" stage {stage + 1}")
        for name, pair in res.items():
            print(row(name, pair[stage]))
    tot = {name: pair[0]["time"] + pair[1]["time"] for name, pair in res.items()}
    print("  total: " + ", ".join(f"{k} {v:.3f} s" for k, v in tot.items()))


def main() -> None:
    args = ARGS
    print(
        f"BLAS threads: {os.environ.get('OPENBLAS_NUM_THREADS')}  w = {args.w}  "
        f"IPM tol = {args.tol}  (* = dual bound not certified by projection)"
    )
    problem, label = paper_problem()
    report(
        f"== {label}: T={problem.n_samples} n={problem.n_forces}",
        two_stages(problem, args.w, args.tol, with_clarabel=True),
    )
    Ts = [int(x) for x in args.sweep_T.split(",") if x]
    ns = [int(x) for x in args.sweep_n.split(",") if x]
    if args.quick:
        Ts, ns = [t for t in Ts if t <= 2000], [n for n in ns if n <= 54]
    print("\n== growth in T (synthetic, n = 24)")
    for T in Ts:
        problem = synthetic_problem(T, 24)
        res = two_stages(problem, args.w, args.tol, T <= args.clarabel_max_T)
        report(f"-- T = {T}", res)
    print(f"\n== growth in n (synthetic, T = {args.n_T})")
    for n in ns:
        problem = synthetic_problem(args.n_T, n)
        res = two_stages(problem, args.w, args.tol, n <= args.clarabel_max_n)
        report(f"-- n = {n}", res)


if __name__ == "__main__":
    main()
