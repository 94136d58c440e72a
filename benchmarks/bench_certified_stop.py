"""The certified stop against the IPM's own stopping test, side by side.

Usage::

    python -m benchmarks.bench_certified_stop [--lengths 628 3000 10000] \
        [--kinds penalty constrained] [--stage2-refine N] [--unpurified] \
        [--out benchmarks/results/certified_stop]

For each length (2 x 2, the paper trajectory resampled, ``w = 500``; and the constrained form
at ``K = 2.65 N`` per 628 samples, scaled with the sample period), the whole-trajectory
allocation is solved twice in the same fresh process: with ``Settings()`` (each stage's IPM
stops as soon as its certified gap meets ``gap_tol``) and with
``Settings(ipm_certified_stop=False)`` (the IPM's own test at ``ipm_tol``). Reports the
iterations of both stages, the time and both certified gaps. Writes ``certified_stop.md`` and
``certified_stop.json``.

``--stage2-refine N`` adds a solve with ``Settings(ipm_stage2_refine=N)`` (the certified stop
with every stage-2 direction refined ``N`` times), and names the files ``end_game.*`` (in the
same ``certified_stop`` folder).
``--unpurified`` adds one with ``Settings(ipm_purify_ratios=())`` (stage 2 certified from its
projected multipliers only, without the purified ones).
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

W = 500.0
K628 = 2.65
LENGTHS = (628, 3000, 10000)
KINDS = ("penalty", "constrained")


def stop_case(T: int, kind: str, stage2_refine: int | None = None,
              unpurified: bool = False) -> dict:
    """Both stopping rules on one problem, in one fresh process."""
    from allocator import AllocationProblem, Settings, allocate
    from dynamics import inverse_dynamics, paper_model, paper_trajectory

    traj = paper_trajectory() if T == 628 else paper_trajectory().resample(T)
    d = inverse_dynamics(paper_model("2x2"), traj)
    prob = AllocationProblem(d.J, d.b)
    kw = (dict(w=W, horizon="trajectory") if kind == "penalty"
          else dict(max_mutation=K628 * 628 / T))
    allocate(AllocationProblem(d.J[:8], d.b[:8]), kind, progress=False, **kw)  # kernels load
    out = {"T": T, "kind": kind}
    configs = [("certified", Settings()), ("ipm_test", Settings(ipm_certified_stop=False))]
    if stage2_refine is not None:
        configs.append(("refined", Settings(ipm_stage2_refine=stage2_refine)))
    if unpurified:
        configs.append(("unpurified", Settings(ipm_purify_ratios=())))
    for name, settings in configs:
        t0 = time.perf_counter()
        a = allocate(prob, kind, settings=settings, progress=False, **kw)
        tr = a.trajectory
        out[name] = {"time_s": time.perf_counter() - t0, "it1": tr.stage1.iterations,
                     "it2": tr.stage2.iterations, "gap1": tr.stage1.gap, "gap2": tr.stage2.gap,
                     "V": a.V}
    return out


def run(lengths=LENGTHS, out_dir=None, timeout: float = 1800.0,
        progress=True, kinds=KINDS, stage2_refine: int | None = None,
        unpurified: bool = False) -> dict:
    name = "certified_stop" if stage2_refine is None else "end_game"
    out = prepare_out_dir(out_dir, "certified_stop")
    cases = [(T, k) for T in lengths for k in kinds]
    results = []
    with Reporter(progress, total=len(cases)) as rep:
        for T, k in cases:
            rep(f"certified stop: T = {T}, {k}")
            status, res = run_in_subprocess(stop_case, (T, k, stage2_refine, unpurified),
                                            timeout)
            results.append(case_outcome(status, res, timeout, T=T, kind=k))
        summary = {"machine": machine_info(), "w": W, "stage2_refine": stage2_refine,
                   "unpurified": unpurified,
                   "command": _command(lengths, kinds, stage2_refine, unpurified),
                   "cases": results}
        write_summary(out, name, summary, _markdown(summary))
        rep.done(f"results in {out}")
    return summary


def _command(lengths, kinds, stage2_refine, unpurified) -> str:
    cmd = "python -m benchmarks.bench_certified_stop"
    if tuple(lengths) != LENGTHS:
        cmd += " --lengths " + " ".join(str(T) for T in lengths)
    if tuple(kinds) != KINDS:
        cmd += " --kinds " + " ".join(kinds)
    if stage2_refine is not None:
        cmd += f" --stage2-refine {stage2_refine}"
    if unpurified:
        cmd += " --unpurified"
    return cmd + " --out benchmarks/results/certified_stop"


def _markdown(summary: dict) -> str:
    from .common import machine_markdown

    rows = ["# Certified stop against the IPM's own test", ""]
    rows += machine_markdown(summary["machine"])
    rows += ["", "2 x 2, the paper trajectory resampled to T samples; penalty form w = 500, "
             "constrained form K = 2.65 N x 628 / T. All rules in one fresh process per row. "
             f"Command: `{summary['command']}`.", "",
             "| T | form | rule | iterations (stage 1 + 2) | time [s] | stage-1 gap | "
             "stage-2 gap |", "|---|---|---|---|---|---|---|"]
    for c in summary["cases"]:
        if "status" in c:
            rows.append(f"| {c['T']} | {c['kind']} | {c['status']} | | | | |")
            continue
        labels = [("certified", "certified stop"), ("ipm_test", "IPM test")]
        if summary.get("stage2_refine") is not None:
            labels.append(("refined", f"certified stop, stage 2 refined "
                                      f"{summary['stage2_refine']}x"))
        if summary.get("unpurified"):
            labels.append(("unpurified", "certified stop, stage 2 not purified"))
        for name, label in labels:
            r = c[name]
            rows.append(f"| {c['T']} | {c['kind']} | {label} | {r['it1']} + {r['it2']} | "
                        f"{r['time_s']:.2f} | {r['gap1']:.1e} | {r['gap2']:.1e} |")
    return "\n".join(rows + [""]) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--lengths", type=int, nargs="+", default=list(LENGTHS))
    ap.add_argument("--kinds", nargs="+", choices=KINDS, default=list(KINDS))
    ap.add_argument("--stage2-refine", type=int, default=None,
                    help="also solve with Settings(ipm_stage2_refine=N)")
    ap.add_argument("--unpurified", action="store_true",
                    help="also solve with Settings(ipm_purify_ratios=())")
    ap.add_argument("--out", default=None)
    a = ap.parse_args()
    run(tuple(a.lengths), a.out, kinds=tuple(a.kinds), stage2_refine=a.stage2_refine,
        unpurified=a.unpurified)


if __name__ == "__main__":
    main()
