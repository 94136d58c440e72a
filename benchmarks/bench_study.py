"""The fault study on Dask: speed-up of 2 workers over 1, the engine's per-case overhead
against a plain loop, and an estimate of a full 6 x 6 fault study on one machine and on N.

Run ``python -m benchmarks.bench_study --out benchmarks/results/study`` (or
``mcpm bench study``). The same 2 x 2 fault study (the intact machine, 24 single-leg and 4
module failures on the paper's 628-sample trajectory, bounds +-3000 N) is timed

* as a plain loop of :func:`studies.faults.solve_fault_case` in this process;
* on a running 1-worker and a running 2-worker cluster (``client=``; steady state, the
  cluster's start-up excluded) and end to end with the embedded cluster (start-up included);

by min-max on the trajectory of 628 samples (about 0.05 s a case) and resampled to 6280
samples (ten times the work a case). The 6 x 6 estimate uses the measured time of 6 x 6
min-max cases and, for the whole-trajectory forms, the measured 6 x 6 trajectory solve of
``mcpm bench growth`` (``benchmarks/results/growth/growth_full.json``): one takes
about 9 minutes.
Writes ``results.md``, ``results.csv``, ``results.json`` and ``fig_study_speedup.png``.
"""

from __future__ import annotations

import argparse
import csv
import json
import time
from pathlib import Path

from .common import Reporter, json_default, machine_info, machine_markdown, prepare_out_dir

__all__ = ["run_study_benchmark", "main"]

_GROWTH = Path(__file__).parent / "results" / "growth" / "growth_full.json"
_REPEAT = 3


def _study(layout: str, samples: int | None = None):
    from dynamics import paper_model, paper_trajectory
    from studies.faults import FaultStudy

    traj = paper_trajectory() if samples is None else paper_trajectory().resample(samples)
    return FaultStudy(paper_model(layout), traj, lower=-3000.0, upper=3000.0)


def _plain_loop(study) -> tuple[float, list[dict]]:
    """Wall time of every case solved in this process, one after the other."""
    from dynamics import inverse_dynamics
    from studies.faults import _Shared, fault_cases, solve_fault_case

    t0 = time.perf_counter()
    dyn = inverse_dynamics(study.model, study.trajectory)
    n = study.model.n_legs
    import numpy as np

    sh = _Shared(dyn.J, dyn.b, tuple(dyn.labels), np.full(n, -3000.0), np.full(n, 3000.0),
                 study.methods, float(study.w), study.horizon, study.max_mutation,
                 study.settings)
    rows = [solve_fault_case(c, sh) for c in fault_cases(study.model)]
    return time.perf_counter() - t0, rows


def _cluster(n: int):
    import logging

    from distributed import Client, LocalCluster

    t0 = time.perf_counter()
    cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                           dashboard_address=":0", silence_logs=logging.ERROR)
    client = Client(cluster)
    return cluster, client, time.perf_counter() - t0


def _engine_time(study, **kw) -> float:
    from studies.faults import run_fault_study

    t0 = time.perf_counter()
    res = run_fault_study(study, None, **kw)
    if res.engine.failed or not res.engine.complete:
        raise RuntimeError("a case of the benchmark study failed")
    return time.perf_counter() - t0


def _six_by_six_case_times(n_cases: int = 2) -> list[float]:
    """Seconds of ``n_cases`` 6 x 6 min-max fault cases (intact, one leg), in this process."""
    import numpy as np

    from dynamics import inverse_dynamics
    from studies.faults import _Shared, fault_cases, solve_fault_case

    study = _study("6x6")
    dyn = inverse_dynamics(study.model, study.trajectory)
    n = study.model.n_legs
    sh = _Shared(dyn.J, dyn.b, tuple(dyn.labels), np.full(n, -3000.0), np.full(n, 3000.0),
                 ("minmax",), 500.0, "trajectory", None, study.settings)
    times = []
    for case in fault_cases(study.model)[:n_cases]:
        t0 = time.perf_counter()
        solve_fault_case(case, sh)
        times.append(time.perf_counter() - t0)
    return times


def _spin(n: int) -> float:
    t0 = time.perf_counter()
    s = 0
    for i in range(n):
        s += i
    return time.perf_counter() - t0


def _machine_speedup(n: int = 20_000_000) -> float:
    """Throughput of 2 processes over 1 on a pure-Python loop: what the machine itself
    gives two workers, with no Dask and no shared data."""
    import multiprocessing as mp

    ctx = mp.get_context("spawn")
    with ctx.Pool(2) as pool:
        pool.map(_spin, [1000, 1000])
        t0 = time.perf_counter()
        pool.map(_spin, [n], chunksize=1)
        one = time.perf_counter() - t0
        t0 = time.perf_counter()
        pool.map(_spin, [n, n], chunksize=1)
        two = time.perf_counter() - t0
    return 2 * one / two


def _growth_trajectory_6x6() -> float | None:
    try:
        data = json.loads(_GROWTH.read_text())
    except (OSError, ValueError):
        return None
    for r in data.get("growth", {}).get("cases", []):
        if r.get("layout") == "6x6" and r.get("horizon") == "trajectory" \
                and r.get("status") == "measured":
            return float(r["build_s"] + r["solve_s"])
    return None


def run_study_benchmark(out_dir=None, progress=True) -> dict:
    """Run the benchmark and write its files into ``out_dir`` (default
    ``./mcpm-bench/study``); returns the summary."""
    from studies.engine import usable_cores
    from studies.faults import fault_cases

    out = prepare_out_dir(out_dir, "study")
    cases_2x2 = len(fault_cases(_study("2x2").model))
    rows = []
    with Reporter(progress, total=6) as rep:
        suites = {"T=628": _study("2x2"), "T=6280": _study("2x2", 6280)}
        rep("plain loop (warm-up and timing)")
        _plain_loop(suites["T=628"])  # warm the caches
        loop = {k: min(_plain_loop(s)[0] for _ in range(_REPEAT)) for k, s in suites.items()}
        steady = {}
        startup = {}
        for n in (1, 2):
            rep(f"running cluster of {n} worker(s)")
            cluster, client, startup[n] = _cluster(n)
            try:
                _engine_time(suites["T=628"], client=client)  # the workers import and warm
                for k, s in suites.items():
                    steady[(k, n)] = min(_engine_time(s, client=client)
                                         for _ in range(_REPEAT))
            finally:
                client.close()
                cluster.close()
        rep("embedded cluster, end to end")
        end_to_end = {n: _engine_time(suites["T=6280"], n_workers=n)
                      for n in (1, 2)}
        rep("6 x 6 min-max cases")
        t66 = _six_by_six_case_times(2)
        machine_speedup = _machine_speedup()
        rep("6 x 6 estimate")
        traj66 = _growth_trajectory_6x6()
        rep.done("bench study: done")
    for k in suites:
        per_case_loop = loop[k] / cases_2x2
        rows.append({"study": f"2x2 min-max, {k}", "cases": cases_2x2, "loop_s": loop[k],
                     "loop_per_case_s": per_case_loop,
                     "engine_1w_s": steady[(k, 1)], "engine_2w_s": steady[(k, 2)],
                     "overhead_per_case_s": (steady[(k, 1)] - loop[k]) / cases_2x2,
                     "speedup_2_vs_1": steady[(k, 1)] / steady[(k, 2)]})
    n66 = 216 + 36 + 1
    t_case66 = sum(t66) / len(t66)
    cores = usable_cores()
    overhead = max(r["overhead_per_case_s"] for r in rows)
    estimate = {"cases": n66, "minmax_case_s": t_case66, "minmax_case_times_s": t66,
                "trajectory_case_s": traj66, "cores_per_machine": cores}

    def wall(per_case, machines):
        return n66 * (per_case + overhead) / (cores * machines)

    estimate["minmax"] = {m: wall(t_case66, m) for m in (1, 2, 4, 8, 16)}
    if traj66 is not None:
        estimate["trajectory"] = {m: wall(traj66, m) for m in (1, 2, 4, 8, 16, 32, 64)}
    summary = {"machine": machine_info(), "rows": rows, "startup_s": startup,
               "end_to_end_s": end_to_end, "estimate_6x6": estimate,
               "machine_speedup_2_processes": machine_speedup}
    _write(out, summary)
    return summary


def _clock(s: float) -> str:
    if s >= 3600:
        return f"{s / 3600:.1f} h"
    if s >= 60:
        return f"{s / 60:.1f} min"
    return f"{s:.1f} s"


def _write(out: Path, summary: dict) -> None:
    rows = summary["rows"]
    with open(out / "results.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    (out / "results.json").write_text(json.dumps(summary, indent=1, default=json_default))
    est = summary["estimate_6x6"]
    lines = ["# Fault studies on Dask: speed-up, overhead, 6 x 6 estimate", "",
             "`python -m benchmarks.bench_study --out benchmarks/results/study`", "",
             *machine_markdown(summary["machine"]),
             "The 2 x 2 fault study: the intact machine, 24 single-leg and 4 module failures "
             "(29 cases) on the paper's trajectory (628 samples, and resampled to 6280), "
             "bounds +-3000 N, min-max. Best of "
             f"{_REPEAT} runs; the engine on a running cluster (start-up excluded), one "
             "thread per worker.", "",
             "| study | cases | plain loop | per case | engine, 1 worker | 2 workers | "
             "overhead per case | speed-up 2 vs 1 |", "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['study']} | {r['cases']} | {r['loop_s']:.2f} s | "
                     f"{r['loop_per_case_s'] * 1e3:.0f} ms | {r['engine_1w_s']:.2f} s | "
                     f"{r['engine_2w_s']:.2f} s | {r['overhead_per_case_s'] * 1e3:.1f} ms | "
                     f"{r['speedup_2_vs_1']:.2f}x |")
    st, e2e = summary["startup_s"], summary["end_to_end_s"]
    lines += ["", f"The machine itself: two processes running a pure-Python loop, no Dask, "
              f"finish {summary['machine_speedup_2_processes']:.2f}x the work of one in the "
              f"same time. That bounds the speed-up any engine can show here.", "",
              f"Starting the embedded cluster takes {st[1]:.1f} s (1 worker) and "
              f"{st[2]:.1f} s (2 workers). End to end with it (`run_fault_study(..., "
              f"n_workers=n)`, T = 6280): {e2e[1]:.1f} s on 1 worker, "
              f"{e2e[2]:.1f} s on 2.", "",
              "## Full 6 x 6 fault study (216 legs + 36 modules + the intact machine = "
              f"{est['cases']} cases)", "",
              f"Measured here: a 6 x 6 min-max case takes {est['minmax_case_s']:.2f} s "
              f"(cases: {', '.join(f'{t:.2f} s' for t in est['minmax_case_times_s'])}). A "
              "whole-trajectory case (penalty or constrained form) was not run here: the "
              "6 x 6 trajectory solve measured by `mcpm bench growth` "
              + (f"takes {est['trajectory_case_s']:.0f} s and 3.1 GB"
                 if est["trajectory_case_s"] else "is missing") + ". The estimate is "
              f"`cases x (case time + overhead) / (cores x machines)`, with "
              f"{est['cores_per_machine']} cores a machine and the larger overhead above; "
              "the cluster's start-up (seconds) is left out.", "",
              "| machines | min-max study | whole-trajectory study |", "|---|---|---|"]
    for m in (1, 2, 4, 8, 16):
        tr = est.get("trajectory", {}).get(m)
        lines.append(f"| {m} | {_clock(est['minmax'][m])} | "
                     f"{_clock(tr) if tr else 'n/a'} |")
    lines += ["", "A whole-trajectory 6 x 6 case peaks at about 3.1 GB with both stages in "
              "parallel (the growth study); the studies solve the stages one after the other "
              "in one thread, which needs less, but a machine should still have about 3 GB a "
              "worker.", ""]
    (out / "results.md").write_text("\n".join(lines))
    _figure(out / "fig_study_speedup.png", summary)


def _figure(path: Path, summary: dict) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = summary["rows"]
    est = summary["estimate_6x6"]
    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 3.8), layout="constrained")
    x = range(len(rows))
    wdt = 0.27
    for i, (key, lab) in enumerate((("loop_s", "plain loop"), ("engine_1w_s", "1 worker"),
                                    ("engine_2w_s", "2 workers"))):
        a.bar([v + (i - 1) * wdt for v in x], [r[key] for r in rows], wdt, label=lab)
    a.set_xticks(list(x), [r["study"] for r in rows])
    a.set_ylabel("wall time [s]")
    a.set_title("2 x 2 fault study, 29 cases", fontsize=10)
    a.legend(fontsize=8)
    ms = sorted(est["minmax"], key=int)
    b.loglog([int(m) for m in ms], [est["minmax"][m] / 3600 for m in ms], "o-",
             label="min-max")
    if "trajectory" in est:
        mt = sorted(est["trajectory"], key=int)
        b.loglog([int(m) for m in mt], [est["trajectory"][m] / 3600 for m in mt], "s-",
                 label="whole trajectory (growth study's case time)")
    b.set_xlabel(f"machines ({est['cores_per_machine']} cores each)")
    b.set_ylabel("estimated wall time [h]")
    b.set_title(f"full 6 x 6 fault study, {est['cases']} cases (estimate)", fontsize=10)
    b.legend(fontsize=8)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", default=None, help="output folder (default ./mcpm-bench/study)")
    args = p.parse_args(argv)
    run_study_benchmark(args.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
