"""``mcpm cosim --closed-loop``: its files, its figures, and the input contract (one
``error:`` line, exit 2, no output; a diverged run: exit 1 and its report)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from _cli import one_error_line, run

pytestmark = pytest.mark.slow


def test_a_run_writes_its_files_and_figures(tmp_path, capfd):
    out = tmp_path / "cl"
    code, stdout, _ = run(["cosim", "--closed-loop", "--duration", "1.2", "--method",
                           "minmax", "--out", str(out)], capfd)
    assert code == 0
    assert "after the first second" in stdout
    data = np.genfromtxt(out / "closed_loop.csv", delimiter=",", names=True)
    assert data.size == 1200 and np.allclose(np.diff(data["t"]), 1e-3)
    s = json.loads((out / "closed_loop.json").read_text())
    assert s["policy"] == "minmax" and s["ticks"] == 1200
    # the summary's figures are those of the time series after the first second
    late = data["t"] >= data["t"][0] + 1.0 - 1e-12
    assert s["attitude_error_max_urad"] == pytest.approx(data["attitude_error_urad"][late].max())
    for fig in ("fig_closed_loop_error.png", "fig_closed_loop_forces.png"):
        assert (out / fig).stat().st_size > 10_000


def test_a_failure_reports_the_intact_run_and_the_return(tmp_path, capfd):
    out = tmp_path / "cl"
    code, stdout, _ = run(["cosim", "--closed-loop", "--duration", "1.0", "--fail-leg",
                           "f11_1", "--fail-time", "0.4", "--no-integral", "--out", str(out)],
                          capfd)
    assert code == 0 and "failure  leg f11_1 at 0.4 s" in stdout
    s = json.loads((out / "closed_loop.json").read_text())
    assert s["failure"]["leg"] == 0 and s["intact"]["ticks"] == 1000
    assert s["failure"]["peak_position_error_um"] > 100 * s["intact"]["position_error_max_um"]


def test_a_plan_from_mcpm_allocate_is_the_feedforward(tmp_path, capfd):
    plan = tmp_path / "plan.csv"
    assert run(["allocate", "--method", "penalty", "--horizon", "trajectory", "--out",
                str(plan), "--quiet"], capfd)[0] == 0
    out = tmp_path / "cl"
    code, stdout, _ = run(["cosim", "--closed-loop", "--forces", str(plan), "--duration",
                           "0.5", "--out", str(out)], capfd)
    assert code == 0 and "plan from" in stdout
    assert json.loads((out / "closed_loop.json").read_text())["policy"] == "plan"


def test_a_diverged_run_exits_1_with_its_report(tmp_path, capfd):
    # actuators that cannot carry the load: the platform falls until MuJoCo gives up
    out = tmp_path / "cl"
    code, _, err = run(["cosim", "--closed-loop", "--duration", "3", "--force-limit", "200",
                        "--out", str(out)], capfd)
    assert code == 1
    assert one_error_line(err.replace(f"wrote    {out}\n", "")).startswith(
        "error: the simulation diverged after t = ")
    s = json.loads((out / "closed_loop.json").read_text())
    assert s["stopped"].startswith("the simulation diverged") and 0 < s["ticks"] < 3000


@pytest.mark.parametrize("argv, message", [
    (["--fail-leg", "12"], "--fail-leg 12: out of range; the 1 x 2 layout has legs 0 to 11"),
    (["--fail-leg", "f99_1"], "--fail-leg f99_1: not a leg label"),
    (["--fail-leg", "3", "--fail-time", "70"], "--fail-time 70: outside the run"),
    (["--fail-time", "1"], "--fail-time needs --fail-leg"),
    (["--control-rate", "1500"], "must be a whole number of --timestep"),
    (["--bandwidth", "80"], "the loop is unstable"),
    (["--duration", "100"], "--duration 100: longer than the trajectory"),
    (["--open-loop"], "--open-loop does not apply to --closed-loop"),
    (["--optimizer", "pso"], "--optimizer does not apply to --closed-loop"),
    (["--compare", "--method", "minmax"], "--method does not apply to --compare"),
    (["--method", "constrained"], "--method constrained needs --max-mutation"),
])
def test_bad_closed_loop_input_is_one_error_line(tmp_path, capfd, argv, message):
    out = tmp_path / "cl"
    code, stdout, err = run(["cosim", "--closed-loop", "--duration", "0.2", *argv, "--out",
                             str(out)], capfd)
    assert code == 2, err
    assert message in one_error_line(err)
    assert not out.exists() and not stdout


def test_closed_loop_options_need_closed_loop(tmp_path, capfd):
    code, _, err = run(["cosim", "--lag", "0.01", "--out", str(tmp_path / "o")], capfd)
    assert code == 2 and "--lag applies to --closed-loop" in one_error_line(err)


def test_a_plan_below_the_control_rate_or_of_another_layout(tmp_path, capfd):
    plan = tmp_path / "plan.csv"
    assert run(["allocate", "--method", "penalty", "--horizon", "trajectory", "--out",
                str(plan), "--quiet"], capfd)[0] == 0
    out = tmp_path / "cl"
    code, _, err = run(["cosim", "--closed-loop", "--forces", str(plan), "--control-rate",
                        "5", "--timestep", "0.001", "--out", str(out)], capfd)
    assert code == 2
    assert "--control-rate 5 Hz is below the sample rate of the plan (10 Hz)" in \
        one_error_line(err)
    code, _, err = run(["cosim", "--closed-loop", "--modules", "2x2", "--forces", str(plan),
                        "--out", str(out)], capfd)
    assert code == 2 and one_error_line(err)
    assert not out.exists()
