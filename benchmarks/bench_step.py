"""Per-sample allocation at every layout: the compiled active set beside DAQP, HiGHS and proxsuite.

The paper trajectory (628 samples) for 1x2 ... 6x6, force bounds +-3000 N, the paper's penalty
step (w = 500; the first sample min-max). For each layout and method, in one run:

* ``step()`` once per sample from Python, each call timed (median, p99 and max after the first
  sample, and calls per second);
* for the active set also the batched loop over the whole trajectory (samples per second, the
  best of several rounds);
* every method's ``V_t`` against HiGHS given the same previous forces, on every sample.

``python -m benchmarks.bench_step [--layouts 2x2,6x6] [--out DIR]`` writes ``step.md``,
``step.json`` and ``step.png``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np

from .common import json_default, load_problem, machine_info, machine_markdown, prepare_out_dir

__all__ = ["run", "main", "measure_layout", "LAYOUTS", "METHODS"]

LAYOUTS = ("1x2", "2x2", "3x3", "4x4", "6x6")
METHODS = ("active_set", "daqp", "highs", "proxsuite")
W = 500.0
BOUND = 3000.0  # [N]
AGREE = 1e-9  # relative agreement with HiGHS demanded of V_t on every sample
_BATCH_ROUNDS = 5
_STEP_ROUNDS = 3  # rounds of step() calls for the active set (the others: one)
PROXSUITE_LAYOUTS = ("1x2", "2x2")
"""Layouts proxsuite runs on: beyond, its LPs take thousands of iterations a sample (minutes)."""


class _Proxsuite:
    """The same penalty LP by proxsuite's dense proximal ALM solver (``H = 0``), warm started
    from the previous sample's solution; forces in units of 1000 N."""

    def __init__(self, n: int, w: float, bound: float):
        import proxsuite

        self.n, self.w, self.unit = n, w, 1000.0
        nz = n + 2
        self.qp = proxsuite.proxqp.dense.QP(nz, 6, 5 * n + 2)
        self.qp.settings.eps_abs = 1e-11
        self.qp.settings.eps_rel = 0.0
        self.qp.settings.max_iter = 20000
        self.qp.settings.verbose = False
        # proxsuite's infeasibility test declares these LPs (H = 0) infeasible at its default
        # thresholds; below them it solves every sample
        self.qp.settings.eps_primal_inf = 1e-15
        self.qp.settings.eps_dual_inf = 1e-15
        self.qp.settings.initial_guess = \
            proxsuite.proxqp.InitialGuess.WARM_START_WITH_PREVIOUS_RESULT
        I = np.eye(n)
        C = np.zeros((5 * n + 2, nz))
        for blk, (col, sgn) in enumerate(((n, -1.0), (n, 1.0), (n + 1, -1.0), (n + 1, 1.0))):
            C[blk * n : (blk + 1) * n, :n] = I
            C[blk * n : (blk + 1) * n, col] = sgn
        C[4 * n : 5 * n, :n] = I
        C[5 * n, n] = C[5 * n + 1, n + 1] = 1.0
        self.C = C
        self.g = np.zeros(nz)
        self.g[n], self.g[n + 1] = 1.0 / (1 + w), w / (1 + w)
        self.H = np.zeros((nz, nz))
        self.bound = bound / self.unit
        self.started = False
        self.prev = None

    def reset(self):
        self.prev = None

    def step(self, J_t, b_t):
        n, inf = self.n, 1e20
        A = np.zeros((6, n + 2))
        A[:, :n] = J_t
        lo = np.full(5 * n + 2, -inf)
        hi = np.full(5 * n + 2, inf)
        hi[:n] = 0.0
        lo[n : 2 * n] = 0.0
        lo[4 * n : 5 * n], hi[4 * n : 5 * n] = -self.bound, self.bound
        lo[5 * n] = lo[5 * n + 1] = 0.0
        if self.prev is None:
            hi[5 * n + 1] = 0.0  # u = 0: the first sample minimises H alone
        else:
            p = self.prev / self.unit
            hi[2 * n : 3 * n] = p
            lo[3 * n : 4 * n] = p
        b = b_t / self.unit
        if not self.started:
            self.qp.init(self.H, self.g, A, b, self.C, lo, hi)
            self.started = True
        else:
            self.qp.update(A=A, b=b, l=lo, u=hi, update_preconditioner=True)
        self.qp.solve()
        forces = self.qp.results.x[:n] * self.unit
        self.prev = forces.copy()
        return forces


def _V(F, w):
    """``V_t`` of the forces ``F`` (T, n) [N] along their own path (the first sample: H)."""
    V = np.abs(F).max(axis=1)
    V[1:] += w * np.abs(np.diff(F, axis=0)).max(axis=1)
    return V


def _highs_given_previous(problem, F, w):
    """HiGHS's optimal ``V_t*`` at every sample given the forces ``F[t-1]`` (the first:
    min-max), on the LP written out here (independent of the library's forms)."""
    from scipy.optimize import linprog

    T, _, n = problem.J.shape
    I, z, one = np.eye(n), np.zeros((n, 1)), np.ones((n, 1))
    A_ub = np.vstack([np.hstack([I, -one, z]), np.hstack([-I, -one, z]),
                      np.hstack([I, z, -one]), np.hstack([-I, z, -one])])
    c = np.r_[np.zeros(n), 1.0, w] / 1000.0  # forces in N, the objective in kN
    bounds = [(-BOUND, BOUND)] * n + [(0, None), (0, None)]
    out = np.empty(T)
    for t in range(T):
        A_eq = np.hstack([problem.J[t], np.zeros((6, 2))])
        if t == 0:
            res = linprog(c, A_ub=A_ub[: 2 * n, :], b_ub=np.zeros(2 * n), A_eq=A_eq,
                          b_eq=problem.b[t], bounds=bounds[:-1] + [(0, 0)], method="highs")
        else:
            b_ub = np.r_[np.zeros(2 * n), F[t - 1], -F[t - 1]]
            res = linprog(c, A_ub=A_ub, b_ub=b_ub, A_eq=A_eq, b_eq=problem.b[t],
                          bounds=bounds, method="highs")
        if res.status != 0:
            raise RuntimeError(f"HiGHS reference at sample {t + 1}: {res.message}")
        out[t] = res.fun * 1000.0
    return out


def _run_steps(stepper, J, b, out):
    """Call ``stepper(J[t], b[t], out)`` for every sample; return the forces and the
    latency of every call [s]."""
    T, _, n = J.shape
    F = np.empty((T, n))
    lat = np.empty(T)
    clock = time.perf_counter_ns
    for t in range(T):
        t0 = clock()
        F[t] = stepper(J[t], b[t], out)
        lat[t] = (clock() - t0) * 1e-9
    return F, lat


def measure_layout(layout: str, methods) -> dict:
    """One layout: every method's step() latencies, the active set's batched throughput, and
    each method's agreement with HiGHS (a method whose own answer fails certification is
    recorded with its error)."""
    from allocator import NotOptimalError

    problem = load_problem(layout)
    J, b = np.ascontiguousarray(problem.J), np.ascontiguousarray(problem.b)
    T, _, n = J.shape
    row = {"layout": layout, "n": n, "T": T, "methods": {}}
    for m in methods:
        if m == "proxsuite" and layout not in PROXSUITE_LAYOUTS:
            continue
        try:
            row["methods"][m] = _measure_method(m, problem, J, b)
        except NotOptimalError as err:  # the backend's own answer is not certified
            row["methods"][m] = {"error": str(err)}
    return row


def _measure_method(m, problem, J, b) -> dict:
    from allocator import StepAllocator

    T, _, n = J.shape
    rec = {}
    if m == "proxsuite":
        px = _Proxsuite(n, W, BOUND)

        def stepper(J_t, b_t, out, px=px):
            return px.step(J_t, b_t)

        F, lat = _run_steps(stepper, J, b, None)
        lats = [lat]
    else:
        alloc = StepAllocator(n, W, lower=-BOUND, upper=BOUND, backend=m, tol=1e-7,
                              force_scale=problem.force_scale)
        buf = np.empty(n)

        def stepper(J_t, b_t, out, alloc=alloc):
            return alloc.step(J_t, b_t, out=out).forces

        lats = []
        for _ in range(_STEP_ROUNDS if m == "active_set" else 1):
            alloc.reset()
            F, lat = _run_steps(stepper, J, b, buf)
            lats.append(lat)
        rec["fallbacks"] = alloc.fallbacks
        if m == "active_set":
            best = np.inf
            for _ in range(_BATCH_ROUNDS):
                alloc.reset()
                t0 = time.perf_counter()
                batch = alloc.allocate_batch(J, b)
                best = min(best, time.perf_counter() - t0)
            rec["batch_s"] = best
            rec["batch_samples_per_s"] = T / best
            rec["batch_same_as_step"] = float(np.abs(batch.forces - F).max())
            rec["pivots_mean"] = float(batch.iterations[1:].mean())
            rec["pivots_max"] = int(batch.iterations[1:].max())
            rec["max_gap"] = float(batch.gap.max())
    after = np.concatenate([x[1:] for x in lats])
    rec.update(median_us=float(np.median(after) * 1e6),
               p99_us=float(np.percentile(after, 99) * 1e6),
               max_us=float(after.max() * 1e6), first_us=float(lats[0][0] * 1e6),
               calls_per_s=float(1.0 / after.mean()))
    V = _V(F, W)
    ref = _highs_given_previous(problem, F, W)
    rel = np.abs(V - ref) / np.maximum(ref, 1.0)
    rec["agree_max_rel"] = float(rel.max())
    apart = rel > AGREE
    rec["apart"] = int(apart.sum())
    # where apart: is the method's V the lower one (HiGHS's is then the suboptimal one)?
    rec["apart_lower"] = int((apart & (V < ref)).sum())
    rec["agrees"] = bool(rel.max() <= AGREE)
    rec["worst_sample"] = int(np.argmax(rel))
    return rec


def _markdown(rows, machine, layouts) -> str:
    lines = ["# Per-sample allocation at every layout", "", *machine_markdown(machine),
             "Paper trajectory (628 samples), force bounds +-3000 N, the paper's penalty step "
             f"(w = {W:g}; first sample min-max); `python -m benchmarks.bench_step --layouts "
             f"{','.join(layouts)}`. `step()` called once per sample from Python (latencies "
             "after the first sample); *batched*: the active set's compiled loop over the "
             "trajectory (best of 5); *agree*: the largest relative difference of V_t from "
             "HiGHS's optimum given the same previous forces, over every sample (proxsuite on "
             f"{', '.join(PROXSUITE_LAYOUTS)} only); *apart*: the "
             f"samples further than {AGREE:g} from it, and of those how many have the lower "
             "V_t (where HiGHS's own V_t is the higher one, its answer is the suboptimal one: "
             "every V_t of the active set is certified by its own dual bound).", "",
             "| layout | n | method | step() median [µs] | p99 [µs] | max [µs] | calls/s | "
             "batched samples/s | agree with HiGHS | apart (lower) | fallbacks |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        for m, rec in r["methods"].items():
            if "error" in rec:
                lines.append(f"| {r['layout']} | {r['n']} | {m} | failed: {rec['error']} "
                             "| | | | | | | |")
                continue
            bs = f"{rec['batch_samples_per_s']:,.0f}" if "batch_samples_per_s" in rec else ""
            fb = rec.get("fallbacks", "")
            lines.append(f"| {r['layout']} | {r['n']} | {m} | {rec['median_us']:.1f} | "
                         f"{rec['p99_us']:.1f} | {rec['max_us']:.1f} | "
                         f"{rec['calls_per_s']:,.0f} | {bs} | {rec['agree_max_rel']:.1e} | "
                         f"{rec['apart']} ({rec['apart_lower']}) | {fb} |")
    lines += ["", "Ratios measured in this run (DAQP / active set, per `step()` call):", ""]
    for r in rows:
        ms = r["methods"]
        if "median_us" in ms.get("active_set", {}) and "median_us" in ms.get("daqp", {}):
            a, d = ms["active_set"], ms["daqp"]
            lines.append(f"- {r['layout']}: median {d['median_us'] / a['median_us']:.0f}x, "
                         f"p99/median of the active set {a['p99_us'] / a['median_us']:.2f}, "
                         f"pivots per sample {a['pivots_mean']:.2f} (max {a['pivots_max']})")
    grow = [(r["n"], r["methods"]["active_set"]["batch_s"]) for r in rows
            if "batch_s" in r["methods"].get("active_set", {})]
    if len(grow) >= 2:
        n_, t_ = np.log([g[0] for g in grow]), np.log([g[1] for g in grow])
        slope = float(np.polyfit(n_, t_, 1)[0])
        lines += ["", f"Growth of the batched time in the number of legs: exponent "
                  f"**{slope:.2f}** (least squares on log time against log n, "
                  f"{grow[0][0]} to {grow[-1][0]} legs)."]
    return "\n".join(lines) + "\n"


def _plot(rows, out) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    for m in METHODS:
        pts = [(r["n"], r["methods"][m]["median_us"], r["methods"][m]["p99_us"])
               for r in rows if "median_us" in r["methods"].get(m, {})]
        if pts:
            n, med, p99 = zip(*pts, strict=True)
            line, = ax.loglog(n, med, "o-", label=f"{m} median")
            ax.loglog(n, p99, "x:", color=line.get_color(), label=f"{m} p99")
    ax.set_xlabel("legs n")
    ax.set_ylabel("step() latency [µs]")
    ax.set_title("Per-sample penalty step, paper trajectory")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out / "step.png", dpi=120)
    plt.close(fig)


def run(layouts=LAYOUTS, methods=METHODS, out_dir=None, progress=print) -> str:
    """Measure every layout and method; write the table, the JSON and the figure."""
    out = prepare_out_dir(out_dir, "step")
    rows = []
    t0 = time.perf_counter()
    for i, lay in enumerate(layouts):
        rows.append(measure_layout(lay, methods))
        el = time.perf_counter() - t0
        progress(f"[{i + 1}/{len(layouts)}] {lay} done, {el:.0f} s elapsed, "
                 f"ETA {el / (i + 1) * (len(layouts) - i - 1):.0f} s")
    machine = machine_info()
    text = _markdown(rows, machine, layouts)
    (out / "step.md").write_text(text)
    (out / "step.json").write_text(json.dumps({"machine": machine, "rows": rows}, indent=1,
                                              default=json_default))
    _plot(rows, out)
    return text


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--layouts", default=",".join(LAYOUTS),
                    help="comma-separated layouts (default: %(default)s)")
    ap.add_argument("--methods", default=",".join(METHODS),
                    help="comma-separated methods (default: %(default)s)")
    ap.add_argument("--out", default=None, metavar="DIR",
                    help="output folder (default ./mcpm-bench/step)")
    a = ap.parse_args(argv)
    layouts = tuple(x for x in a.layouts.split(",") if x)
    methods = tuple(x for x in a.methods.split(",") if x)
    bad = [m for m in methods if m not in METHODS]
    if bad:
        print(f"error: --methods: unknown {bad[0]!r}; one of {', '.join(METHODS)}",
              file=sys.stderr)
        return 2
    print(run(layouts, methods, a.out, progress=lambda s: print(s, file=sys.stderr)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
