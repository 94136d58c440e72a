"""The fastest move (:mod:`allocator.fastest`, :mod:`control.fastest`): the dynamics along a
path, the move's feasibility at the limit, and toppra on the zonotope's facets."""

from __future__ import annotations

import numpy as np
import pytest

from control.fastest import check_fastest, fastest_move
from dynamics import inverse_dynamics, paper_model, paper_trajectory
from dynamics.path import path_dynamics, path_of
from dynamics.trajectory import Trajectory

pytestmark = pytest.mark.slow


def test_path_dynamics_is_affine_in_sdd_and_quadratic_in_sd():
    model, traj = paper_model("1x2"), paper_trajectory()
    path = path_of(traj)
    s = np.linspace(0, 1, 9)
    J, a, b, c = path_dynamics(model, path, s)
    q, qs, qss = path(s)
    sd, sdd = 2.5, -0.7
    direct = inverse_dynamics(model, Trajectory(np.arange(9.0), q, qs * sd,
                                                qs * sdd + qss * sd**2)).b
    np.testing.assert_allclose(direct, a * sdd + b * sd**2 + c, rtol=1e-10, atol=1e-8)
    # the path runs through the trajectory: at s = k / 8 its samples (sd = span)
    np.testing.assert_allclose(q[-1], traj.q[-1], atol=1e-12)


@pytest.mark.parametrize("bound", [3000.0, 1500.0])
def test_the_fastest_move_is_feasible_and_one_percent_faster_is_not(bound):
    model = paper_model("2x2")
    res = fastest_move(model, paper_trajectory(), -bound, bound, grid=100)
    check = check_fastest(model, res, -bound, bound, faster=0.99)
    assert check["H_N"] <= bound * (1 + 1e-9)  # min-max within the bounds, every sample
    assert check["H_N"] > bound * (1 - 1e-6)  # ... and at them: nothing to spare
    assert check["gap"] < 1e-7
    assert check["faster_infeasible_sample"] is not None
    assert res.move.x[0] == 0.0 and res.move.x[-1] == 0.0  # rest to rest


def test_weaker_legs_take_longer():
    model = paper_model("2x2")
    fast = fastest_move(model, paper_trajectory(), -3000.0, 3000.0, grid=60).duration
    slow = fastest_move(model, paper_trajectory(), -1500.0, 1500.0, grid=60).duration
    assert slow > fast


def test_agrees_with_toppra_on_the_zonotope_facets():
    toppra = pytest.importorskip("toppra")
    pytest.importorskip("pycapacity")
    import logging

    import toppra.algorithm as algo
    import toppra.constraint as constraint
    from pycapacity.algorithms import hyper_plane_shift_method

    logging.getLogger("toppra").setLevel(logging.ERROR)
    model, traj, F, N = paper_model("1x2"), paper_trajectory(), 3000.0, 60
    path = path_of(traj)
    mine = fastest_move(model, traj, -F, F, grid=N)

    class Geometric(toppra.interpolator.AbstractGeometricPath):
        def __call__(self, ss, order=0):
            out = path(ss)[order]
            return out[0] if np.isscalar(ss) else out

        @property
        def dof(self):
            return 6

        @property
        def path_interval(self):
            return np.array([0.0, 1.0])

    def one(q, qd, qdd):
        return inverse_dynamics(model, Trajectory(np.zeros(1), q[None], qd[None], qdd[None]),
                                check=False)

    cache = {}

    def facets(q):
        key = q.tobytes()
        if key not in cache:
            J = one(q, np.zeros(6), np.zeros(6)).J[0]
            H, g = hyper_plane_shift_method(J, -F * np.ones(12), F * np.ones(12))
            cache[key] = np.asarray(H), np.asarray(g).ravel()
        return cache[key]

    cons = constraint.SecondOrderConstraint(
        lambda q, qd, qdd: one(q, qd, qdd).b[0], lambda q: facets(q)[0],
        lambda q: facets(q)[1], dof=6,
        discretization_scheme=constraint.DiscretizationType.Interpolation)
    inst = algo.TOPPRA([cons], Geometric(), gridpoints=np.linspace(0, 1, N + 1),
                       solver_wrapper="seidel")
    sdd, sd, _ = inst.compute_parameterization(0, 0)
    from allocator.fastest import grid_times

    theirs = grid_times(np.linspace(0, 1, N + 1), sd**2)[-1]
    assert mine.duration == pytest.approx(theirs, rel=1e-6)
    np.testing.assert_allclose(mine.move.x, sd**2, rtol=0, atol=1e-5 * mine.move.x.max())


def test_mcpm_plan_fastest_writes_a_trajectory_that_allocates(tmp_path, capfd):
    import json

    from _cli import one_error_line, run

    from dynamics import read_trajectory_csv

    out = tmp_path / "plan"
    code, stdout, _ = run(["plan", "--fastest", "--grid", "40", "--out", str(out)], capfd)
    assert code == 0 and "fastest  " in stdout
    s = json.loads((out / "fastest.json").read_text())
    ref = fastest_move(paper_model("1x2"), paper_trajectory(), -3000.0, 3000.0, grid=40)
    assert s["duration_s"] == pytest.approx(ref.duration, rel=1e-12)
    tr = read_trajectory_csv(out / "fastest.csv")
    assert len(tr) == 41 and tr.t[-1] == pytest.approx(ref.duration)
    code, _, _ = run(["allocate", "--trajectory", str(out / "fastest.csv"), "--method",
                      "minmax", "--lower", "-3000", "--upper", "3000", "--out",
                      str(tmp_path / "f.csv"), "--quiet"], capfd)
    assert code == 0
    for argv, message in ((["--upper", "inf"], "--upper: the fastest move needs finite"),
                          (["--lower", "10", "--upper", "10"], "--lower is not below --upper")):
        code, stdout, err = run(["plan", "--fastest", *argv, "--out", str(tmp_path / "x")],
                                capfd)
        assert code == 2 and message in one_error_line(err) and not (tmp_path / "x").exists()


def _move_1x2(grid=20, bound=3000.0):
    from control.fastest import limits

    model = paper_model("1x2")
    res = fastest_move(model, paper_trajectory(), -bound, bound, grid=grid)
    left, right = limits(res)
    F = []
    for side in (left, right):
        dyn = inverse_dynamics(model, side)
        F.append(dyn.least_norm())
    return model, res, left, right, F


def test_limits_differ_by_the_jump_of_the_path_acceleration():
    """At a grid point the left and right limits share the pose and the rate, and their
    accelerations are the one-sided derivatives of the move's rate (differences of
    ExactMove's rate just before and just after the point); at rest at both ends."""
    from control.fastest import ExactMove

    model, res, left, right, (FL, FR) = _move_1x2()
    mv = res.move
    np.testing.assert_array_equal(left.q, right.q)
    np.testing.assert_array_equal(left.qd, right.qd)
    ex = ExactMove(model, res, FL, FR)
    t = mv.t[1:-1]
    h = 1e-7 * float(np.min(np.diff(mv.t)))
    before = (ex.motion(t - 1e-3 * h)[1] - ex.motion(t - h)[1]) / (h - 1e-3 * h)
    after = (ex.motion(t + h)[1] - ex.motion(t)[1]) / h
    scale = np.abs(left.qdd).max()
    np.testing.assert_allclose(left.qdd[1:-1], before, rtol=0, atol=1e-5 * scale)
    np.testing.assert_allclose(right.qdd[1:-1], after, rtol=0, atol=1e-5 * scale)
    assert np.abs(left.qdd[1:-1] - right.qdd[1:-1]).max() > 0.1 * scale  # the jumps are real
    assert np.abs(left.qd[[0, -1]]).max() == 0.0


def test_exact_move_is_the_motion_and_its_forces_between_grid_points():
    """ExactMove's rate and acceleration are the time derivatives of its pose inside each
    interval (central differences), it meets the grid points' poses, and its forces produce
    the wrench at any time and tend to the given allocations at both ends of an interval."""
    from control.fastest import ExactMove

    model, res, left, right, (FL, FR) = _move_1x2()
    mv = res.move
    ex = ExactMove(model, res, FL, FR)
    i = np.arange(mv.u.size)
    t = mv.t[i] + 0.37 * np.diff(mv.t)
    h = 1e-6
    q, qd, qdd = ex.motion(t)
    qp, qdp, _ = ex.motion(t + h)
    qm, qdm, _ = ex.motion(t - h)
    np.testing.assert_allclose((qp - qm) / (2 * h), qd, rtol=0, atol=1e-6 * np.abs(qd).max())
    np.testing.assert_allclose((qdp - qdm) / (2 * h), qdd, rtol=0,
                               atol=1e-5 * np.abs(qdd).max())
    np.testing.assert_allclose(ex.motion(mv.t)[0], left.q, atol=1e-12)
    F = ex.forces(t)
    dyn = inverse_dynamics(model, Trajectory(t, q, qd, qdd))
    np.testing.assert_allclose(np.einsum("tij,tj->ti", dyn.J, F), dyn.b, rtol=0,
                               atol=1e-8 * np.abs(dyn.b).max())
    eps = 1e-9 * np.diff(mv.t)
    np.testing.assert_allclose(ex.forces(mv.t[:-1]), FR[:-1], atol=1e-6)
    np.testing.assert_allclose(ex.forces(mv.t[1:] - eps), FL[1:], atol=1e-3)
    # at rest outside the move: the static allocation at the ends
    np.testing.assert_allclose(ex.forces(np.array([-0.01])), FL[:1], atol=1e-6)
    np.testing.assert_allclose(ex.motion(np.array([mv.t[-1] + 0.01]))[1], 0.0, atol=0)


def test_the_cosimulation_confirms_the_move_at_the_left_limits_not_at_the_right():
    """The simulator's soft constraints need a few tens of time constants to follow a jump of
    the forces: at the left limits (the end of each interval of constant s'') the motion legs'
    forces agree with the allocation within the tolerances of ``mcpm cosim``; compared right
    after the jumps (the right limits) they do not."""
    pytest.importorskip("mujoco")
    from control.fastest import ExactMove
    from dynamics.cosim import CosimSettings, cosimulate

    model, res, left, right, (FL, FR) = _move_1x2(grid=8)
    assert np.diff(res.move.t).min() > 0.02  # long intervals: 200 time constants
    settings = CosimSettings(timestep=2.5e-5, time_constant=1e-4)
    ex = ExactMove(model, res, FL, FR)
    at_left = cosimulate(model, left, FL, between=ex, settings=settings)
    assert at_left.passed, at_left.failures()
    at_right = cosimulate(model, right, FR, between=ex, settings=settings)
    assert at_right.summary()["force_error_max_relative"] > 10 * at_left.tolerances.force_max


@pytest.mark.slow
def test_mcpm_plan_fastest_cosim_reports_the_confirmation(tmp_path, capfd):
    """``mcpm plan --fastest --cosim`` (1 x 2, 8 intervals): the co-simulation's summary in
    fastest.json, within the tolerances of ``mcpm cosim`` at the left limits, exit 0."""
    import json

    from _cli import run

    pytest.importorskip("mujoco")
    out = tmp_path / "plan"
    code, stdout, err = run(["plan", "--fastest", "--grid", "8", "--cosim", "--out", str(out)],
                            capfd)
    assert code == 0, err
    c = json.loads((out / "fastest.json").read_text())["cosim"]
    assert c["passed"] and c["samples"] == 9
    assert c["max_position_error_m"] < 1e-5 and c["max_attitude_error_rad"] < 1e-5
    assert c["force_error_max_relative"] < 1e-3
    assert "cosim    9 grid points" in stdout
