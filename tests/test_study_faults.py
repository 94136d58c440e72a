"""Fault study: the study equals a plain loop of allocations, and the physics holds (a failed
leg carries exactly 0, the remaining legs balance the wrench, removing legs never lowers the
min-max peak force); the command line keeps its contract."""

from __future__ import annotations

import numpy as np
import pytest
from _cli import one_error_line, run
from _study_setup import local_client, small_model, small_trajectory

from allocator import AllocationProblem, InfeasibleError, allocate, mutation
from allocator.feasibility import least_bound_violation
from dynamics import inverse_dynamics
from studies.faults import FaultStudy, fault_cases, fault_forces, run_fault_study
from studies.report import csv_text, write_fault_report

BOUND = 2500.0  # [N]: every single-leg failure of 1 x 2 fits, no module failure does


@pytest.fixture(scope="module")
def client():
    with local_client(2) as c:
        yield c


@pytest.fixture(scope="module")
def study():
    return FaultStudy(small_model("1x2"), small_trajectory(), lower=-BOUND, upper=BOUND)


@pytest.fixture(scope="module")
def result(study, client, tmp_path_factory):
    return run_fault_study(study, tmp_path_factory.mktemp("faults") / "cache", client=client)


def test_cases_cover_every_leg_and_module():
    model = small_model("2x2")
    cases = fault_cases(model)
    assert [c.kind for c in cases].count("leg") == 24
    assert [c.kind for c in cases].count("module") == 4
    assert cases[0].kind == "none"
    assert {c.failed for c in cases if c.kind == "module"} == {
        tuple(range(6 * m, 6 * m + 6)) for m in range(4)}


def test_study_equals_plain_loop(study, result):
    dyn = inverse_dynamics(study.model, study.trajectory)
    n = dyn.J.shape[2]
    assert result.engine.complete and result.engine.failed == 0
    assert len(result.rows) == 1 + 12 + 2
    for case, row in zip(fault_cases(study.model), result.rows, strict=True):
        live = np.setdiff1d(np.arange(n), case.failed)
        J = dyn.J[:, :, live]
        res = allocate(AllocationProblem(J, dyn.b), "minmax", settings=study.settings)
        F = np.zeros((J.shape[0], n))
        F[:, live] = res.forces
        t, k = np.unravel_index(np.argmax(np.abs(F)), F.shape)
        assert row["status"] == "ok"
        assert row["H_N"] == float(np.abs(F).max())
        assert row["U_N"] == float(mutation(F).max())
        assert row["most_loaded"] == dyn.labels[k] and row["peak_sample"] == t + 1
        bounded = AllocationProblem(J, dyn.b, lower=-BOUND, upper=BOUND)
        try:
            bounded.check_bounds()
            assert row["feasible"] and row["least_violation_N"] == 0.0
        except InfeasibleError as err:
            assert not row["feasible"]
            assert row["first_infeasible_sample"] == err.sample + 1
            lbv = least_bound_violation(bounded)
            assert row["least_violation_N"] == pytest.approx(lbv.max(), rel=1e-6)


def test_feasible_cases_and_infeasible_ones(result):
    kinds = {(r["kind"], r["feasible"]) for r in result.rows}
    assert ("leg", True) in kinds and ("module", False) in kinds
    assert result.worst_module["feasible"] is False
    assert result.worst_leg["H_N"] == max(r["H_N"] for r in result.rows if r["kind"] == "leg")


def test_physics_of_a_failure(study, result):
    """The failed legs carry exactly 0, the others balance the wrench, and no failure lowers
    the intact min-max peak force; with symmetric bounds, feasible means H <= the bound and
    the least violation is H - bound."""
    dyn = inverse_dynamics(study.model, study.trajectory)
    intact = result.rows[0]["H_N"]
    for case, row in zip(fault_cases(study.model), result.rows, strict=True):
        F, _ = fault_forces(dyn.J, dyn.b, case.failed, study.settings)
        assert np.all(F[:, list(case.failed)] == 0.0)
        resid = np.abs(np.einsum("tik,tk->ti", dyn.J, F) - dyn.b).max()
        assert resid <= 1e-7 * np.abs(dyn.b).max()
        assert row["H_N"] >= intact * (1 - 1e-9)
        assert row["feasible"] == (row["H_N"] <= BOUND)
        assert row["least_violation_N"] == pytest.approx(max(row["H_N"] - BOUND, 0.0),
                                                         rel=1e-7, abs=1e-6)


def test_asymmetric_bounds_match_highs(client, tmp_path):
    """Bounds of equal half-width about a non-zero centre use the shifted min-max; it gives
    the least violation HiGHS finds."""
    model, traj = small_model("1x2"), small_trajectory(40)
    study = FaultStudy(model, traj, lower=-1500.0, upper=2500.0, kinds=("module",))
    res = run_fault_study(study, None, client=client)
    dyn = inverse_dynamics(model, traj)
    for case, row in zip(fault_cases(model, ("module",)), res.rows, strict=True):
        live = np.setdiff1d(np.arange(12), case.failed)
        lbv = least_bound_violation(AllocationProblem(dyn.J[:, :, live], dyn.b, lower=-1500.0,
                                                      upper=2500.0))
        assert row["least_violation_N"] == pytest.approx(lbv.max(), rel=1e-6, abs=1e-6)


def test_optional_methods_within_bounds(client):
    model, traj = small_model("1x2"), small_trajectory(40)
    study = FaultStudy(model, traj, lower=-BOUND, upper=BOUND, kinds=("module",),
                       methods=("penalty", "constrained"), w=100.0, max_mutation=200.0)
    res = run_fault_study(study, None, client=client)
    assert "penalty_H_N" in res.columns and "constrained_status" in res.columns
    intact = res.rows[0]
    assert intact["penalty_status"] == "optimal" and intact["constrained_status"] == "optimal"
    assert intact["constrained_U_N"] <= 200.0 * (1 + 1e-7)
    assert intact["constrained_H_N"] <= BOUND and intact["constrained_H_N"] >= intact["H_N"]
    for row in res.rows[1:]:  # the module failures of 1 x 2 exceed the bounds
        assert row["penalty_status"].startswith("infeasible") and row["penalty_H_N"] is None


def test_report_files(study, result, tmp_path):
    paths = write_fault_report(result, tmp_path)
    assert sorted(p.name for p in paths) == sorted(["faults.csv", "faults.md", "faults.png",
                                                    "summary.json"])
    assert (tmp_path / "faults.csv").read_text() == csv_text(result.columns, result.rows)
    md = (tmp_path / "faults.md").read_text()
    assert "worst single-leg failure" in md and "worst module failure" in md
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


# ----------------------------------------------------------------------------- command line
@pytest.mark.slow
def test_cli_faults(tmp_path, capfd):
    out = tmp_path / "out"
    code, stdout, err = run(["study", "faults", "--modules", "1x2", "--samples", "60",
                             "--upper", "2500", "--lower", "-2500", "--workers", "2",
                             "--out", str(out)], capfd)
    assert code == 0, err
    assert "worst single-leg failure: leg f" in stdout
    assert "worst module failure: module 1" in stdout and "infeasible from sample" in stdout
    assert {p.name for p in out.iterdir()} == {"cache", "faults.csv", "faults.md",
                                               "faults.png", "summary.json"}
    assert "Traceback" not in err and "distributed." not in err and "Warning" not in err
    # a rerun takes every case from the cache
    code, stdout, err = run(["study", "faults", "--modules", "1x2", "--samples", "60",
                             "--upper", "2500", "--lower", "-2500", "--out", str(out)], capfd)
    assert code == 0 and "0 computed" in stdout and "15 from the cache" in stdout


def test_cli_bad_study_key(tmp_path, capfd):
    study = tmp_path / "study.toml"
    study.write_text("[faults]\nmodules = \"1x2\"\nbounds = 3\n")
    out = tmp_path / "out"
    code, _, err = run(["study", "faults", "--study", str(study), "--out", str(out)], capfd)
    line = one_error_line(err)
    assert code == 2 and "study.toml" in line and "faults.bounds" in line
    assert not out.exists()


def test_cli_bad_study_value(tmp_path, capfd):
    study = tmp_path / "study.toml"
    study.write_text("[engine]\nworkers = 0\n")
    code, _, err = run(["study", "faults", "--study", str(study), "--out",
                        str(tmp_path / "o")], capfd)
    assert code == 2 and "engine.workers" in one_error_line(err)


@pytest.mark.parametrize("argv, needle", [
    (["--modules", "2y2"], "2y2"),
    (["--methods", "minmax,pso"], "--methods"),
    (["--methods", "constrained"], "--max-mutation"),
    (["--w", "5"], "--w"),
    (["--lower", "1,2,3"], "--lower"),
])
def test_cli_bad_input(tmp_path, capfd, argv, needle):
    out = tmp_path / "out"
    code, _, err = run(["study", "faults", *argv, "--out", str(out)], capfd)
    assert code == 2 and needle in one_error_line(err)
    assert not out.exists()


def test_cli_help(capfd):
    for kind in ("faults", "sizing"):
        with pytest.raises(SystemExit):
            from mcpm_cli.main import build_parser

            build_parser().parse_args(["study", kind, "--help"])
        text = capfd.readouterr().out
        assert "--scheduler" in text and "cache" in text and "--study" in text


def test_cli_does_not_import_dask_to_start():
    import subprocess
    import sys

    code = ("import sys; from mcpm_cli.main import build_parser; build_parser(); "
            "print(any(m == 'dask' or m.startswith(('dask.', 'distributed')) "
            "for m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True)
    assert out.stdout.strip() == "False"


def test_capacity_columns_are_the_margin_of_each_failure(client):
    """With capacity=True each row carries the smallest capacity margin of its case, as
    capacity_margin with the failed legs passive gives it."""
    from allocator.capacity import capacity_margin

    model, traj = small_model("1x2"), small_trajectory(40)
    study = FaultStudy(model, traj, lower=-BOUND, upper=BOUND, kinds=("module",),
                       capacity=True)
    res = run_fault_study(study, None, client=client)
    assert "margin_N" in res.columns
    dyn = inverse_dynamics(model, traj)
    for case, row in zip(fault_cases(model, ("module",)), res.rows, strict=True):
        cap = capacity_margin(dyn.J, dyn.b, -BOUND, BOUND, moment_length=model.moment_scale,
                              passive=case.failed)
        assert row["margin_N"] == pytest.approx(cap.margin.min(), rel=1e-12)
        assert row["margin_sample"] == cap.worst + 1
    assert res.rows[1]["margin_N"] < res.rows[0]["margin_N"]  # a module fails: less margin
    with pytest.raises(ValueError, match="finite lower and upper bounds"):
        run_fault_study(FaultStudy(model, traj, capacity=True), None, client=client)


@pytest.mark.parametrize("flag, value", [("--upper", "inf"), ("--lower", "-inf")])
def test_cli_capacity_needs_finite_bounds(tmp_path, capfd, flag, value):
    """With an infinite bound the capacity margin is unbounded (the legs could add any wrench
    along that side): --capacity then is bad input, one error line, exit 2, no output."""
    out = tmp_path / "out"
    code, stdout, err = run(["study", "faults", "--modules", "1x2", "--capacity", flag, value,
                             "--out", str(out)], capfd)
    assert code == 2
    assert "the capacity margin needs finite lower and upper bounds" in one_error_line(err)
    assert not out.exists() and stdout == ""
