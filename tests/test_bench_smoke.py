"""Smoke tests of the benchmark suites (``mcpm bench paper --quick``, growth, coupling,
robustness): the files are written where asked, and their tables match re-run allocations."""

from __future__ import annotations

import csv
import json
import re

import numpy as np
import pytest

from benchmarks import paper
from benchmarks.common import OUT_ROOT, default_out_dir, run_in_subprocess

pytestmark = pytest.mark.slow  # the quick paper run alone takes about 15 s

FIGURES = ("fig_Ht_1x2.png", "fig_Ut_1x2.png", "fig_bars_1x2.png", "fig_pareto_1x2.png",
           "fig_cosim_1x2_pose.png", "fig_cosim_1x2_forces.png", "fig_open_loop_1x2.png")
COSIM_DATA = ("cosim_1x2.csv", "cosim_1x2.json", "open_loop_1x2.csv", "open_loop_1x2.json",
              "closed_loop_1x2.md", "closed_loop_1x2.json", "fig_closed_loop_1x2_attitude.png",
              "fig_closed_loop_1x2_spread.png")
HISTORY = re.compile(r"session|previously|run before|earlier run|rerun|re-run", re.IGNORECASE)
"""Development-history wording that no generated table may contain."""


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("bench")
    from mcpm_cli.main import main

    assert main(["bench", "paper", "--quick", "--out", str(out)]) == 0
    return out


def _rows(out):
    with open(out / "results.csv") as fh:
        return list(csv.DictReader(fh))


def test_files_exist(quick_run):
    for name in (*FIGURES, *paper.OUTPUT_FILES):
        path = quick_run / name
        assert path.is_file() and path.stat().st_size > 0, name
    for name in FIGURES:
        assert (quick_run / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", name
    assert sorted(p.name for p in quick_run.iterdir()) == sorted((*FIGURES, *COSIM_DATA,
                                                                   *paper.OUTPUT_FILES))
    for name in paper.OUTPUT_FILES:
        if name.endswith(".md"):
            assert not HISTORY.search((quick_run / name).read_text()), name


def test_tables_match_recomputation(quick_run):
    from allocator import allocate
    from allocator.pso import PSOOptions

    prob = paper.load_problem("1x2")
    rows = {(r["method"], float(r["w"])): r for r in _rows(quick_run) if r["method"] != "front"}
    checks = {
        ("least_norm", 0.0): allocate(prob, "least_norm"),
        ("minmax", 0.0): allocate(prob, "minmax"),
        ("exact_step", 500.0): allocate(prob, "penalty", w=500, horizon="step"),
        ("pso_step", 500.0): allocate(prob, "penalty", w=500, horizon="step", optimizer="pso",
                                      seed=0, pso_options=PSOOptions(**paper.QUICK_PSO_OPTIONS),
                                      progress=False),
        ("exact_traj", 500.0): allocate(prob, "penalty", w=500, horizon="trajectory",
                                        progress=False),
    }
    for key, a in checks.items():
        r = rows[key]
        H = float(np.abs(a.forces).max())
        U = float(np.abs(np.diff(a.forces, axis=0)).max())
        V = float((a.H_t + key[1] * a.U_t).max())
        if key[0] == "exact_traj":  # a certified optimum: V to the gap, not bit for bit
            assert float(r["V"]) == pytest.approx(V, rel=1e-7), key
            assert r["status"] == "optimal" and float(r["gap"]) <= 1e-7
            continue
        assert float(r["H"]) == pytest.approx(H, rel=1e-9), key
        assert float(r["U"]) == pytest.approx(U, rel=1e-9), key
        assert float(r["V"]) == pytest.approx(V, rel=1e-9), key


def test_summary_consistent(quick_run, tmp_path):
    s = json.loads((quick_run / "summary.json").read_text())
    lay = s["layouts"]["1x2"]
    assert "curves" not in lay and "t" not in lay
    by = {(r["method"], r["w"]): r for r in lay["rows"]}
    for g in lay["pso_gaps"]:
        assert g["min_rel_gap"] > -1e-6  # PSO never beats the exact per-sample optimum
        assert g["V_pso"] == pytest.approx(by[("pso_step", g["w"])]["V"])
        assert g["V_exact_step"] == pytest.approx(by[("exact_step", g["w"])]["V"])
    # the whole-trajectory optimum is never worse than the step sequence, nor min-max's H
    for w in (0.0, 500.0):
        assert by[("exact_traj", w)]["V"] <= by[("exact_step", w)]["V"] * (1 + 1e-6)
    assert lay["front"]
    for r in lay["front"]:  # H*(K) >= min-max H, and U <= K
        assert r["H"] >= by[("minmax", 0.0)]["H"] * (1 - 1e-6)
        assert r["U"] <= r["K"] * (1 + 1e-6)
    text = (quick_run / "findings.md").read_text()
    assert f"{by[('least_norm', 0.0)]['H']:.2f}" in text
    assert paper.write_findings(s, tmp_path / "findings.md") == text


def test_performance_consistent(quick_run):
    """The solver comparisons: every IPM variant of the target case reaches the same certified
    optimum, the LP rows agree with linprog, and the tables quote the summary."""
    p = json.loads((quick_run / "summary.json").read_text())["performance"]
    tt = p["trajectory_target"]
    ipm = [r for r in tt["rows"] if r["variant"].startswith("ipm")]
    assert len(ipm) == 3 and ipm[0]["over_default"] == 1.0
    for r in ipm:
        assert r["runs"] == 2 and r["min_s"] <= r["median_s"] <= r["max_s"]
        s1, s2 = (int(k) for k in r["iterations"].split("+"))
        assert s1 > 0 and s2 > 0
        assert r["gap"] <= 1e-7
        assert r["V"] == pytest.approx(ipm[0]["V"], rel=1e-7)
    clar = tt["rows"][-1]
    # the same LP: Clarabel's primal objective at tol 1e-8 is accurate to about 1e-5 only
    assert clar["V"] == pytest.approx(ipm[0]["V"], rel=1e-4)
    for r in p["lp"]:
        assert r["ipm_status"] == "optimal"
        if r["linprog_s"] is not None:
            assert r["objective_rel_diff"] < 1e-6
    a, d, h = p["step_backends"]
    assert d["V"] == pytest.approx(h["V"], rel=1e-6)
    assert a["V"] == pytest.approx(h["V"], rel=1e-6)
    assert p["step_latency"]["methods"]["active_set"]["agree_max_rel"] < 1e-7
    text = (quick_run / "performance.md").read_text()
    assert f"{ipm[0]['median_s']:.3f}" in text
    assert f"{p['daqp_over_highs_speed']:.1f}x" in text


def test_exact_step_given_previous_matches_exact_sequence():
    from allocator import allocate

    prob = paper.load_problem("1x2", prefix=40)
    a = allocate(prob, "penalty", w=50, horizon="step")
    Vstar = paper.exact_step_given_previous(prob, a.forces, 50)
    np.testing.assert_allclose(Vstar, a.V_t(50), rtol=1e-7)


def test_growth_study_quick(tmp_path):
    """``run_growth_benchmark`` measures every case and its table matches re-run allocations."""
    from allocator import Settings, allocate

    summary = paper.run_growth_benchmark(tmp_path, config=paper.BenchmarkConfig.quick(),
                                         progress=False)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["growth_full.json", "growth_full.md"]
    g = summary["growth"]
    assert g["budget_s"] is None
    cases = g["cases"]
    assert cases and all(c["status"] == "measured" for c in cases)
    text = (tmp_path / "growth_full.md").read_text()
    assert "none for the whole study" in text and not HISTORY.search(text)
    assert "Partial" not in text
    for c in cases:
        assert f"| {c['layout']} | {c['n']} | {c['T']} | {c['horizon']} | measured |" in text
        if c["horizon"] == "trajectory":
            assert c["gap"] <= paper.GROWTH_GAP_TOL
            assert isinstance(c["parallel_stages"], bool)
            a = allocate(paper.load_problem(c["layout"], c["T"]), "penalty", w=c["w"],
                         horizon="trajectory", settings=Settings(gap_tol=paper.GROWTH_GAP_TOL),
                         progress=False)
            assert a.V == pytest.approx(c["V"], rel=1e-7)
            assert all(int(k) > 0 for k in c["iterations"].split("+"))
        elif c["horizon"] in ("fast", "coarse"):
            # forces above the exact optimum, bound below it, both certified by the row
            exact = next(e for e in cases if e["horizon"] == "trajectory"
                         and (e["layout"], e["T"]) == (c["layout"], c["T"]))
            assert c["V"] >= exact["V"] * (1 - 1e-7)
            assert c["V"] * (1 - c["gap"]) <= exact["V"] * (1 + 1e-7)
            if c["horizon"] == "fast":
                assert c["gap"] <= paper.FAST_GAP
            assert c["iterations"].startswith("stride ")
        else:
            assert c["iterations"] is None and c["parallel_stages"] is None


def test_interrupted_growth_study_keeps_its_finished_cases(tmp_path, monkeypatch):
    """The growth tables are written after every case: a run stopped during its third case
    leaves the two it finished in ``growth_full.md`` and ``growth_full.json``."""
    import json

    from benchmarks.paper import growth

    real, calls = growth.run_in_subprocess, []

    def stop_at_third(*args, **kwargs):
        calls.append(args)
        if len(calls) == 3:
            raise KeyboardInterrupt
        return real(*args, **kwargs)

    monkeypatch.setattr(growth, "run_in_subprocess", stop_at_third)
    with pytest.raises(KeyboardInterrupt):
        paper.run_growth_benchmark(tmp_path, config=paper.BenchmarkConfig.quick(),
                                   progress=False)
    cases = json.loads((tmp_path / "growth_full.json").read_text())["growth"]["cases"]
    first = growth.growth_cases(paper.BenchmarkConfig.quick())[:2]
    assert [(c["layout"], c["T"], c["horizon"]) for c in cases] == first
    assert all(c["status"] == "measured" for c in cases)
    text = (tmp_path / "growth_full.md").read_text()
    total = len(growth.growth_cases(paper.BenchmarkConfig.quick()))
    assert f"Partial: 2 of {total} cases" in text
    for c in cases:
        assert f"| {c['layout']} | {c['n']} | {c['T']} | {c['horizon']} | measured |" in text


def test_estimate_scales_from_the_nearest_case():
    done = {("step", 628, 24): {"solve_s": 1.0, "peak_rss_delta_mb": 10.0},
            ("trajectory", 628, 24): {"solve_s": 2.0, "peak_rss_delta_mb": 20.0},
            ("trajectory", 6280, 24): {"solve_s": 40.0, "peak_rss_delta_mb": 200.0}}
    assert paper.estimate(done, "step", 6280, 48)["solve_s"] == pytest.approx(40.0)
    # two lengths of 24 legs measured: time grows like T^1.3 there (20x for 10x)
    est = paper.estimate(done, "trajectory", 62800, 24)
    assert est["solve_s"] == pytest.approx(40.0 * 20.0)
    assert est["peak_rss_delta_mb"] == pytest.approx(2000.0)
    assert est["estimated_from"] == "T=6280, n=24"
    assert paper.estimate({}, "step", 628, 24) is None


def test_run_in_subprocess_reports_results_errors_and_timeouts(monkeypatch):
    """Results and errors come back; a child that does not answer in time is killed (not
    waited for) and reported as a timeout."""
    import multiprocessing as mp
    import time

    assert run_in_subprocess(divmod, (7, 2), 60.0) == ("ok", (3, 1))
    status, msg = run_in_subprocess(int, ("x",), 60.0)
    assert status == "error" and msg.startswith("ValueError: invalid literal")
    killed = []
    kill = mp.context.SpawnProcess.kill

    def recording_kill(proc):
        killed.append(proc)
        kill(proc)

    monkeypatch.setattr(mp.context.SpawnProcess, "kill", recording_kill)
    assert run_in_subprocess(time.sleep, (30,), 1.0) == ("timeout", None)
    assert len(killed) == 1 and not killed[0].is_alive()


def test_coupling_benchmark_writes_to_the_current_directory(tmp_path, monkeypatch):
    """``mcpm bench coupling`` without ``--out`` writes ``./mcpm-bench/coupling``; on two
    short resamplings every window relaxation is a lower bound on the optimum and grows with
    the window (nested windows, more rows); the worst sample is pinned; both IPMs report
    their stage-1 iterations; the tables are written."""
    from mcpm_cli.main import main

    monkeypatch.chdir(tmp_path)
    assert default_out_dir("coupling") == tmp_path / OUT_ROOT / "coupling"
    assert main(["bench", "coupling", "--lengths", "120", "200"]) == 0
    out = tmp_path / OUT_ROOT / "coupling"
    assert sorted(p.name for p in tmp_path.rglob("*") if p.is_file()) == ["coupling.json",
                                                                           "coupling.md"]
    summary = json.loads((out / "coupling.json").read_text())
    assert [c["T"] for c in summary["cases"]] == [120, 200]
    for case in summary["cases"]:
        assert case["gap"] <= 1e-7 and 1 <= case["pinned"] <= case["T"]
        ratios = [win["ratio"] for win in case["windows"]]
        assert all(r <= 1.0 + 1e-7 for r in ratios)
        assert all(b >= a - 1e-7 for a, b in zip(ratios[:-1], ratios[1:], strict=True))
        assert case["ipm_iterations"] > 0 and case["clarabel_iterations"] > 0
    assert "Window relaxations" in (out / "coupling.md").read_text()


def test_robustness_sweep_reports_certified_cases_and_errors(tmp_path):
    """The sweep certifies ordinary cases and reports, without stopping, one it cannot solve
    (a mutation bound below the least mutation of the trajectory: infeasible)."""
    from benchmarks import robustness
    from benchmarks.robustness import Case

    cases = [Case("2x2", 150, "penalty", 500.0), Case("2x2", 150, "penalty", 500.0, (20, 90)),
             Case("1x2", 150, "constrained", 1e-6)]
    messages = []
    summary = robustness.run_robustness_benchmark(tmp_path, cases, progress=messages.append)
    ok, window, bad = summary["cases"]
    assert ok["status"] == window["status"] == "certified"
    assert ok["gap"] <= 1e-7 and window["samples"] == 70
    assert window["objective"] <= ok["objective"] * (1 + 1e-7)  # a window relaxes the LP
    assert ok["stage1_iterations"] > 0 and ok["stage2_tries"] and ok["stage2_tries"][0][1] > 0
    assert bad["status"].startswith("InfeasibleError")
    assert len(messages) == 4 and messages[-1].startswith("done")
    text = (tmp_path / "robustness.md").read_text()
    assert "2 of 3 cases certified" in text


def test_cli_defaults_are_relative_to_the_current_directory():
    """No suite writes into the source tree or the installed package by default."""
    from mcpm_cli.main import build_parser

    parser = build_parser()
    for suite in ("paper", "growth", "coupling", "robustness", "layouts"):
        args = parser.parse_args(["bench", suite])
        assert args.out is None  # resolved by the suite to ./mcpm-bench/<suite>
    assert parser.parse_args(["bench", "growth", "--case-timeout", "5"]).case_timeout == 5.0


def test_closed_loop_table_matches_its_json_and_a_rerun(quick_run):
    """``closed_loop.md`` shows what ``closed_loop_1x2.json`` holds, and one of its rows is
    what a fresh run of that case gives (the simulation is deterministic)."""
    from control.policies import make_policy
    from dynamics import paper_model, paper_trajectory
    from dynamics.closed_loop import Actuators, closed_loop

    data = json.loads((quick_run / "closed_loop_1x2.json").read_text())
    md = (quick_run / "closed_loop.md").read_text()
    rows = {(r["method"], r["condition"]): r for r in data["rows"]}
    assert len(rows) == 20
    r = rows["minmax", "spread"]
    assert f"| min-max | lag with spread | {r['position_error_max_um']:.3g} |" in md
    model = paper_model("1x2")
    again = closed_loop(model, paper_trajectory(), make_policy("minmax", 12, lower=-3000.0,
                                                              upper=3000.0),
                        actuators=Actuators(), duration=data["settings"]["duration_s"])
    assert again.summary()["attitude_error_max_urad"] == pytest.approx(
        r["attitude_error_max_urad"], rel=1e-9)
    fail = rows["penalty", "failure"]["failure"]
    assert fail["peak_position_error_um"] > rows["penalty", "spread"]["position_error_max_um"]


def test_cosim_rows_are_confirmed_and_match_their_json(quick_run):
    """The co-simulation of the quick run (1 x 2, 60 samples) confirms the allocation, and
    ``cosim.md`` reports what ``cosim_1x2.json`` holds."""
    s = json.loads((quick_run / "cosim_1x2.json").read_text())
    assert s["passed"] and s["samples"] == 60
    assert s["motion_legs"] == [f"f12_{k}" for k in range(1, 7)]
    md = (quick_run / "cosim.md").read_text()
    assert f"{s['max_position_error_m'] * 1e6:.3f}" in md and "| yes |" in md
    summary = json.loads((quick_run / "summary.json").read_text())
    assert summary["cosim"]["1x2"]["force_error_max_N"] == s["force_error_max_N"]


def test_target_gap_benchmark_meets_its_targets(tmp_path):
    """``bench_target_gap`` reports, per target, forces whose certified gap meets it and whose
    V is above the exact optimum by no more than that gap."""
    import json

    from allocator import allocate
    from benchmarks import bench_target_gap

    text = bench_target_gap.run(lengths=(300, 628), gaps=(1e-3,), out_dir=tmp_path)
    rows = json.loads((tmp_path / "target_gap.json").read_text())["rows"]
    assert [(r["T"], r["status"]) for r in rows] == [(300, "ok"), (628, "ok")]
    for r in rows:
        assert r["gap"] <= r["gap_target"]
        exact = allocate(paper.load_problem("2x2", r["T"]), "penalty", w=bench_target_gap.W,
                         horizon="trajectory", progress=False)
        assert exact.V * (1 - 1e-7) <= r["V"] <= exact.V * (1 + r["gap"]) / (1 - 1e-7)
        assert f"| 0.001 | {r['T']:,} |" in text
    assert "grows" in text and not HISTORY.search(text)


def test_bench_step_rejects_an_unknown_method(capsys):
    from benchmarks import bench_step

    assert bench_step.main(["--methods", "active_set,osqp", "--layouts", "1x2"]) == 2
    err = capsys.readouterr().err
    assert err.strip() == "error: --methods: unknown 'osqp'; one of active_set, daqp, highs, " \
                          "proxsuite"


def test_bench_step_measures_a_layout_side_by_side(tmp_path):
    from benchmarks import bench_step

    text = bench_step.run(("1x2",), ("active_set", "daqp"), tmp_path, progress=lambda s: None)
    row = __import__("json").loads((tmp_path / "step.json").read_text())["rows"][0]
    a = row["methods"]["active_set"]
    assert a["agree_max_rel"] < 1e-9 and a["batch_same_as_step"] == 0.0
    assert a["fallbacks"] == 0 and a["max_gap"] <= 1e-9
    assert "| 1x2 | 12 | active_set |" in text and (tmp_path / "step.png").exists()
