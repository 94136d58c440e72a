"""Robustness sweep of the whole-trajectory allocation (``mcpm bench robustness``).

Runs ``allocate(..., horizon="trajectory")`` (banded IPM, certified at the library's gap
tolerance 1e-7) on the paper's trajectory resampled to several lengths, over a range of
penalty weights ``w``, mutation bounds ``K`` and random windows (contiguous sub-trajectories,
as a user would pass a part of a longer recording), and tabulates for each case whether it
was certified, its gap, the stage-1 iterations, the stage-2 solves (penalty, iterations) and
the wall time. A case that raises is reported with its error, never skipped.

The cases cover what is hardest for the banded IPM: small ``w`` on long horizons (the
iteration count grows as fronts of active rows travel along the trajectory; 2 x 2 at
``T = 6,000`` with ``w = 100`` needs well over a hundred stage-1 iterations), and windows cut
out of a longer trajectory, whose stage-2 forces must stay under the stage-1 cap to the gap
tolerance.

Writes ``robustness.md`` and ``robustness.json`` to the output folder (default
``./mcpm-bench/robustness``).
"""

from __future__ import annotations

import json
import time
from collections.abc import Sequence
from dataclasses import dataclass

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

__all__ = ["Case", "DEFAULT_CASES", "default_cases", "run_case", "run_robustness_benchmark"]


@dataclass(frozen=True)
class Case:
    """One allocation: ``method`` is ``"penalty"`` (``param = w``) or ``"constrained"``
    (``param = K`` [N]); ``window = (lo, hi)`` cuts samples ``lo:hi`` of the resampled
    trajectory."""

    layout: str
    T: int
    method: str
    param: float
    window: tuple[int, int] | None = None

    @property
    def label(self) -> str:
        what = f"w = {self.param:g}" if self.method == "penalty" else f"K = {self.param:g} N"
        win = "" if self.window is None else f", samples {self.window[0]}:{self.window[1]}"
        return f"{self.layout}, T = {self.T:,}{win}, {self.method} {what}"


def default_cases(seed: int = 0) -> list[Case]:
    """The sweep: w from 30 to 2,000 at T = 1,000 to 10,000, 1 x 2 at T = 3,000 and 10,000, K from
    0.5 to 10 N, and eight random windows of the 2 x 2 trajectory resampled to 10,000 samples
    (seeded)."""
    cases = [Case("2x2", T, "penalty", w) for T in (1000, 3000, 6000)
             for w in (30.0, 50.0, 100.0, 200.0, 500.0, 2000.0)]
    cases += [Case("2x2", 10000, "penalty", w) for w in (30.0, 100.0, 500.0)]
    cases += [Case("1x2", T, "penalty", w) for T in (3000, 10000) for w in (50.0, 100.0, 500.0)]
    cases += [Case("2x2", 3000, "constrained", K) for K in (0.5, 1.0, 3.0, 10.0)]
    cases.append(Case("2x2", 10000, "constrained", 1.0))
    rng = np.random.default_rng(seed)
    for _ in range(8):
        n = int(rng.integers(300, 4000))
        lo = int(rng.integers(0, 10000 - n))
        cases.append(Case("2x2", 10000, "penalty", 500.0, (lo, lo + n)))
    return cases


DEFAULT_CASES = tuple(default_cases())


def run_case(case: Case, problem=None) -> dict:
    """Allocate one case; the row of the table (``status`` "certified" or the error)."""
    from allocator import AllocationError, AllocationProblem, allocate

    prob = load_problem(case.layout, case.T) if problem is None else problem
    if case.window is not None:
        lo, hi = case.window
        prob = AllocationProblem(prob.J[lo:hi], prob.b[lo:hi])
    row = {"case": case.label, "layout": case.layout, "T": case.T, "method": case.method,
           "param": case.param, "window": case.window, "samples": prob.n_samples}
    t0 = time.perf_counter()
    try:
        if case.method == "penalty":
            a = allocate(prob, "penalty", w=case.param, horizon="trajectory", progress=False)
        else:
            a = allocate(prob, "constrained", max_mutation=case.param, progress=False)
    except AllocationError as err:
        row.update(status=f"{type(err).__name__}: {err}", time_s=time.perf_counter() - t0)
        return row
    row.update(status="certified", time_s=time.perf_counter() - t0, gap=a.certificate.gap,
               objective=float(a.objective), stage1_iterations=a.trajectory.stage1.iterations,
               stage2_tries=[(float(M), int(k)) for M, k in a.trajectory.stage2.tries])
    return row


def _md(summary: dict) -> str:
    rows = summary["cases"]
    ok = sum(r["status"] == "certified" for r in rows)
    out = ["# Robustness sweep of the whole-trajectory allocation", "",
           *machine_markdown(summary["machine"]),
           f"`mcpm bench robustness`: {ok} of {len(rows)} cases certified (gap <= 1e-7). "
           "Stage 2: (penalty M, iterations) of every solve.", "",
           "| case | samples | status | gap | objective [N] | stage-1 iterations | stage 2 | "
           "time [s] |", "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        if r["status"] == "certified":
            tries = ", ".join(f"({M:.3g}, {k})" for M, k in r["stage2_tries"])
            out.append(f"| {r['case']} | {r['samples']:,} | certified | {r['gap']:.1e} | "
                       f"{r['objective']:.4f} | {r['stage1_iterations']} | {tries} | "
                       f"{r['time_s']:.1f} |")
        else:
            out.append(f"| {r['case']} | {r['samples']:,} | {r['status'][:120]} | | | | | "
                       f"{r['time_s']:.1f} |")
    out += ["", f"Wall time {summary['wall_time_s']:.1f} s.", ""]
    return "\n".join(out)


def run_robustness_benchmark(out_dir=None, cases: Sequence[Case] = DEFAULT_CASES,
                             progress: Progress = None) -> dict:
    """Run every case (problems built once per layout and length); write ``robustness.md``
    and ``robustness.json``.

    Parameters
    ----------
    out_dir : path, optional
        Output folder (default ``./mcpm-bench/robustness``), created if missing.
    cases : sequence of Case
        Default: :data:`DEFAULT_CASES`.
    progress : bool or callable, optional
        ``True``: one line per case on stderr; a callable receives each message.

    Returns
    -------
    dict
        ``machine``, ``cases`` (one :func:`run_case` row per case) and ``wall_time_s``.
    """
    out = prepare_out_dir(out_dir, "robustness")
    t0 = time.perf_counter()
    problems: dict = {}
    rows = []
    with Reporter(progress, total=len(cases)) as rep:
        for i, case in enumerate(cases):
            rep(f"robustness {i + 1}/{len(cases)}: {case.label}")
            key = (case.layout, case.T)
            if key not in problems:
                problems[key] = load_problem(case.layout, case.T)
            rows.append(run_case(case, problems[key]))
        summary = {"machine": machine_info(), "cases": rows,
                   "wall_time_s": time.perf_counter() - t0}
        (out / "robustness.md").write_text(_md(summary))
        (out / "robustness.json").write_text(json.dumps(summary, indent=1,
                                                        default=json_default))
        ok = sum(r["status"] == "certified" for r in rows)
        rep.done(f"done in {summary['wall_time_s']:.1f} s: {ok}/{len(rows)} certified; results "
                 f"in {out}")
    return summary
