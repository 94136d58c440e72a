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
