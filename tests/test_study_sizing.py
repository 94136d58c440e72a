"""Sizing study: each cell equals its plain allocations, the constrained H is never below the
min-max H and meets K, a cell that cannot be solved is reported while the others complete,
and the command line reads a TOML study file."""

from __future__ import annotations

import numpy as np
import pytest
from _study_setup import local_client, small_model, small_trajectory

from allocator import AllocationProblem, allocate
from dynamics import inverse_dynamics
from mcpm_cli.main import main
from studies.sizing import SizingStudy, run_sizing_study, scaled_model, scaled_trajectory

K = 40.0  # [N] per sample of the 60-sample trajectory


@pytest.fixture(scope="module")
def client():
    with local_client(2) as c:
        yield c


@pytest.fixture(scope="module")
def result(client):
    study = SizingStudy(small_model(), small_trajectory(60), layouts=((1, 2), (2, 2)),
                        payload_kg=(500.0, 1000.0), speed=(1.0, 20.0), max_mutation=(K,),
                        rating=1000.0)
    return run_sizing_study(study, None, client=client)


def test_cells_equal_plain_allocations(result):
    assert result.engine.complete and result.engine.failed == 0 and len(result.rows) == 8
    study = result.study
    for row in result.rows:
        layout = tuple(int(v) for v in row["layout"].split("x"))
        model = scaled_model(study.model, layout, row["payload_kg"])
        dyn = inverse_dynamics(model, scaled_trajectory(study.trajectory, row["speed"]))
        problem = AllocationProblem(dyn.J, dyn.b)
        mm = allocate(problem, "minmax", settings=study.settings)
        assert row["minmax_H_N"] == float(np.abs(mm.forces).max())
        assert row["constrained_status"] == "optimal"
        assert row["constrained_H_N"] >= row["minmax_H_N"] * (1 - 1e-7)
        assert row["constrained_U_N"] <= K * (1 + 1e-7)
        assert row["minmax_ok"] == (row["minmax_H_N"] <= 1000.0)
        assert row["constrained_ok"] == (row["constrained_H_N"] <= 1000.0)
    one = result.rows[0]
    dyn = inverse_dynamics(scaled_model(study.model, (1, 2), 500.0), study.trajectory)
    c = allocate(AllocationProblem(dyn.J, dyn.b), "constrained", max_mutation=K,
                 settings=study.settings)
    assert one["constrained_H_N"] == pytest.approx(float(np.abs(c.forces).max()), rel=1e-9)


def test_more_payload_more_modules(result):
    H = {(r["layout"], r["payload_kg"], r["speed"]): r["minmax_H_N"] for r in result.rows}
    for lay in ("1x2", "2x2"):
        assert H[(lay, 1000.0, 1.0)] > H[(lay, 500.0, 1.0)]
    assert H[("2x2", 1000.0, 1.0)] < H[("1x2", 1000.0, 1.0)]


def test_payload_and_speed_scaling():
    model = scaled_model(small_model(), (2, 3), 250.0)
    assert (model.rows, model.cols) == (2, 3) and model.load.mass == 250.0
    np.testing.assert_allclose(model.load.inertia, small_model().load.inertia / 4)
    traj = small_trajectory(20)
    fast = scaled_trajectory(traj, 4.0)
    np.testing.assert_array_equal(fast.q, traj.q)
    np.testing.assert_allclose(fast.t, traj.t / 4)
    np.testing.assert_allclose(fast.qdd, 16 * traj.qdd)


def test_a_cell_that_fails_is_reported(client):
    """A payload of 1e308 kg overflows the wrench: that cell fails with its error (naming
    the sample) and the other completes."""
    study = SizingStudy(small_model(), small_trajectory(40), layouts=((1, 2),),
                        payload_kg=(1000.0, 1e308), max_mutation=(K,))
    res = run_sizing_study(study, None, client=client)
    assert res.engine.complete and res.engine.failed == 1
    ok, bad = res.rows
    assert ok["status"] == "ok" and ok["constrained_H_N"] > 0
    assert bad["status"] == "error" and bad["error"].startswith("NonFiniteError: sample 1")
    assert bad["minmax_ok"] is None and bad["constrained_ok"] is None


def test_bad_grid_values():
    for kw, key in (({"speed": (0.0,)}, "speed"), ({"payload_kg": (-1.0,)}, "payload_kg"),
                    ({"rating": float("nan")}, "rating"), ({"layouts": ()}, "layouts")):
        with pytest.raises(ValueError, match=key):
            SizingStudy(small_model(), small_trajectory(10), **kw)


@pytest.mark.slow
def test_cli_sizing_from_a_study_file(tmp_path, capfd):
    study = tmp_path / "study.toml"
    study.write_text('[sizing]\nsamples = 40\nlayouts = ["1x2", "2x2"]\npayload_kg = [1000.0]\n'
                     'max_mutation = [40.0]\nrating = 1200.0\n[engine]\nworkers = 2\n')
    out = tmp_path / "out"
    code = main(["study", "sizing", "--study", str(study), "--out", str(out)])
    cap = capfd.readouterr()
    assert code == 0, cap.err
    assert {p.name for p in out.iterdir()} == {"cache", "sizing.csv", "sizing.md",
                                               "sizing_feasibility.png", "sizing_peak.png",
                                               "summary.json"}
    lines = (out / "sizing.csv").read_text().splitlines()
    assert len(lines) == 3 and lines[1].startswith("1x2,1000.0,1.0,40.0,")
    assert "Traceback" not in cap.err and "distributed." not in cap.err


def test_cli_sizing_bad_input(tmp_path, capfd):
    for argv, needle in ((["--speed", "0"], "--speed"), (["--layouts", "1x2,0x2"], "0x2"),
                         (["--payload", "a"], "--payload")):
        code = main(["study", "sizing", *argv, "--out", str(tmp_path / "o")])
        err = capfd.readouterr().err.strip().splitlines()
        assert code == 2 and len(err) == 1 and err[0].startswith("error:") and needle in err[0]
    assert not (tmp_path / "o").exists()
