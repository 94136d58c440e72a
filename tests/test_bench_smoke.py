"""Smoke test of ``mcpm bench paper --quick``: files exist, tables match re-run allocations."""

from __future__ import annotations

import csv
import json
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from benchmarks import paper  # noqa: E402

FILES = ("fig_Ht_1x2.png", "fig_Ut_1x2.png", "fig_bars_1x2.png", "fig_pareto_1x2.png",
         "results.md", "results.csv", "performance.md", "growth.md", "summary.json",
         "findings.md")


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
    for name in FILES:
        path = quick_run / name
        assert path.is_file() and path.stat().st_size > 0, name
    assert (quick_run / "fig_Ht_1x2.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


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
    }
    for key, a in checks.items():
        r = rows[key]
        H = float(np.abs(a.forces).max())
        U = float(np.abs(np.diff(a.forces, axis=0)).max())
        assert float(r["H"]) == pytest.approx(H, rel=1e-9), key
        assert float(r["U"]) == pytest.approx(U, rel=1e-9), key
        assert float(r["V"]) == pytest.approx(float((a.H_t + key[1] * a.U_t).max()), rel=1e-9)


def test_summary_consistent(quick_run):
    s = json.loads((quick_run / "summary.json").read_text())
    lay = s["layouts"]["1x2"]
    by = {(r["method"], r["w"]): r for r in lay["rows"]}
    for g in lay["pso_gaps"]:
        assert g["min_rel_gap"] > -1e-6  # PSO never beats the exact per-sample optimum
        assert g["V_pso"] == pytest.approx(by[("pso_step", g["w"])]["V"])
        assert g["V_exact_step"] == pytest.approx(by[("exact_step", g["w"])]["V"])
    # the whole-trajectory optimum is never worse than the step sequence, nor min-max's H
    for w in (0.0, 500.0):
        assert by[("exact_traj", w)]["V"] <= by[("exact_step", w)]["V"] * (1 + 1e-6)
    for r in lay["front"]:  # H*(K) >= min-max H, and U <= K
        assert r["H"] >= by[("minmax", 0.0)]["H"] * (1 - 1e-6)
        assert r["U"] <= r["K"] * (1 + 1e-6)
    text = (quick_run / "findings.md").read_text()
    assert f"{by[('least_norm', 0.0)]['H']:.2f}" in text


def test_exact_step_given_previous_matches_exact_sequence():
    from allocator import allocate

    prob = paper.load_problem("1x2", prefix=40)
    a = allocate(prob, "penalty", w=50, horizon="step")
    Vstar = paper.exact_step_given_previous(prob, a.forces, 50)
    np.testing.assert_allclose(Vstar, a.V_t(50), rtol=1e-7)


def test_growth_study_quick(tmp_path):
    """``run_growth_benchmark`` measures every case and its table matches re-run allocations."""
    from allocator import allocate

    summary = paper.run_growth_benchmark(tmp_path, config=paper.BenchmarkConfig.quick(),
                                         progress=False)
    assert (tmp_path / "growth_full.md").is_file()
    cases = summary["growth"]["cases"]
    assert cases and all(c["status"] == "measured" for c in cases)
    for c in cases:
        if c["horizon"] == "trajectory":
            assert c["gap"] <= paper.GROWTH_GAP_TOL
            a = allocate(paper.load_problem(c["layout"], c["T"]), "penalty", w=c["w"],
                         horizon="trajectory", gap_tol=paper.GROWTH_GAP_TOL)
            assert a.V == pytest.approx(c["V"], rel=1e-7)


def test_coupling_benchmark_windows_are_lower_bounds(tmp_path):
    """``mcpm bench coupling`` on two short resamplings: every window relaxation is a lower
    bound on the optimum and grows with the window (nested windows, more rows); the worst
    sample is pinned; both IPMs report their stage-1 iterations; the tables are written."""
    from mcpm_cli.main import main

    assert main(["bench", "coupling", "--lengths", "120", "200", "--out", str(tmp_path)]) == 0
    summary = json.loads((tmp_path / "coupling.json").read_text())
    assert [c["T"] for c in summary["cases"]] == [120, 200]
    for case in summary["cases"]:
        assert case["gap"] <= 1e-7 and 1 <= case["pinned"] <= case["T"]
        ratios = [win["ratio"] for win in case["windows"]]
        assert all(r <= 1.0 + 1e-7 for r in ratios)
        assert all(b >= a - 1e-7 for a, b in zip(ratios[:-1], ratios[1:], strict=True))
        assert case["ipm_iterations"] > 0 and case["clarabel_iterations"] > 0
    assert "Window relaxations" in (tmp_path / "coupling.md").read_text()


def test_robustness_sweep_reports_certified_cases_and_errors(tmp_path):
    """The sweep certifies ordinary cases and reports, without stopping, one it cannot solve
    (a mutation bound below the least mutation of the trajectory: infeasible)."""
    from benchmarks import robustness
    from benchmarks.robustness import Case

    cases = [Case("2x2", 150, "penalty", 500.0), Case("2x2", 150, "penalty", 500.0, (20, 90)),
             Case("1x2", 150, "constrained", 1e-6)]
    summary = robustness.run_robustness_benchmark(tmp_path, cases)
    ok, window, bad = summary["cases"]
    assert ok["status"] == window["status"] == "certified"
    assert ok["gap"] <= 1e-7 and window["samples"] == 70
    assert window["objective"] <= ok["objective"] * (1 + 1e-7)  # a window relaxes the LP
    assert bad["status"].startswith("InfeasibleError")
    text = (tmp_path / "robustness.md").read_text()
    assert "2 of 3 cases certified" in text
