"""Benchmark: PSO for the step-horizon penalty allocation, own minimiser vs pyswarms / pymoo.

For each case (paper layouts 1x2 and 2x2 on the paper's trajectory, Eq. 27) and each
penalty coefficient ``w``, every optimiser allocates the forces sample by sample (horizon
``step``). Quality is measured against the exact per-sample optimum: at every sample the
small LP

    min_{x, h, u}  h + w u   s.t.  |C2 + C1 x| <= h,  |C2 + C1 x - tau_prev| <= u

is solved with HiGHS with ``tau_prev`` the optimiser's *own* previous forces, so the gap
``V_t(PSO) - V_t*`` is >= 0 and measures that sample's optimisation alone. The exact
step sequence (each sample optimal given its own exact predecessor) gives the reference
``H, U, V`` of the trajectory.

If the paper dynamics cannot be computed, a case falls back to a seeded synthetic problem of
the same size (:func:`allocator.synthetic.synthetic_problem`); the table's ``data`` column says
which was used.

Run ``python -m benchmarks.bench_pso [--samples N] [--w 0,500] [--cases 1x2,2x2] [--out DIR]``;
writes ``pso_comparison.md`` into the output folder (default ``./mcpm-bench/pso``) and prints
it. The pyswarms and pymoo rows need those packages (``--methods own`` runs without them).
"""

from __future__ import annotations

import argparse
import logging
import sys
import time
from dataclasses import dataclass, replace

import numpy as np
from scipy.optimize import linprog

from allocator.metrics import mutation, peak_force
from allocator.problem import AllocationProblem
from allocator.pso import PSOOptions, _sample_box, pso_penalty_step, step_objective
from allocator.synthetic import synthetic_problem
from benchmarks.common import prepare_out_dir

OUT_FILE = "pso_comparison.md"
PAPER_SAMPLES = 628


# ------------------------------------------------------------------------------- cases
def load_case(layout: str) -> tuple[AllocationProblem, str]:
    """The paper case ``layout`` if the dynamics is available, else a synthetic stand-in."""
    try:
        from dynamics import inverse_dynamics, paper_model, paper_trajectory

        inv = inverse_dynamics(paper_model(layout), paper_trajectory())
        return AllocationProblem(inv.J, inv.b), "paper dynamics"
    except Exception as err:  # noqa: BLE001 - any failure: synthetic data
        rows, cols = (int(s) for s in layout.split("x"))
        logging.warning("dynamics unavailable (%s): synthetic %s case", err, layout)
        return synthetic_problem(PAPER_SAMPLES, 6 * rows * cols), "synthetic"


# ------------------------------------------------------------------------- exact LP
def exact_step_value(C2, C1, prev, w) -> tuple[float, np.ndarray]:
    """Exact ``min V_t`` at one sample given the previous forces (None: ``min H``)."""
    n, d = C1.shape
    use_u = prev is not None and w > 0
    nv = d + 1 + int(use_u)
    A, bub = [], []
    eh = np.zeros((n, nv))
    eh[:, d] = -1
    A += [np.hstack([C1, np.zeros((n, nv - d))]) + eh, np.hstack([-C1, np.zeros((n, nv - d))]) + eh]
    bub += [-C2, C2]
    c = np.zeros(nv)
    c[d] = 1.0
    if use_u:
        eu = np.zeros((n, nv))
        eu[:, d + 1] = -1
        A += [np.hstack([C1, np.zeros((n, 2))]) + eu, np.hstack([-C1, np.zeros((n, 2))]) + eu]
        bub += [prev - C2, C2 - prev]
        c[d + 1] = w
    res = linprog(
        c, A_ub=np.vstack(A), b_ub=np.concatenate(bub), bounds=[(None, None)] * nv, method="highs"
    )
    if res.status != 0:
        raise RuntimeError(res.message)
    tau = C2 + C1 @ res.x[:d]
    return float(step_value(tau, prev, w)), tau


def step_value(tau, prev, w) -> float:
    v = np.max(np.abs(tau))
    return float(v if prev is None else v + w * np.max(np.abs(tau - prev)))


def exact_step_sequence(problem: AllocationProblem, w: float) -> np.ndarray:
    """Forces of the exact step horizon (each sample optimal given its exact predecessor)."""
    F, prev = np.empty_like(problem.least_norm), None
    for t in range(problem.n_samples):
        _, F[t] = exact_step_value(problem.least_norm[t], problem.null_basis[t], prev, w)
        prev = F[t]
    return F


def per_sample_gaps(problem: AllocationProblem, F: np.ndarray, w: float) -> np.ndarray:
    """Relative gap ``(V_t(F) - V_t*) / V_t*`` with ``V_t*`` given ``F_(t-1)``."""
    gaps = np.empty(problem.n_samples)
    for t in range(problem.n_samples):
        prev = None if t == 0 else F[t - 1]
        vstar, _ = exact_step_value(problem.least_norm[t], problem.null_basis[t], prev, w)
        gaps[t] = (step_value(F[t], prev, w) - vstar) / vstar
    return gaps


# ------------------------------------------------------------------------ optimisers
def run_own(problem, w, seed, options):
    a = pso_penalty_step(problem, w, options, seed=seed, progress=False)
    return a.forces, a.info["evaluations"]


def _per_sample(problem, w, solve_one):
    """Drive a per-sample library optimiser ``solve_one(f, lo, hi, center) -> (x, evals)``."""
    C2s, C1s = problem.least_norm, problem.null_basis
    F, prev, evals = np.empty_like(C2s), None, 0
    opts = PSOOptions()
    for t in range(problem.n_samples):
        f = step_objective(C2s[t], C1s[t], prev, w)
        center, half = _sample_box(C2s[t], C1s[t], prev, w, opts)
        x, ne = solve_one(f, center - half, center + half, center)
        F[t], prev = C2s[t] + C1s[t] @ x, C2s[t] + C1s[t] @ x
        evals += ne
    return F, evals


def run_pyswarms(problem, w, seed, options: PSOOptions):
    import pyswarms as ps

    logging.getLogger("pyswarms").setLevel(logging.ERROR)
    np.random.seed(seed)  # noqa: NPY002 - pyswarms draws from NumPy's global state only

    def solve_one(f, lo, hi, center):
        P, d = options.swarm_size, lo.size
        init = lo + (hi - lo) * np.random.random((P, d))  # noqa: NPY002
        init[0] = center
        vmax = options.velocity_clamp * float((hi - lo)[0])
        opt = ps.single.GlobalBestPSO(
            n_particles=P,
            dimensions=d,
            options={"c1": options.c1, "c2": options.c2, "w": options.inertia_start},
            bounds=None,
            velocity_clamp=(-vmax, vmax),
            oh_strategy={"w": "lin_variation"},
            ftol=options.stall_tol,
            ftol_iter=options.stall_iterations,
            init_pos=init,
        )
        _, x = opt.optimize(f, iters=options.max_iterations, verbose=False)
        return x, P * len(opt.cost_history)

    return _per_sample(problem, w, solve_one)


def run_pymoo(problem, w, seed, options: PSOOptions):
    from pymoo.algorithms.soo.nonconvex.pso import PSO
    from pymoo.core.problem import Problem
    from pymoo.optimize import minimize

    class _P(Problem):
        def __init__(self, f, lo, hi):
            super().__init__(n_var=lo.size, n_obj=1, xl=lo, xu=hi)
            self.f = f

        def _evaluate(self, X, out, *args, **kwargs):
            out["F"] = self.f(X)

    rng = np.random.default_rng(seed)

    def solve_one(f, lo, hi, center):
        P, d = options.swarm_size, lo.size
        init = lo + (hi - lo) * rng.random((P, d))
        init[0] = center
        alg = PSO(pop_size=P, sampling=init, max_velocity_rate=options.velocity_clamp)
        res = minimize(
            _P(f, lo, hi),
            alg,
            ("n_gen", options.max_iterations),
            seed=int(rng.integers(2**31)),
            verbose=False,
        )
        return np.asarray(res.X, dtype=float), int(res.algorithm.evaluator.n_eval)

    return _per_sample(problem, w, solve_one)


@dataclass
class Row:
    case: str
    source: str
    w: float
    method: str
    T: int
    ms_per_sample: float
    evals_per_sample: float
    H: float
    U: float
    V: float
    gap_mean: float
    gap_max: float


def _variants() -> dict[str, tuple]:
    base = PSOOptions()
    return {
        "own (default)": (run_own, base),
        "own, box at least norm, no centre particle": (
            run_own,
            replace(base, box_center="least_norm", include_center=False),
        ),
        "own, no centre particle": (run_own, replace(base, include_center=False)),
        "own, confined box": (run_own, replace(base, confine=True)),
        "own, box_scale 0.5": (run_own, replace(base, box_scale=0.5)),
        "own, box_scale 2": (run_own, replace(base, box_scale=2.0)),
        "own, constant inertia 0.7298, c=1.4962": (
            run_own,
            replace(base, inertia_start=0.7298, inertia_end=0.7298, c1=1.49618, c2=1.49618),
        ),
        "own, 80 particles x 800 it": (run_own, replace(base, swarm_size=80, max_iterations=800)),
        "pyswarms GlobalBestPSO": (run_pyswarms, base),
        "pymoo PSO (adaptive)": (run_pymoo, base),
    }


def measure(case, source, problem, w, name, runner, options, seed=0) -> Row:
    t0 = time.perf_counter()
    F, evals = runner(problem, w, seed, options)
    dt = time.perf_counter() - t0
    gaps = per_sample_gaps(problem, F, w)
    H_t, U_t = peak_force(F), mutation(F)
    T = problem.n_samples
    return Row(
        case,
        source,
        w,
        name,
        T,
        1e3 * dt / T,
        evals / T,
        float(H_t.max()),
        float(U_t.max()),
        float((H_t + w * U_t).max()),
        float(gaps.mean()),
        float(gaps.max()),
    )


def exact_row(case, source, problem, w) -> Row:
    t0 = time.perf_counter()
    F = exact_step_sequence(problem, w)
    dt = time.perf_counter() - t0
    H_t, U_t = peak_force(F), mutation(F)
    T = problem.n_samples
    return Row(
        case,
        source,
        w,
        "exact step LP (HiGHS)",
        T,
        1e3 * dt / T,
        float("nan"),
        float(H_t.max()),
        float(U_t.max()),
        float((H_t + w * U_t).max()),
        0.0,
        0.0,
    )


def truncate(problem: AllocationProblem, T: int) -> AllocationProblem:
    return AllocationProblem(problem.J[:T], problem.b[:T])


def to_markdown(rows: list[Row], header: str) -> str:
    lines = [
        header,
        "",
        "| case | data | w | method | T | ms/sample | evals/sample | H [N] | U [N] | V [N] "
        "| mean gap | max gap |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        ev = "" if np.isnan(r.evals_per_sample) else f"{r.evals_per_sample:.0f}"
        lines.append(
            f"| {r.case} | {r.source} | {r.w:g} | {r.method} | {r.T} | {r.ms_per_sample:.2f} "
            f"| {ev} | {r.H:.2f} | {r.U:.3f} | {r.V:.2f} | {r.gap_mean:.2e} | {r.gap_max:.2e} |"
        )
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", default="1x2,2x2")
    ap.add_argument("--w", default="0,500")
    ap.add_argument(
        "--samples",
        type=int,
        default=100,
        help="samples per run (from the start of the trajectory; 628 = all)",
    )
    ap.add_argument("--methods", default="all", help="comma list of method-name prefixes")
    ap.add_argument("--out", default=None, metavar="DIR",
                    help=f"output folder for {OUT_FILE} (default: ./mcpm-bench/pso)")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.WARNING)
    logging.getLogger("allocator").setLevel(logging.WARNING)
    rows, variants = [], _variants()
    if args.methods != "all":
        keys = [k.strip() for k in args.methods.split(",")]
        variants = {n: v for n, v in variants.items() if any(n.startswith(k) for k in keys)}
    for case in args.cases.split(","):
        full, source = load_case(case)
        problem = truncate(full, min(args.samples, full.n_samples))
        for w in (float(s) for s in args.w.split(",")):
            rows.append(exact_row(case, source, problem, w))
            for name, (runner, options) in variants.items():
                rows.append(measure(case, source, problem, w, name, runner, options))
                print(to_markdown(rows[-1:], "").splitlines()[-1], flush=True)
    header = (
        "# PSO for the step-horizon penalty allocation\n\n"
        "Gap: (V_t(PSO) - V_t*) / V_t* per sample, V_t* the exact LP optimum given the "
        "optimiser's own previous forces. H, U, V over the samples run. Seed 0.\n"
        f"Command: `python -m benchmarks.bench_pso {' '.join(argv or sys.argv[1:])}`"
    )
    text = to_markdown(rows, header)
    (prepare_out_dir(args.out, "pso") / OUT_FILE).write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
