"""Leg-length Jacobian and leg-rate kinematics against finite differences.

Every expected value here is computed from the raw geometry (``model.base_joints``,
``model.platform_joints``, a rotation matrix built in this file) and finite differences; the code
under test only supplies ``J``, ``L``, ``Ld``, ``Ldd`` and ``omega``/``alpha``.

* ``J``: the pose is perturbed by a small world-frame twist ``xi = (v, omega)`` (``P`` translated
  by ``h v``, the platform rotated by ``exp(h [omega])`` about ``P``); the central difference
  ``(L(+h) - L(-h)) / 2h`` must equal ``J^T xi`` (seen: ~1e-11 m/s per unit twist).
* ``Ld``, ``Ldd`` along a sinusoidal trajectory: 8th-order central differences of leg lengths
  computed from the analytic pose function.
* ``omega``: ``skew(omega) = Rdot R^T`` with ``Rdot`` by central differences; ``alpha`` likewise
  from differences of ``omega``.
"""

from __future__ import annotations

import numpy as np
import pytest
from _reference import AMP, HOME, OMEGA, PHASE, expm_so3, fd1, fd2, pose, rot

from dynamics import Trajectory, leg_kinematics, paper_model, sinusoidal_trajectory

LAYOUTS = ["1x1", "1x2", "2x2", "2x3"]

# 8th-order central first-derivative stencil: f'(t) ~ sum_k c_k (f(t+kh) - f(t-kh)) / h
# 8th-order central second-derivative stencil: f'' ~ (c0 f(t) + sum_k c_k (f(t+kh)+f(t-kh)))/h^2




def lengths(model, p, R):
    b = p + model.platform_joints @ R.T
    return np.linalg.norm(b - model.base_joints, axis=1)


def random_poses(rng, n):
    d = rng.uniform(-1, 1, (n, 6)) * np.array([0.03, 0.03, 0.03, 0.08, 0.08, 0.08])
    return HOME + d


def static_traj(q):
    q = np.atleast_2d(q)
    return Trajectory(np.arange(q.shape[0], dtype=float), q, np.zeros_like(q), np.zeros_like(q))


@pytest.mark.parametrize("layout", LAYOUTS)
def test_jacobian_matches_twist_finite_differences(layout):
    model = paper_model(layout)
    rng = np.random.default_rng(1234 + len(layout) + model.n_legs)
    poses = random_poses(rng, 8)
    kin = leg_kinematics(model, static_traj(poses))
    h = 1e-6
    worst = 0.0
    for t, q in enumerate(poses):
        p, R = q[:3], rot(q[3:])
        np.testing.assert_allclose(kin.R[t], R, atol=1e-14)
        for _ in range(4):
            v = rng.normal(size=3)
            w = rng.normal(size=3)
            Lp = lengths(model, p + h * v, expm_so3(h * w) @ R)
            Lm = lengths(model, p - h * v, expm_so3(-h * w) @ R)
            fd = (Lp - Lm) / (2 * h)
            xi = np.concatenate([v, w])
            err = np.abs(kin.J[t].T @ xi - fd).max() / np.linalg.norm(xi)
            worst = max(worst, err)
    assert worst < 1e-8, worst


@pytest.mark.parametrize("layout", LAYOUTS)
def test_jacobian_columns_are_unit_wrenches(layout):
    """Column k is (s_k, r_k x s_k) with s_k a unit vector from a_k to b_k."""
    model = paper_model(layout)
    rng = np.random.default_rng(7)
    poses = random_poses(rng, 3)
    kin = leg_kinematics(model, static_traj(poses))
    for t, q in enumerate(poses):
        R = rot(q[3:])
        r = model.platform_joints @ R.T
        d = q[:3] + r - model.base_joints
        s = d / np.linalg.norm(d, axis=1, keepdims=True)
        np.testing.assert_allclose(kin.J[t][:3].T, s, atol=1e-13)
        np.testing.assert_allclose(kin.J[t][3:].T, np.cross(r, s), atol=1e-13)
        np.testing.assert_allclose(kin.L[t], np.linalg.norm(d, axis=1), atol=1e-13)


# ---------------------------------------------------------------- along a trajectory








@pytest.mark.parametrize("layout", ["1x1", "2x3"])
def test_leg_rates_match_finite_differences(layout):
    model = paper_model(layout)
    ts = np.linspace(0.05, 1.0, 7)
    traj = sinusoidal_trajectory(ts, AMP, OMEGA, HOME, PHASE)
    kin = leg_kinematics(model, traj)

    def L_of(t):
        q = pose(t)
        return lengths(model, q[:3], rot(q[3:]))

    for i, t in enumerate(ts):
        np.testing.assert_allclose(kin.L[i], L_of(t), atol=1e-13)
        Ld = fd1(L_of, t, 1e-3)
        Ldd = fd2(L_of, t, 1e-3)
        scale_d, scale_dd = np.abs(Ld).max(), np.abs(Ldd).max()
        assert scale_d > 1e-2 and scale_dd > 0.5  # the motion is fast, the test is not vacuous
        assert np.abs(kin.Ld[i] - Ld).max() < 1e-9 * scale_d
        assert np.abs(kin.Ldd[i] - Ldd).max() < 1e-7 * scale_dd


def test_angular_velocity_matches_rotation_differences():
    ts = np.linspace(0.05, 1.0, 9)
    traj = sinusoidal_trajectory(ts, AMP, OMEGA, HOME, PHASE)
    kin = leg_kinematics(paper_model("1x2"), traj)

    def R_of(t):
        return rot(pose(t)[3:])

    def omega_of(t):
        Rd = fd1(R_of, t, 1e-3)
        W = Rd @ R_of(t).T
        assert np.abs(W + W.T).max() < 1e-9  # skew-symmetric
        return np.array([W[2, 1], W[0, 2], W[1, 0]])

    for i, t in enumerate(ts):
        w = omega_of(t)
        assert np.linalg.norm(w) > 0.1
        np.testing.assert_allclose(kin.omega[i], w, rtol=0, atol=1e-10)
        al = fd1(omega_of, t, 1e-3)
        np.testing.assert_allclose(kin.alpha[i], al, rtol=0, atol=1e-7 * np.abs(al).max())
        np.testing.assert_allclose(kin.p[i], pose(t)[:3], atol=1e-15)


def test_finite_difference_check_detects_a_wrong_jacobian():
    """Sanity: the comparison above fails for a Jacobian with the moment rows about the base
    origin instead of P (a plausible bug)."""
    model = paper_model("1x2")
    q = HOME + np.array([0.01, -0.02, 0.01, 0.05, -0.03, 0.04])
    kin = leg_kinematics(model, static_traj(q))
    J = kin.J[0].copy()
    J[3:] = np.cross(q[:3] + kin.r[0], kin.s[0]).T  # moments about O: wrong for twist at P
    h = 1e-6
    v, w = np.zeros(3), np.array([0.3, -0.2, 0.5])
    R = rot(q[3:])
    fd = (
        lengths(model, q[:3], expm_so3(h * w) @ R) - lengths(model, q[:3], expm_so3(-h * w) @ R)
    ) / (2 * h)
    xi = np.concatenate([v, w])
    assert np.abs(J.T @ xi - fd).max() > 1e-3
