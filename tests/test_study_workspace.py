"""Wrench-feasible workspace slices (:mod:`studies.workspace`, ``mcpm study workspace``): each
pose's margin is the capacity margin of its static load, the boundary is where allocation
becomes infeasible, a pose out of the stroke is unreachable, and a rerun comes from the
cache."""

from __future__ import annotations

import json

import numpy as np
import pytest
from _cli import one_error_line, run
from _study_setup import local_client

from allocator import AllocationProblem, InfeasibleError, allocate
from allocator.capacity import capacity_margin
from dynamics import inverse_dynamics, paper_model
from dynamics.trajectory import Trajectory
from studies.workspace import WorkspaceStudy, run_workspace_study

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def client():
    with local_client(2) as c:
        yield c


def _static(model, pose):
    return inverse_dynamics(model, Trajectory(np.zeros(1), pose[None], np.zeros((1, 6)),
                                              np.zeros((1, 6))))


def test_margins_are_the_static_capacity_and_the_boundary_is_feasibility(client, tmp_path):
    model = paper_model("1x2")
    study = WorkspaceStudy(model, ("x", "phi_y"), ((-0.15, 0.15), (-0.3, 0.3)), (5, 4),
                           -2000.0, 2000.0)
    res = run_workspace_study(study, tmp_path / "cache", client=client)
    assert res.reachable.all()
    assert res.feasible.any() and not res.feasible.all()  # the slice crosses the boundary
    for i, j in [(0, 0), (2, 1), (2, 2), (4, 3)]:
        pose = model.home_pose.copy()
        pose[0] += res.u[i]
        pose[4] += res.v[j]
        dyn = _static(model, pose)
        ref = capacity_margin(dyn.J, dyn.b, -2000.0, 2000.0, moment_length=0.5).margin[0]
        assert res.margin[i, j] == pytest.approx(ref, rel=1e-12)
        problem = AllocationProblem(dyn.J, dyn.b, lower=-2000.0, upper=2000.0)
        if res.margin[i, j] < 0:
            with pytest.raises(InfeasibleError):
                allocate(problem, "minmax")
        else:
            assert allocate(problem, "minmax").H <= 2000.0 * (1 + 1e-9)
    again = run_workspace_study(study, tmp_path / "cache", client=client)
    assert again.engine.cached == 5 and again.engine.computed == 0
    np.testing.assert_array_equal(again.margin, res.margin)


def test_a_pose_out_of_the_stroke_is_unreachable(client):
    model = paper_model("1x2")
    study = WorkspaceStudy(model, ("z", "x"), ((-0.5, 0.0), (-0.01, 0.01)), (3, 2))
    res = run_workspace_study(study, None, client=client)
    assert not res.reachable[0].any()  # 0.5 m lower: the legs are shorter than their stroke
    assert np.isnan(res.margin[0]).all() and res.reachable[-1].all()


def test_mcpm_study_workspace_files_and_bad_input(tmp_path, capfd):
    out = tmp_path / "ws"
    code, stdout, _ = run(["study", "workspace", "--points", "3,3", "--workers", "1",
                           "--out", str(out)], capfd)
    assert code == 0 and "poses reachable" in stdout
    s = json.loads((out / "summary.json").read_text())
    assert s["axes"] == ["x", "y"] and s["reachable"] == 9
    assert (out / "workspace.png").stat().st_size > 10_000
    for argv, message in ((["--axes", "x,x"], "--axes x,x: two different ones"),
                          (["--ranges", "0.1,-0.1,0,1"], "each range needs LO < HI"),
                          (["--points", "1,3"], "--points 1,3: two integers from 2"),
                          (["--acceleration", "1,2"], "--acceleration 1,2: expected 6")):
        code, stdout, err = run(["study", "workspace", *argv, "--out", str(tmp_path / "x")],
                                capfd)
        assert code == 2 and message in one_error_line(err), err
        assert not (tmp_path / "x").exists()


@pytest.mark.parametrize("argv, message", [
    (["--lower", "100", "--upper", "-100"], "--lower is above --upper for leg f11_1"),
    (["--upper", "inf"], "--upper: the capacity margin needs finite force bounds"),
    (["--lower", "-inf"], "--lower: the capacity margin needs finite force bounds"),
])
def test_mcpm_study_workspace_needs_ordered_finite_bounds(tmp_path, capfd, argv, message):
    """The margin is a box the legs can still add between their bounds: with a lower bound
    above the upper one there is no force at all, with an infinite bound the margin is not
    bounded. Either is bad input: one error line, exit 2, no output folder."""
    out = tmp_path / "ws"
    code, stdout, err = run(["study", "workspace", *argv, "--out", str(out)], capfd)
    assert code == 2 and message in one_error_line(err), err
    assert not out.exists() and stdout == ""
