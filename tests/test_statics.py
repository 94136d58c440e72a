"""Statics: at rest, the legs' resultant balances the weight they carry.

Expected values are built here from the raw model data only:

* platform-side bodies (load, integrated platform, module platforms): weight ``m g`` at the
  centroid ``P + R c``, moment about ``P``;
* each leg hangs between its base joint ``a`` and platform joint ``b`` (cylinder centroid at
  ``a + l1 s``, piston centroid at ``b - l2 s``). Moments about ``a`` of the whole leg fix the
  part of the joint force at ``b`` normal to the leg; the axial equilibrium of the piston alone
  fixes its axial part: the leg pushes the platform with ``tau s + w`` where
  ``w = m2 (g.s) s + (l1 m1 + (L - l2) m2) / L (g - (g.s) s)``.

So for every admissible ``tau`` (the least-norm one in particular)
``sum_k tau_k (s_k, r_k x s_k) + sum_k (w_k, r_k x w_k) + W_platform = 0``, forces and moments.
A second, energy-based check: the virtual work of ``tau`` on a small twist equals the change of
the potential energy of all bodies (legs included), by central differences.
"""

from __future__ import annotations

import numpy as np
import pytest
from _reference import expm_so3, rot

from dynamics import Trajectory, inverse_dynamics, paper_model

LAYOUTS = ["1x1", "1x2", "2x2", "2x3"]
HOME = np.array([0.0, 0.0, 0.7776, 0.0, 0.0, 0.0])




def random_poses(seed, n):
    rng = np.random.default_rng(seed)
    d = rng.uniform(-1, 1, (n, 6)) * np.array([0.03, 0.03, 0.03, 0.08, 0.08, 0.08])
    return HOME + d


def at_rest(q):
    return Trajectory(np.arange(len(q), dtype=float), q, np.zeros_like(q), np.zeros_like(q))


def geometry(model, p, R):
    r = model.platform_joints @ R.T
    d = p + r - model.base_joints
    L = np.linalg.norm(d, axis=1)
    return r, d / L[:, None], L


def carried_weight(model, p, R):
    """Wrench (force, moment about P) that the platform-side bodies' and the legs' weights
    put on the legs' platform ends (everything except tau)."""
    g = model.gravity
    F, M = np.zeros(3), np.zeros(3)
    for body in model.bodies:
        rho = R @ body.com
        F += body.mass * g
        M += np.cross(rho, body.mass * g)
    leg = model.module.leg
    m1, m2, l1, l2 = leg.cylinder.mass, leg.piston.mass, leg.l1, leg.l2
    r, s, L = geometry(model, p, R)
    for k in range(model.n_legs):
        # moments about a of the whole leg: L s x F_b = (l1 m1 + (L - l2) m2) s x g
        perp_part = (l1 * m1 + (L[k] - l2) * m2) / L[k] * (g - (g @ s[k]) * s[k])
        # piston axial balance: F_b . s = tau + m2 g . s
        w = perp_part + m2 * (g @ s[k]) * s[k]
        F += w
        M += np.cross(r[k], w)
    return np.concatenate([F, M])


def potential(model, p, R):
    g = model.gravity
    V = 0.0
    for body in model.bodies:
        V -= body.mass * g @ (p + R @ body.com)
    leg = model.module.leg
    r, s, L = geometry(model, p, R)
    a = model.base_joints
    b = p + r
    V -= leg.cylinder.mass * ((a + leg.l1 * s) @ g).sum()
    V -= leg.piston.mass * ((b - leg.l2 * s) @ g).sum()
    return V


@pytest.mark.parametrize("layout", LAYOUTS)
def test_least_norm_forces_balance_carried_weight(layout):
    model = paper_model(layout)
    poses = random_poses(100 + model.n_legs, 6)
    dyn = inverse_dynamics(model, at_rest(poses))
    tau = dyn.least_norm()
    for t, q in enumerate(poses):
        p, R = q[:3], rot(q[3:])
        r, s, _ = geometry(model, p, R)
        resultant = np.concatenate([tau[t] @ s, tau[t] @ np.cross(r, s)])
        W = carried_weight(model, p, R)
        scale = np.abs(W[:3]).max()
        assert scale > 1e4  # at least the 1 t load
        np.testing.assert_allclose(resultant[:3], -W[:3], rtol=0, atol=1e-9 * scale)
        np.testing.assert_allclose(resultant[3:], -W[3:], rtol=0, atol=1e-9 * scale)
        # the right-hand side itself
        np.testing.assert_allclose(dyn.b[t], -W, rtol=0, atol=1e-9 * scale)
        # another admissible tau (least norm + null-space vector) balances it as well
        if model.n_legs > 6:
            null = np.linalg.svd(dyn.J[t])[2][6:]
            tau2 = tau[t] + 500.0 * null[0] - 300.0 * null[-1]
            res2 = np.concatenate([tau2 @ s, tau2 @ np.cross(r, s)])
            np.testing.assert_allclose(res2, -W, rtol=0, atol=1e-9 * scale)


@pytest.mark.parametrize("layout", ["1x1", "2x2"])
def test_virtual_work_equals_potential_change(layout):
    """sum_k tau_k dL_k = dV for a small twist (central differences), any direction."""
    model = paper_model(layout)
    poses = random_poses(7, 3)
    tau = inverse_dynamics(model, at_rest(poses)).least_norm()
    rng = np.random.default_rng(3)
    h = 1e-5
    weight = np.linalg.norm(model.gravity) * sum(bd.mass for bd in model.bodies)
    for t, q in enumerate(poses):
        p, R = q[:3], rot(q[3:])
        for _ in range(3):
            v, w = rng.normal(size=3), rng.normal(size=3)
            Rp, Rm = expm_so3(h * w) @ R, expm_so3(-h * w) @ R
            dL = (geometry(model, p + h * v, Rp)[2] - geometry(model, p - h * v, Rm)[2]) / (2 * h)
            dV = (potential(model, p + h * v, Rp) - potential(model, p - h * v, Rm)) / (2 * h)
            assert abs(dV) > 10.0
            scale = weight * np.linalg.norm(np.concatenate([v, w]))
            assert abs(tau[t] @ dL - dV) < 1e-8 * scale, (tau[t] @ dL, dV)


def test_statics_check_detects_missing_leg_weight():
    """Sanity: dropping the legs' weights from the expectation is detected (they carry
    ~ 6 x 4.9 x 10 N per module)."""
    model = paper_model("1x2")
    q = random_poses(1, 1)
    dyn = inverse_dynamics(model, at_rest(q))
    W_platform_only = np.zeros(6)
    R = rot(q[0, 3:])
    for body in model.bodies:
        f = body.mass * model.gravity
        W_platform_only += np.concatenate([f, np.cross(R @ body.com, f)])
    assert np.abs(dyn.b[0] + W_platform_only).max() > 100.0
