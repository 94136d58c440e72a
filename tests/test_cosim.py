"""Forward co-simulation in MuJoCo (:mod:`dynamics.cosim`, ``mcpm cosim``).

MuJoCo is an independent engine: when six legs follow the motion and the others are driven by
an allocation, the forces MuJoCo needs on the six must be the allocated ones if, and only if,
the allocation is dynamically consistent with our model. The tests check the accuracy the
physics allows, that a wrong allocation is caught (and by how much), and the input contract.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from allocator import AllocationProblem, allocate
from dynamics import inverse_dynamics, paper_model, paper_trajectory, sinusoidal_trajectory
from dynamics.cosim import (
    CosimTolerances,
    cosimulate,
    motion_legs_of,
    open_loop,
    predicted_growth_rate,
)
from dynamics.errors import CosimError, ForceFileError
from dynamics.forcefile import read_force_csv

TOL = CosimTolerances()


def _penalty(model, traj, w=500.0):
    dyn = inverse_dynamics(model, traj)
    return allocate(AllocationProblem(dyn.J, dyn.b), "penalty", w=w, horizon="step").forces


def _faster(speed: float):
    """Eq. (27) run ``speed`` times faster (same path, same 628 samples)."""
    t = 0.1 * np.arange(1, 629) / speed
    return sinusoidal_trajectory(t, [0.010, 0.007, 0.003, 0.10, 0.07, 0.03], 0.1 * speed,
                                 offset=[0, 0, 0.778, 0, 0, 0])


@pytest.fixture(scope="module")
def paper_runs():
    """The paper's set-up on Eq. (27): penalty w = 500, the last module motion-driven."""
    out = {}
    for layout in ("1x2", "2x2"):
        model, traj = paper_model(layout), paper_trajectory()
        F = _penalty(model, traj)
        out[layout] = (model, traj, F, cosimulate(model, traj, F))
    return out


@pytest.mark.slow
@pytest.mark.parametrize("layout", ["1x2", "2x2"])
def test_paper_setup_confirms_the_allocation(paper_runs, layout):
    """Pose within 0.01 mm and 0.01 mrad over the whole 62.8 s; the motion legs' forces
    within 0.1 % of max |F| (max) and 0.02 % (RMS) of the allocated ones."""
    model, traj, F, r = paper_runs[layout]
    s = r.summary()
    assert r.passed, r.failures()
    assert s["max_position_error_m"] <= 1e-5 and s["max_attitude_error_rad"] <= 1e-5
    assert s["force_error_max_relative"] <= 1e-3 and s["force_error_rms_relative"] <= 2e-4
    assert list(r.motion_legs) == list(motion_legs_of(model))  # the last module by default
    assert r.labels[0].startswith("f" + "".join(map(str, model.module_indices[-1])))
    np.testing.assert_allclose(r.forces_alloc, F[:, r.motion_legs])
    assert s["duration_s"] == pytest.approx(62.7)


@pytest.mark.slow
@pytest.mark.parametrize("layout", ["1x2", "2x2"])
def test_ten_times_faster_trajectory_is_confirmed(layout):
    model, traj = paper_model(layout), _faster(10.0)
    r = cosimulate(model, traj, _penalty(model, traj))
    assert r.passed, r.failures()


@pytest.mark.slow
def test_another_valid_allocation_passes_with_its_own_forces(paper_runs):
    """Min-max forces (another method) are confirmed too; the motion legs then carry the
    min-max allocation's forces, not the penalty one's."""
    model, traj, F_pen, _ = paper_runs["1x2"]
    dyn = inverse_dynamics(model, traj)
    F_mm = allocate(AllocationProblem(dyn.J, dyn.b), "minmax").forces
    r = cosimulate(model, traj, F_mm)
    assert r.passed, r.failures()
    legs = r.motion_legs
    own = np.abs(r.forces_sim - F_mm[:, legs]).max()
    other = np.abs(r.forces_sim - F_pen[:, legs]).max()
    assert own <= 1e-3 * np.abs(F_mm).max() and other >= 100 * own


@pytest.mark.slow
def test_one_newton_on_a_force_leg_shows_in_the_motion_legs(paper_runs):
    """+1 N on one force-driven leg: the motion legs must take the change of wrench, so their
    force error is of the order of 1 N and equals ``-J_m^-1 J_k`` of our own Jacobian (the
    engine's response to a known perturbation, against the model's)."""
    model, traj, F, base = paper_runs["1x2"]
    k = 2  # a leg of module 11 (force-driven)
    F1 = F.copy()
    F1[:, k] += 1.0
    r = cosimulate(model, traj, F1)
    dyn = inverse_dynamics(model, traj)
    legs = r.motion_legs
    predicted = -np.linalg.solve(dyn.J[:, :, legs], dyn.J[:, :, k:k + 1])[..., 0]  # (T, 6)
    change = r.forces_sim - base.forces_sim
    assert 0.2 <= np.abs(change).max() <= 5.0
    np.testing.assert_allclose(change, predicted, atol=2e-3)  # measured: 1.6e-4 N
    assert not r.passed  # 1 N on one leg of 1.7 kN is caught (by the RMS tolerance)


@pytest.mark.slow
def test_forces_of_another_payload_fail_with_a_clear_report(paper_runs):
    """Forces allocated for a 900 kg payload do not drive the 1000 kg machine."""
    from dataclasses import replace

    model, traj, _, _ = paper_runs["1x2"]
    lighter = replace(model, load=replace(model.load, mass=900.0))
    r = cosimulate(model, traj, _penalty(lighter, traj))
    fails = r.failures()
    assert not r.passed
    assert any("motion-leg force error" in f and "of max |F|" in f for f in fails)
    # the error is the missing weight, shared by the motion legs: hundreds of newtons
    assert np.abs(r.force_error).max() > 50.0


def test_exactly_six_motion_legs_are_required():
    model, traj = paper_model("2x2"), paper_trajectory(n_samples=20)
    F = np.zeros((len(traj), model.n_legs))
    with pytest.raises(CosimError, match="exactly six"):
        cosimulate(model, traj, F, motion_legs=range(12))
    with pytest.raises(CosimError, match="not in the 2 x 2 layout"):
        cosimulate(model, traj, F, "31")
    with pytest.raises(CosimError, match="shape"):
        cosimulate(model, traj, F[:, :12])


def test_motion_module_selection():
    model = paper_model("2x2")
    assert list(motion_legs_of(model)) == list(range(18, 24))
    assert list(motion_legs_of(model, "12")) == list(range(6, 12))
    assert list(motion_legs_of(model, (2, 1))) == list(range(12, 18))


@pytest.mark.slow
@pytest.mark.parametrize("layout", ["1x2", "2x2"])
def test_open_loop_drift_grows_at_the_linearised_rate(layout):
    """Every leg force-driven: the platform leaves the path exponentially, at the rate our own
    model predicts by linearisation under fixed leg forces (MuJoCo against dynamics)."""
    model, traj = paper_model(layout), paper_trajectory()
    F = _penalty(model, traj)
    r = open_loop(model, traj, F, drift_limit=1e-3)
    assert r.drift_time is not None and 0.5 < r.drift_time < 3.0
    assert r.growth_rate == pytest.approx(r.predicted_rate, rel=0.03)
    assert r.predicted_rate == pytest.approx(predicted_growth_rate(model, traj, F), rel=1e-12)


# ------------------------------------------------------------------ force files and the CLI
def _write_forces(path, labels, t, F):
    from dynamics.trajectory import write_csv_atomic

    write_csv_atomic(path, ["t", *labels], np.column_stack([t, F]))


def test_force_file_round_trip_and_mismatches(tmp_path):
    model, traj = paper_model("1x2"), paper_trajectory(n_samples=30)
    F = np.arange(30 * 12, dtype=float).reshape(30, 12)
    good = tmp_path / "f.csv"
    _write_forces(good, model.leg_labels, traj.t, F)
    np.testing.assert_array_equal(read_force_csv(good, model.leg_labels, traj.t), F)
    other = paper_model("2x2")
    bad = tmp_path / "layout.csv"
    _write_forces(bad, other.leg_labels, traj.t, np.zeros((30, 24)))
    with pytest.raises(ForceFileError, match="24 leg columns, the model has 12"):
        read_force_csv(bad, model.leg_labels, traj.t)
    with pytest.raises(ForceFileError, match="30 rows, the trajectory has 29"):
        read_force_csv(good, model.leg_labels, traj.t[:-1])
    with pytest.raises(ForceFileError, match="row 1.*time base"):
        read_force_csv(good, model.leg_labels, traj.t + 0.05)
    renamed = tmp_path / "renamed.csv"
    _write_forces(renamed, [*model.leg_labels[:-1], "f13_6"], traj.t, F)
    with pytest.raises(ForceFileError, match="leg column 12 is 'f13_6'"):
        read_force_csv(renamed, model.leg_labels, traj.t)


@pytest.mark.parametrize("case, message", [
    ("layout", "leg columns"), ("rows", "rows, the trajectory has"), ("time", "time base"),
])
def test_cli_force_file_mismatch_is_bad_input(tmp_path, capsys, case, message):
    from mcpm_cli.main import main

    model, traj = paper_model("1x2"), paper_trajectory()
    path = tmp_path / "f.csv"
    if case == "layout":
        _write_forces(path, paper_model("2x2").leg_labels, traj.t, np.zeros((len(traj), 24)))
    elif case == "rows":
        _write_forces(path, model.leg_labels, traj.t[:-1], np.zeros((len(traj) - 1, 12)))
    else:
        _write_forces(path, model.leg_labels, traj.t * 1.01, np.zeros((len(traj), 12)))
    out = tmp_path / "out"
    assert main(["cosim", "--forces", str(path), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error:") and message in err[0]
    assert not out.exists()


@pytest.mark.slow
def test_cli_from_a_file_from_pso_and_inline(tmp_path, capsys):
    """``mcpm allocate`` writes a force file that ``mcpm cosim`` confirms; the PSO's forces
    and an inline exact allocation are confirmed too; the report files are written."""
    from mcpm_cli.main import main

    forces = tmp_path / "F.csv"
    assert main(["allocate", "--method", "penalty", "--w", "500", "--out", str(forces),
                 "--quiet"]) == 0
    runs = {"file": ["--forces", str(forces)],
            "pso": ["--method", "penalty", "--w", "500", "--optimizer", "pso"],
            "inline": ["--method", "minmax"]}
    for name, argv in runs.items():
        out = tmp_path / name
        assert main(["cosim", *argv, "--out", str(out)]) == 0, capsys.readouterr().err
        summary = json.loads((out / "cosim.json").read_text())
        assert summary["passed"] and summary["failures"] == []
        assert summary["max_position_error_m"] <= 1e-5
        data = np.loadtxt(out / "cosim.csv", delimiter=",", skiprows=1)
        assert data.shape == (628, 1 + 12 + 2 + 12)
        for fig in ("fig_cosim_pose.png", "fig_cosim_forces.png"):
            assert (out / fig).read_bytes()[:4] == b"\x89PNG"
    assert "file" in json.loads((tmp_path / "file" / "cosim.json").read_text())["source"]


@pytest.mark.slow
def test_cli_inconsistent_forces_exit_1_with_the_report(tmp_path, capsys):
    from dataclasses import replace

    from mcpm_cli.main import main

    model, traj = paper_model("1x2"), paper_trajectory()
    F = _penalty(replace(model, load=replace(model.load, mass=900.0)), traj)
    path = tmp_path / "F.csv"
    _write_forces(path, model.leg_labels, traj.t, F)
    out = tmp_path / "out"
    assert main(["cosim", "--forces", str(path), "--out", str(out)]) == 1
    err = capsys.readouterr().err
    assert "error: co-simulation does not confirm the forces" in err
    assert not json.loads((out / "cosim.json").read_text())["passed"]


@pytest.mark.parametrize("text, message", [
    ("", "empty file"),
    ("time,f11_1\n0.1,1\n", "the first column must be 't'"),
    ("HEADER\n0.1,1,2\n", "row 1: 3 values, expected 13"),
    ("HEADER\n0.1,1,2,3,4,5,6,7,8,9,10,11,nan\n", "row 1, column 'f12_6': not a finite number"),
    ("HEADER\n0.1,1,2,3,4,5,6,7,8,9,10,11,abc\n", "not a finite number: 'abc'"),
    ("HEADER\n\n0.2,1,2,3,4,5,6,7,8,9,10,11,12\n", "row 1: empty line inside the data"),
])
def test_force_file_bad_content_names_the_problem(tmp_path, text, message):
    model = paper_model("1x2")
    path = tmp_path / "f.csv"
    path.write_text(text.replace("HEADER", ",".join(["t", *model.leg_labels])))
    t = np.array([0.1, 0.2]) if "empty line" in message else np.array([0.1])
    with pytest.raises(ForceFileError, match=message):
        read_force_csv(path, model.leg_labels, t)


def test_cosim_bad_forces_and_settings_are_named():
    from dataclasses import replace

    from dynamics.cosim import CosimSettings

    model, traj = paper_model("1x2"), paper_trajectory(n_samples=20)
    F = _penalty(model, traj)
    bad = F.copy()
    bad[4, 7] = np.nan
    with pytest.raises(CosimError, match="force of leg f12_2 at sample 5 is not finite"):
        cosimulate(model, traj, bad)
    strict = replace(model, max_condition=1.0)  # every Jacobian is worse conditioned than 1
    with pytest.raises(CosimError, match="ill-conditioned at sample 1"):
        cosimulate(strict, traj, F)
    with pytest.raises(CosimError, match="at least 2 samples"):
        cosimulate(model, paper_trajectory(n_samples=1), F[:1])
    with pytest.raises(CosimError, match="drift limit must be > 0"):
        open_loop(model, traj, F, drift_limit=0.0)
    for kw, field in (({"timestep": 0.0}, "timestep"), ({"impedance": 1.0}, "impedance"),
                      ({"integrator": "leapfrog"}, "integrator")):
        with pytest.raises(ValueError, match=f"CosimSettings.{field}"):
            CosimSettings(**kw)


def test_a_diverging_simulation_is_an_error_not_a_result(tmp_path, monkeypatch, caplog):
    """Forces a million times too large throw the platform off: the run stops with
    SimulationError naming the sample instead of returning numbers; MuJoCo's own warnings go
    to logging, not to a MUJOCO_LOG.TXT in the current directory."""
    from dynamics.errors import SimulationError

    monkeypatch.chdir(tmp_path)
    model, traj = paper_model("1x2"), paper_trajectory(n_samples=10)
    F = 1e6 * _penalty(model, traj)
    with caplog.at_level("INFO", logger="dynamics.cosim"):
        with pytest.raises(SimulationError, match="diverged before sample"):
            cosimulate(model, traj, F)
    assert "MuJoCo: Nan, Inf or huge value" in caplog.text
    assert not (tmp_path / "MUJOCO_LOG.TXT").exists()


def test_motion_and_forces_given_between_samples_replace_the_interpolants():
    """``between`` hands the co-simulation the motion and the forces between samples: given
    the interpolants it would build itself, the run is the same to the last bit; given forces
    that are wrong between samples, the motion legs see it at the next sample."""
    from scipy.interpolate import CubicSpline

    from dynamics.cosim import _Path

    model, traj = paper_model("1x2"), paper_trajectory(n_samples=30)
    F = _penalty(model, traj)

    class Between:
        motion = _Path(traj)
        spline = CubicSpline(traj.t, F, axis=0)

        def __init__(self, bias=0.0):
            self.bias = bias

        def forces(self, t):
            return self.spline(t) + self.bias

    ref = cosimulate(model, traj, F)
    same = cosimulate(model, traj, F, between=Between())
    np.testing.assert_array_equal(same.forces_sim, ref.forces_sim)
    off = cosimulate(model, traj, F, between=Between(bias=50.0))
    assert np.abs(off.force_error).max() > 100 * np.abs(ref.force_error).max()
