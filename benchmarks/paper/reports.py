"""Markdown tables, the CSV and the findings of the paper benchmark, each generated from the
summary dictionary (the content of ``summary.json``)."""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np

from ..common import machine_markdown
from .config import COARSE_SAMPLES, FAST_GAP, GROWTH_GAP_TOL, METHOD_LABELS

__all__ = ["results_markdown", "performance_markdown", "growth_markdown", "write_csv",
           "write_findings"]


def _f(x, fmt=".4f"):
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "n/a"
    return format(x, fmt)


def results_markdown(summary: dict) -> str:
    """``results.md``: every method and ``w`` per layout, PSO's gaps and the exact front."""
    out = ["# Paper benchmark: results", "",
           f"Seed {summary['seed']}, {'quick' if summary['quick'] else 'full'} run. Trajectory "
           "Eq. (27), 628 samples (t = 0.1 k s). H = max_t max_k |F_tk|, U = max_t max_k "
           "|F_tk - F_(t-1)k|, V = max_t (H_t + w U_t), all in N. Time: wall clock of the "
           "allocation call [s]. Gap: certified relative optimality gap of the method's own "
           "objective (dual bound; step horizon: worst sample); PSO has none (see its table).",
           f"PSO options: `{summary['pso_options']}`.", ""]
    for lay in summary["layouts"].values():
        out += [f"## Layout {lay['layout']} (n = {lay['n']} legs)", "",
                "| method | horizon | w | H [N] | U [N] | V [N] | time [s] | gap | solver |",
                "|---|---|---|---|---|---|---|---|---|"]
        for r in lay["rows"]:
            out.append(f"| {r['label']} | {r['horizon']} | {r['w']:g} | {r['H']:.3f} | "
                       f"{r['U']:.4f} | {r['V']:.3f} | {r['time_s']:.3f} | "
                       f"{_f(r['gap'], '.1e')} | {r['solver']} |")
        out += ["", f"### PSO's gap to the exact optimum, layout {lay['layout']}", "",
                "Per sample: (V_t(PSO) - V_t*) / V_t*, V_t* the exact step optimum given "
                "PSO's own previous forces. Trajectory: V = max_t V_t of PSO's sequence "
                "against the exact step sequence and the whole-trajectory optimum.", "",
                "| w | mean gap | median gap | max gap | V PSO [N] | V exact step [N] | "
                "V exact traj [N] | V gap vs step | V gap vs traj | PSO time [s] |",
                "|---|---|---|---|---|---|---|---|---|---|"]
        for g in lay["pso_gaps"]:
            out.append(f"| {g['w']:g} | {g['mean_rel_gap']:.2e} | {g['median_rel_gap']:.2e} | "
                       f"{g['max_rel_gap']:.2e} | {g['V_pso']:.3f} | {g['V_exact_step']:.3f} | "
                       f"{g['V_exact_traj']:.3f} | {g['traj_V_gap_vs_step']:+.2e} | "
                       f"{g['traj_V_gap_vs_traj']:+.2e} | {g['pso_time_s']:.2f} |")
        out += ["", f"### Exact mutation-constrained front, layout {lay['layout']}", "",
                f"Smallest K tried feasible: {lay['front_K_feasible']:.5g} N; first infeasible "
                f"tried: {_f(lay['front_K_infeasible'], '.5g')} N.", "",
                "| K [N] | H*(K) [N] | U [N] | time [s] | gap | solver |",
                "|---|---|---|---|---|---|"]
        for r in lay["front"]:
            out.append(f"| {r['K']:.4f} | {r['H']:.3f} | {r['U']:.4f} | {r['time_s']:.2f} | "
                       f"{_f(r['gap'], '.1e')} | {r['solver']} |")
        if lay["notes"]:
            out += ["", "Notes:", ""] + [f"- {n}" for n in lay["notes"]]
        out.append("")
    return "\n".join(out) + "\n"


def performance_markdown(summary: dict) -> str:
    """``performance.md``: the solver comparisons of :func:`~.performance.run_performance`."""
    p = summary["performance"]
    out = ["# Performance (measured in the same run)", ""] + machine_markdown(summary["machine"])
    out += [f"## PSO vs exact step vs exact trajectory (w = {p['w']:g}, T = 628)", "",
            "| layout | PSO [s] | exact step [s] | exact trajectory [s] | PSO / step | "
            "trajectory / step | PSO / trajectory | trajectory solver | V PSO | V step | "
            "V traj |", "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in p["methods"]:
        out.append(f"| {r['layout']} | {r['pso_s']:.3f} | {r['exact_step_s']:.4f} | "
                   f"{r['exact_traj_s']:.3f} | {r['pso_over_step']:.0f} | "
                   f"{r['traj_over_step']:.0f} | {r['pso_over_traj']:.2f} | {r['traj_solver']} |"
                   f" {r['V_pso']:.2f} | {r['V_step']:.2f} | {r['V_traj']:.2f} |")
    out += ["", f"## Our banded IPM vs scipy.optimize.linprog on the same LP (w = {p['w']:g}, "
            "stage 1 of the trajectory penalty LP)", "",
            "`allocator.backends.banded_ipm.solve_staged(slp)` against "
            "`allocator.backends.solve_lp(slp.to_linear_program(), \"linprog\")` (HiGHS inside "
            "SciPy), linprog in a spawned process with a timeout. Prefixes of the paper "
            "trajectory (first T samples) are used where linprog on all 628 samples of 2x2 "
            "would exceed the timeout.", "",
            "| layout | T | LP vars | LP rows | IPM [s] | linprog [s] | linprog / IPM | "
            "objective rel. diff | IPM status | linprog status |",
            "|---|---|---|---|---|---|---|---|---|---|"]
    for r in p["lp"]:
        out.append(f"| {r['layout']} | {r['T']} | {r.get('n_vars', 'n/a')} | "
                   f"{r.get('n_rows', 'n/a')} | {r['ipm_s']:.3f} | {_f(r['linprog_s'], '.3f')} |"
                   f" {_f(r['ratio'], '.1f')} | {_f(r.get('objective_rel_diff'), '.1e')} | "
                   f"{r['ipm_status']} | {r['linprog_status']} |")
    tt = p.get("trajectory_target")
    if tt:
        out += ["", f"## Trajectory horizon target: {tt['layout']}, T = {tt['T']}, "
                f"w = {tt['w']:g}, both stages, certified (target {tt['target_s']:g} s)", "",
                "`allocate(problem, 'penalty', w=500, horizon='trajectory')` wall clock (build, "
                "both stages, certification and verification included), repeated in this run; "
                "the ratio is each variant's median over the default's.", "",
                "| variant | median [s] | min [s] | max [s] | runs | IPM iterations | "
                "/ default | V [N] | gap |", "|---|---|---|---|---|---|---|---|---|"]
        for r in tt["rows"]:
            out.append(f"| {r['variant']} | {r['median_s']:.3f} | {r['min_s']:.3f} | "
                       f"{r['max_s']:.3f} | {r['runs']} | {r['iterations']} | "
                       f"{r['over_default']:.2f} | {_f(r['V'], '.6f')} | "
                       f"{_f(r['gap'], '.1e')} |")
    out += ["", f"## Step horizon: the active set vs DAQP vs HiGHS per sample (w = {p['w']:g})",
            "", "`allocate(problem, 'penalty', w=w, horizon='step', solver=backend)`, the whole "
            "trajectory (the active set in its compiled loop), verification included.", "",
            "| layout | backend | T | time [s] | samples/s | V [N] |", "|---|---|---|---|---|---|"]
    for r in p["step_backends"]:
        out.append(f"| {r['layout']} | {r['backend']} | {r['T']} | {r['time_s']:.3f} | "
                   f"{r['samples_per_s']:.0f} | {r['V']:.3f} |")
    out += ["", f"DAQP / HiGHS throughput: {p['daqp_over_highs_speed']:.1f}x; active set / DAQP: "
            f"{p['active_set_over_daqp_speed']:.1f}x.", ""]
    lat = p.get("step_latency")
    if lat:
        out += [f"`StepAllocator.step()` once per sample, {lat['layout']}, bounds +-3000 N, "
                "w = 500 (`python -m benchmarks.bench_step` measures every layout):", "",
                "| backend | median [µs] | p99 [µs] | max [µs] | calls/s | agree with HiGHS |",
                "|---|---|---|---|---|---|"]
        for m, r in lat["methods"].items():
            out.append(f"| {m} | {r['median_us']:.1f} | {r['p99_us']:.1f} | {r['max_us']:.1f} | "
                       f"{r['calls_per_s']:,.0f} | {r['agree_max_rel']:.1e} |")
        out.append("")
    return "\n".join(out) + "\n"


_ESTIMATE = ("(from the nearest measured case: time ~ T n^2 step, ~ T (n-4)^3 trajectory; "
             "memory ~ T n^2 / T (n-4)^2)")


def _budget_text(g: dict) -> str:
    timeout = f"{g['case_timeout_s']:g} s per case"
    if g.get("budget_s") is None:
        return (f"Budget: {timeout}, none for the whole study (every case is run); a case that "
                f"does not finish in time is shown with its estimate {_ESTIMATE} in italics.")
    return (f"Budget: {g['budget_s']:g} s for the whole study, {timeout}; a case whose "
            "extrapolated time exceeds what is left is not run and its estimate "
            f"{_ESTIMATE} is shown in italics. `mcpm bench growth` measures every case "
            "without a budget (`growth_full.md`).")


def growth_markdown(summary: dict) -> str:
    """``growth.md`` (budgeted, in the paper run) or ``growth_full.md`` (every case measured)
    from a summary holding ``machine`` and ``growth``."""
    g = summary.get("growth")
    out = ["# Growth study", ""] + machine_markdown(summary["machine"])
    if g is None:
        return "\n".join(out + ["Not run (`--skip-growth`).", ""]) + "\n"
    out += [f"Penalty allocation, w = {g['w']:g}; horizon step (DAQP per sample) and trajectory "
            "(banded IPM, both stages). Trajectory T > 628: the paper trajectory resampled "
            "(`paper_trajectory().resample(T)`). Time: build = resampling + inverse dynamics + "
            "problem; solve = `allocate` wall clock. Trajectory rows are certified to a gap of "
            f"{GROWTH_GAP_TOL:g} (the library default; the gap column shows the gap reached). "
            f"Horizon fast: `allocate(..., horizon=\"trajectory\", gap={FAST_GAP:g})`: coarse "
            "problems on every k-th sample, interpolated onto every sample and certified by a "
            "shifted relaxation (stage 1 only; docs/methods.md); its iterations column gives "
            "the stride kept and that solve's IPM iterations. Horizon coarse: one coarse "
            f"problem on about {COARSE_SAMPLES} samples (`allocator.coarse.solve_coarse`), "
            "with the gap it certifies. Gap: stage 1's certified gap on V (the result's); "
            "stage-2 gap: the certified gap of sum_t V_t among the forces whose V is at most "
            "the returned forces' (trajectory rows).",
            f"Memory: {g['memory']}.",
            _budget_text(g), *_partial_text(g), "",
            "| layout | n | T | horizon | status | build [s] | solve [s] | solve / sample [ms] |"
            " IPM iterations (stage 1+2) | stages in parallel | peak RSS delta [MB] |"
            " H [N] | U [N] | gap | stage-2 gap |",
            "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for c in g["cases"]:
        meas = c["status"].startswith("measured")
        s = _f(c.get("solve_s"), ".2f")
        m = _f(c.get("peak_rss_delta_mb"), ".0f")
        per = (_f(1e3 * c["solve_s"] / c["T"], ".3f") if c.get("solve_s") is not None
               else "n/a")
        if not meas and c.get("solve_s") is not None:
            s, m, per = f"*~{s}*", f"*~{m}*", f"*~{per}*"
        par = c.get("parallel_stages")
        par = "n/a" if par is None else ("yes" if par else "no")
        out.append(f"| {c['layout']} | {c['n']} | {c['T']} | {c['horizon']} | {c['status']} | "
                   f"{_f(c.get('build_s'), '.2f')} | {s} | {per} | "
                   f"{c.get('iterations') or 'n/a'} | {par} | {m} | "
                   f"{_f(c.get('H'), '.2f')} | {_f(c.get('U'), '.4f')} | "
                   f"{_f(c.get('gap'), '.1e')} | {_f(c.get('gap2'), '.1e')} |")
    return "\n".join(out + [""]) + "\n"


def _partial_text(g: dict) -> list[str]:
    """A line saying that the table is incomplete, while cases are still to come."""
    total = g.get("total_cases")
    if total is None or len(g["cases"]) >= total:
        return []
    return ["", f"**Partial: {len(g['cases'])} of {total} cases** (the run is in progress or "
            "was interrupted; the table is written after every case)."]


def write_csv(path: Path, summary: dict) -> None:
    """``results.csv``: one line per method row and front point of every layout."""
    cols = ["layout", "method", "label", "horizon", "optimizer", "solver", "w", "K", "H", "U",
            "V", "time_s", "gap", "status", "note"]
    with open(path, "w", newline="") as fh:
        wr = csv.DictWriter(fh, fieldnames=cols)
        wr.writeheader()
        for lay in summary["layouts"].values():
            for r in lay["rows"] + lay["front"]:
                wr.writerow({k: ("" if r[k] is None else r[k]) for k in cols})


def write_findings(summary: dict, path: Path) -> str:
    """Write ``findings.md`` to ``path`` from ``summary.json``'s content and return its text.

    Every number is quoted from the summary; every statement (monotone or not, which method
    beats least norm, by how much) is computed from it.
    """
    out = ["# Findings (generated from summary.json by `benchmarks.paper.write_findings`)", ""]
    for lay in summary["layouts"].values():
        L = lay["layout"]
        by = {(r["method"], r["w"]): r for r in lay["rows"]}
        ws = sorted({r["w"] for r in lay["rows"] if r["method"] == "exact_step"})
        ln, mm = by[("least_norm", 0.0)], by[("minmax", 0.0)]
        out += [f"## Layout {L}", ""]
        for meth in ("exact_step", "pso_step", "exact_traj"):
            H = [by[(meth, w)]["H"] for w in ws]
            U = [by[(meth, w)]["U"] for w in ws]
            h_up = all(b >= a - 1e-6 * abs(a) for a, b in zip(H, H[1:], strict=False))
            u_dn = all(b <= a + 1e-6 * abs(a) for a, b in zip(U, U[1:], strict=False))
            out.append(f"- {METHOD_LABELS[meth]}: as w goes {ws[0]:g} -> {ws[-1]:g}, H goes "
                       f"{H[0]:.2f} -> {H[-1]:.2f} N "
                       f"({'non-decreasing' if h_up else 'not monotone'}), "
                       f"U goes {U[0]:.4f} -> {U[-1]:.4f} N "
                       f"({'non-increasing' if u_dn else 'not monotone'}).")
        out.append(f"- Least norm: H = {ln['H']:.2f} N, U = {ln['U']:.4f} N; min-max: "
                   f"H = {mm['H']:.2f} N, U = {mm['U']:.4f} N.")
        for meth in ("exact_step", "pso_step", "exact_traj"):
            beat = [w for w in ws if by[(meth, w)]["H"] < ln["H"] and by[(meth, w)]["U"] < ln["U"]]
            hi = [w for w in ws if w >= 300]
            both = all(w in beat for w in hi) if hi else False
            out.append(f"- {METHOD_LABELS[meth]} beats least norm on both H and U for w in "
                       f"{{{', '.join(f'{w:g}' for w in beat) or 'none'}}}"
                       + (f"; for every w >= 300: {'yes' if both else 'no'}" if hi else "") + ".")
        common = [w for w in ws if w > 0]
        if common:
            w = max(common)
            st, tr = by[("exact_step", w)], by[("exact_traj", w)]
            out.append(f"- Whole trajectory vs step at w = {w:g}: V {tr['V']:.2f} vs "
                       f"{st['V']:.2f} N ({100 * (st['V'] - tr['V']) / st['V']:.2f} % lower), "
                       f"H {tr['H']:.2f} vs {st['H']:.2f} N, U {tr['U']:.4f} vs "
                       f"{st['U']:.4f} N.")
            fr = lay["front"]
            if fr:
                near = [r for r in fr if r["K"] <= st["U"] * (1 + 1e-9)]
                if near:
                    r = max(near, key=lambda r: r["K"])
                    out.append(f"- The exact front at K = {r['K']:.4f} N (<= step U "
                               f"{st['U']:.4f} N at w = {w:g}) gives H*(K) = {r['H']:.2f} N, "
                               f"{abs(st['H'] - r['H']):.2f} N "
                               f"({100 * abs(st['H'] - r['H']) / st['H']:.1f}"
                               f" %) {'below' if r['H'] <= st['H'] else 'above'} the step "
                               "allocation's H; min-max's H is "
                               f"{mm['H']:.2f} N.")
                out.append(f"- Front spans K = {fr[0]['K']:.4f} .. {fr[-1]['K']:.4f} N with "
                           f"H* = {fr[0]['H']:.2f} .. {fr[-1]['H']:.2f} N ({len(fr)} points).")
        g = lay["pso_gaps"]
        if g:
            worst = max(g, key=lambda x: x["max_rel_gap"])
            mean = float(np.mean([x["mean_rel_gap"] for x in g]))
            tv = max(g, key=lambda x: x["traj_V_gap_vs_step"])
            out.append(f"- PSO (per sample, same predecessor): mean relative gap {mean:.2e} "
                       f"over all w, worst sample {worst['max_rel_gap']:.2e} (w = "
                       f"{worst['w']:g}); trajectory V of PSO's sequence up to "
                       f"{100 * tv['traj_V_gap_vs_step']:+.2f} % vs the exact step sequence "
                       f"(w = {tv['w']:g}) and "
                       f"{100 * max(x['traj_V_gap_vs_traj'] for x in g):+.2f} % vs the "
                       "whole-trajectory optimum at worst.")
        out.append("")
    p = summary.get("performance")
    if p:
        for r in p["methods"]:
            out.append(f"- Time, {r['layout']}, w = {r['w']:g}: PSO {r['pso_s']:.2f} s, exact "
                       f"step {r['exact_step_s']:.3f} s ({r['pso_over_step']:.0f}x faster than "
                       f"PSO), exact trajectory {r['exact_traj_s']:.2f} s ({r['traj_solver']}).")
        out.append(f"- Step horizon: DAQP {p['daqp_over_highs_speed']:.1f}x the throughput of "
                   "HiGHS.")
        out.append("")
    text = "\n".join(out) + "\n"
    Path(path).write_text(text)
    return text


