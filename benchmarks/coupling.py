"""How far the whole-trajectory optimum couples the samples, and how two interior-point
methods' iteration counts grow with T (``mcpm bench coupling``).

The paper's 2 x 2 trajectory is resampled to ``T`` samples and the penalty form (``w = 500``)
solved over the whole trajectory. Measured, for each ``T``:

* **pinned samples**: how many samples of the certified optimum (after the stage-2 tie-break,
  which lowers every ``V_t`` it can) still sit at the optimum, ``V_t >= V (1 - 1e-8)``, the
  span they cover and their longest run of consecutive samples;
* **window relaxations**: the optimum of the same LP restricted to the samples within a
  fraction of the trajectory around the worst sample. Dropping the rows of the other samples
  (and the first mutation row of the window) relaxes the LP, so each value is a valid *lower*
  bound on ``V``; a time decomposition of the LP can only be exact once a window reaches ``V``;
* **iterations of stage 1** (``min V``) with the block-banded IPM of this library and with
  Clarabel (homogeneous self-dual embedding, on the sparse direct LP), side by side.

Writes ``coupling.md`` and ``coupling.json`` to the output folder (default
``./mcpm-bench/coupling``).
"""

from __future__ import annotations

import json
import time
from collections.abc import Sequence

import numpy as np

from .common import (
    Progress,
    Reporter,
    json_default,
    load_problem,
    machine_info,
    machine_markdown,
    prepare_out_dir,
)

__all__ = ["LENGTHS", "WINDOW_FRACTIONS", "run_coupling_benchmark", "coupling_case"]

LENGTHS = (628, 3000, 10000)
"""Trajectory lengths of the study (the paper's 628 samples, resampled)."""
WINDOW_FRACTIONS = (0.05, 0.1, 0.2, 0.4)
"""Window half-widths, as fractions of the trajectory, around the worst sample."""
PINNED_TOL = 1e-8
W = 500.0


def _longest_run(mask: np.ndarray) -> int:
    best = run = 0
    for v in mask:
        run = run + 1 if v else 0
        best = max(best, run)
    return best


def coupling_case(T: int, layout: str = "2x2", w: float = W,
                  fractions: Sequence[float] = WINDOW_FRACTIONS, clarabel: bool = True,
                  problem=None) -> dict:
    """One trajectory length: pinned samples, window relaxations, stage-1 iterations."""
    from allocator import AllocationProblem, allocate
    from allocator.backends import solve_lp
    from allocator.formulations.direct import build_direct_trajectory
    from allocator.metrics import mutation, peak_force

    prob = load_problem(layout, T) if problem is None else problem
    T = prob.n_samples
    t0 = time.perf_counter()
    a = allocate(prob, "penalty", w=w, horizon="trajectory", progress=False)
    t_full = time.perf_counter() - t0
    V_t = peak_force(a.forces) + w * mutation(a.forces)
    V = float(a.objective)
    pinned = V_t >= V * (1.0 - PINNED_TOL)
    idx = np.flatnonzero(pinned)
    worst = int(np.argmax(V_t))
    windows = []
    for frac in fractions:
        k = max(1, int(round(frac * T)))
        lo, hi = max(0, worst - k), min(T, worst + k + 1)
        sub = AllocationProblem(prob.J[lo:hi], prob.b[lo:hi])
        s = allocate(sub, "penalty", w=w, horizon="trajectory", progress=False)
        windows.append({"fraction": frac, "samples": hi - lo, "V": float(s.objective),
                        "ratio": float(s.objective) / V, "gap": s.certificate.gap})
    row = {"T": T, "V": V, "gap": a.certificate.gap, "time_s": t_full,
           "pinned": int(pinned.sum()), "pinned_fraction": float(pinned.mean()),
           "pinned_span": (float((idx[-1] - idx[0] + 1) / T) if idx.size else 0.0),
           "longest_run": _longest_run(pinned), "worst_sample": worst,
           "ipm_iterations": a.trajectory.stage1.iterations, "windows": windows}
    if clarabel:
        lp = build_direct_trajectory(prob, "penalty", w=w, stage=1)
        t0 = time.perf_counter()
        raw = solve_lp(lp, "clarabel", tol=1e-9)
        row.update(clarabel_iterations=int(raw.iterations), clarabel_status=raw.native_status,
                   clarabel_time_s=time.perf_counter() - t0)
    return row


def _md(summary: dict) -> str:
    rows = summary["cases"]
    out = ["# Coupling of the whole-trajectory optimum", "",
           *machine_markdown(summary["machine"]),
           "2 x 2, penalty form w = 500, horizon `trajectory` (`mcpm bench coupling`). Pinned: "
           f"`V_t >= V (1 - {PINNED_TOL:g})` in the certified optimum (after the tie-break). "
           "Iterations: stage 1 (`min V`).", "",
           "| T | V [N] | pinned samples | pinned fraction | span | longest run | "
           "IPM iterations | Clarabel iterations | Clarabel time [s] |",
           "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        out.append(f"| {r['T']:,} | {r['V']:.4f} | {r['pinned']:,} | {r['pinned_fraction']:.3f} "
                   f"| {r['pinned_span']:.3f} | {r['longest_run']:,} | {r['ipm_iterations']} | "
                   f"{r.get('clarabel_iterations', '')} | "
                   f"{r.get('clarabel_time_s', float('nan')):.1f} |")
    out += ["", "Window relaxations (samples within the half-width around the worst sample; "
            "each value is a valid lower bound on V):", "",
            "| T | half-width | samples | V(window) / V |", "|---|---|---|---|"]
    for r in rows:
        for win in r["windows"]:
            out.append(f"| {r['T']:,} | {win['fraction']:.0%} | {win['samples']:,} | "
                       f"{win['ratio']:.6f} |")
    out += ["", f"Wall time {summary['wall_time_s']:.1f} s.", ""]
    return "\n".join(out)


def run_coupling_benchmark(out_dir=None, lengths: Sequence[int] = LENGTHS,
                           progress: Progress = None, clarabel: bool = True) -> dict:
    """Measure every length of ``lengths``; write ``coupling.md`` and ``coupling.json``.

    Parameters
    ----------
    out_dir : path, optional
        Output folder (default ``./mcpm-bench/coupling``), created if missing.
    lengths : sequence of int
        Trajectory lengths (the 2 x 2 paper trajectory resampled).
    progress : bool or callable, optional
        ``True``: one line per length on stderr; a callable receives each message.
    clarabel : bool
        Also count Clarabel's stage-1 iterations on the sparse direct LP.

    Returns
    -------
    dict
        ``machine``, ``cases`` (one :func:`coupling_case` row per length) and ``wall_time_s``.
    """
    out = prepare_out_dir(out_dir, "coupling")
    t0 = time.perf_counter()
    cases = []
    with Reporter(progress, total=len(lengths)) as rep:
        for T in lengths:
            rep(f"coupling T = {T:,}")
            cases.append(coupling_case(T, clarabel=clarabel))
        summary = {"machine": machine_info(), "cases": cases,
                   "wall_time_s": time.perf_counter() - t0}
        (out / "coupling.md").write_text(_md(summary))
        (out / "coupling.json").write_text(json.dumps(summary, indent=1, default=json_default))
        rep.done(f"done in {summary['wall_time_s']:.1f} s; results in {out}")
    return summary
