"""One module (1x1) is a textbook 6-UPU Stewart platform: J_t is square, the forces are unique.

With massless legs (leg masses and inertias set to 0) the leg forces follow from the
Newton-Euler equations of the single rigid platform (load + integrated platform + module
platform), written here from the raw body data:

  sum_k tau_k (s_k, r_k x s_k) = sum_bodies (m (a_c - g),  rho x m (a_c - g) + I_w alpha
                                                         + omega x I_w omega),

with centroid accelerations ``a_c`` by 8th-order central differences of the centroid
positions and ``omega``, ``alpha`` by differences of the rotation matrix (``skew(omega) = Rdot
R^T``), along a fast sinusoidal trajectory. The package's ``J^-1 b`` and its least-norm
forces must both match (seen: 1.3e-7 N on 7.9 kN, ~2e-11 relative; bound 1e-9).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from _reference import AMP, HOME, OMEGA, PHASE, fd1, fd2, pose, rot

from dynamics import RigidBody, inverse_dynamics, paper_model, sinusoidal_trajectory


def massless_legs(model):
    leg = replace(
        model.module.leg, cylinder=RigidBody("cylinder", 0.0), piston=RigidBody("piston", 0.0)
    )
    return replace(model, module=replace(model.module, leg=leg))


def newton_euler_forces(model, t):
    q = pose(t)
    p, R = q[:3], rot(q[3:])

    def R_of(tt):
        return rot(pose(tt)[3:])

    def omega_of(tt):
        W = fd1(R_of, tt) @ R_of(tt).T
        return np.array([W[2, 1], W[0, 2], W[1, 0]])

    w, al = omega_of(t), fd1(omega_of, t)
    g = model.gravity
    F, M = np.zeros(3), np.zeros(3)
    for bd in model.bodies:

        def c_of(tt, bd=bd):
            qq = pose(tt)
            return qq[:3] + rot(qq[3:]) @ bd.com

        f = bd.mass * (fd2(c_of, t) - g)
        Iw = R @ bd.inertia @ R.T
        F += f
        M += np.cross(R @ bd.com, f) + Iw @ al + np.cross(w, Iw @ w)
    r = model.platform_joints @ R.T
    d = p + r - model.base_joints
    s = d / np.linalg.norm(d, axis=1, keepdims=True)
    J = np.vstack([s.T, np.cross(r, s).T])
    return np.linalg.solve(J, np.concatenate([F, M]))


def test_single_module_is_square_and_unique():
    model = paper_model("1x1")
    ts = np.linspace(0.0, 1.0, 11)
    dyn = inverse_dynamics(model, sinusoidal_trajectory(ts, AMP, OMEGA, HOME, PHASE))
    assert dyn.J.shape == (11, 6, 6)
    assert np.linalg.matrix_rank(dyn.J).min() == 6
    tau = np.linalg.solve(dyn.J, dyn.b[..., None])[..., 0]
    np.testing.assert_allclose(dyn.least_norm(), tau, rtol=0, atol=1e-9 * np.abs(tau).max())


def test_massless_legs_match_newton_euler():
    model = massless_legs(paper_model("1x1"))
    ts = np.linspace(0.0, 1.0, 11)
    dyn = inverse_dynamics(model, sinusoidal_trajectory(ts, AMP, OMEGA, HOME, PHASE))
    tau = np.linalg.solve(dyn.J, dyn.b[..., None])[..., 0]
    ne = np.array([newton_euler_forces(model, t) for t in ts])
    scale = np.abs(ne).max()
    assert scale > 1e3
    np.testing.assert_allclose(tau, ne, rtol=0, atol=1e-9 * scale)
    np.testing.assert_allclose(dyn.least_norm(), ne, rtol=0, atol=1e-9 * scale)
    # the motion is fast enough for inertia to matter: forces differ from the static ones
    rest = replace(model, gravity=np.zeros(3))
    dyn0 = inverse_dynamics(rest, sinusoidal_trajectory(ts, AMP, OMEGA, HOME, PHASE))
    inertial = np.linalg.solve(dyn0.J, dyn0.b[..., None])[..., 0]
    assert np.abs(inertial).max() > 0.05 * scale


def test_leg_masses_matter_for_one_module():
    """Sanity: with the paper's leg masses the forces differ from the massless-leg ones by
    more than the tolerance above (so that comparison can fail)."""
    ts = np.linspace(0.0, 1.0, 5)
    traj = sinusoidal_trajectory(ts, AMP, OMEGA, HOME, PHASE)
    full = inverse_dynamics(paper_model("1x1"), traj)
    tau = np.linalg.solve(full.J, full.b[..., None])[..., 0]
    ne = np.array([newton_euler_forces(massless_legs(paper_model("1x1")), t) for t in ts])
    assert np.abs(tau - ne).max() > 1.0
