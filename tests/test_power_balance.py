"""Power balance along a fast trajectory: sum_k tau_k Ld_k = d/dt (KE + PE).

For any admissible ``tau`` (``J tau = b``) the legs' power is ``tau . Ld = b . xi``. The energy is
computed here from body positions only (the package supplies nothing but ``tau``):

* pose from the analytic sinusoid, ``R = Rz Ry Rx`` built in this file;
* centroid velocities and ``omega`` (``skew(omega) = Rdot R^T``) by 8th-order central
  differences; legs: centroids ``a + l1 s`` and ``b - l2 s``, leg angular velocity
  ``s x sdot`` from differences of ``s``; inertia in world axes ``R I R^T``;
* ``KE = sum 1/2 m |v_c|^2 + 1/2 w^T I_w w``, ``PE = -sum m g . c``; ``d/dt`` and ``Ld`` by
  8th-order central differences again.

Trajectory: 1.1-1.9 Hz sinusoids, 10-15 mm and 0.04-0.05 rad amplitudes (peak leg speed
~0.2 m/s, leg power ~ 1 kW, the inertial part of the power up to ~ 40 % of it).

Axisymmetric-leg variant (transverse inertia = mean of the paper's two values, zero axial
inertia): the spin-free leg model is exact; measured |power - dE/dt| <= 1.6e-8 W against a peak
power of 1.0-1.3 kW (1x1, 1x2, 2x2; ~1.5e-11 relative; bound 1e-9 relative); the kinetic
part dKE/dt peaks at ~ 420-470 W, so inertia matters. Forces that omit the legs' rotational
inertia miss the balance by 0.32 W (1x2), far above the bound.

With the paper's own leg inertias (slightly non-axisymmetric, axial 0.002/0.001 kg m^2) the
spin-free model is not a rigid-body model; with the energy computed with the same spin-free
angular velocity and the inertia taken in the leg frame ``{A}``, the balance is off by
2.5e-5 W (1x2) and 9.8e-5 W (2x2) of a ~1.1-1.3 kW peak (2e-8 to 8e-8 relative); the
least-norm forces change by 1.9e-3 N (1x2) / 2.0e-3 N (2x2) against the axisymmetric variant
(forces up to 4.4 kN). See ``test_paper_inertia_mismatch_is_small``.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from _reference import AMP, HOME, OMEGA, PHASE, axisymmetric, fd1, pose

from dynamics import RigidBody, inverse_dynamics, paper_model, sinusoidal_trajectory


def rot(phi):
    """(T, 3) -> (T, 3, 3), Rz Ry Rx."""
    x, y, z = phi.T
    one, zero = np.ones_like(x), np.zeros_like(x)
    Rx = np.stack(
        [
            np.stack([one, zero, zero], -1),
            np.stack([zero, np.cos(x), -np.sin(x)], -1),
            np.stack([zero, np.sin(x), np.cos(x)], -1),
        ],
        -2,
    )
    Ry = np.stack(
        [
            np.stack([np.cos(y), zero, np.sin(y)], -1),
            np.stack([zero, one, zero], -1),
            np.stack([-np.sin(y), zero, np.cos(y)], -1),
        ],
        -2,
    )
    Rz = np.stack(
        [
            np.stack([np.cos(z), -np.sin(z), zero], -1),
            np.stack([np.sin(z), np.cos(z), zero], -1),
            np.stack([zero, zero, one], -1),
        ],
        -2,
    )
    return Rz @ Ry @ Rx




def leg_frame(s):
    y = np.cross(np.array([0.0, 0.0, 1.0]), s)
    y /= np.linalg.norm(y, axis=-1, keepdims=True)
    return np.stack([np.cross(y, s), y, s], axis=-1)


def positions(model, t):
    """Centroids (T, nb, 3), R (T, 3, 3), leg s (T, n, 3), L (T, n), leg centroids."""
    q = pose(t)
    R = rot(q[:, 3:])
    p = q[:, :3]
    coms = np.array([bd.com for bd in model.bodies])
    c = p[:, None, :] + np.einsum("tij,bj->tbi", R, coms)
    bw = p[:, None, :] + np.einsum("tij,nj->tni", R, model.platform_joints)
    d = bw - model.base_joints
    L = np.linalg.norm(d, axis=-1)
    s = d / L[..., None]
    leg = model.module.leg
    c1 = model.base_joints + leg.l1 * s
    c2 = bw - leg.l2 * s
    return dict(c=c, R=R, s=s, L=L, c1=c1, c2=c2)


def energy(model, t):
    g = model.gravity
    leg = model.module.leg
    x = positions(model, t)

    def vel(key):
        return fd1(lambda tt: positions(model, tt)[key], t)

    vc, Rd, sd, v1, v2 = vel("c"), vel("R"), vel("s"), vel("c1"), vel("c2")
    W = Rd @ np.swapaxes(x["R"], -1, -2)
    w = np.stack([W[:, 2, 1], W[:, 0, 2], W[:, 1, 0]], -1)
    m = np.array([bd.mass for bd in model.bodies])
    KE = 0.5 * np.einsum("b,tbi,tbi->t", m, vc, vc)
    PE = -np.einsum("b,tbi,i->t", m, x["c"], g)
    for bd in model.bodies:
        Iw = x["R"] @ bd.inertia @ np.swapaxes(x["R"], -1, -2)
        KE += 0.5 * np.einsum("ti,tij,tj->t", w, Iw, w)
    wl = np.cross(x["s"], sd)
    RA = leg_frame(x["s"])
    for mass, I_A, v, c in (
        (leg.cylinder.mass, leg.cylinder.inertia, v1, x["c1"]),
        (leg.piston.mass, leg.piston.inertia, v2, x["c2"]),
    ):
        KE += 0.5 * mass * np.einsum("tni,tni->t", v, v)
        Iw = RA @ I_A @ np.swapaxes(RA, -1, -2)
        KE += 0.5 * np.einsum("tni,tnij,tnj->t", wl, Iw, wl)
        PE -= mass * np.einsum("tni,i->t", c, g)
    return KE + PE, KE




def balance(model, ts):
    traj = sinusoidal_trajectory(ts, AMP, OMEGA, HOME, PHASE)
    tau = inverse_dynamics(model, traj).least_norm()
    Ld = fd1(lambda tt: positions(model, tt)["L"], ts)
    power = np.einsum("tn,tn->t", tau, Ld)
    dE = fd1(lambda tt: energy(model, tt)[0], ts)
    dKE = fd1(lambda tt: energy(model, tt)[1], ts)
    return power, dE, dKE, tau


TS = np.linspace(0.0, 1.0, 41)


@pytest.mark.parametrize("layout", ["1x1", "1x2", "2x2"])
def test_power_balance_axisymmetric_legs(layout):
    model = axisymmetric(paper_model(layout))
    power, dE, dKE, _ = balance(model, TS)
    peak = np.abs(power).max()
    assert peak > 300.0
    assert np.abs(dKE).max() > 0.1 * peak  # inertia matters
    err = np.abs(power - dE).max()
    assert err < 1e-9 * peak, (err, peak)


def test_power_balance_detects_missing_leg_inertia():
    """Sanity: forces computed without the legs' rotational inertia violate the balance of the
    model with it by far more than the tolerance."""
    model = axisymmetric(paper_model("1x2"))
    leg = model.module.leg
    bare = replace(
        model,
        module=replace(
            model.module,
            leg=replace(
                leg,
                cylinder=RigidBody("cylinder", leg.cylinder.mass),
                piston=RigidBody("piston", leg.piston.mass),
            ),
        ),
    )
    traj = sinusoidal_trajectory(TS, AMP, OMEGA, HOME, PHASE)
    tau = inverse_dynamics(bare, traj).least_norm()
    Ld = fd1(lambda tt: positions(model, tt)["L"], TS)
    power = np.einsum("tn,tn->t", tau, Ld)
    dE = fd1(lambda tt: energy(model, tt)[0], TS)
    assert np.abs(power - dE).max() > 1e-5 * np.abs(power).max()


@pytest.mark.parametrize("layout", ["1x2", "2x2"])
def test_paper_inertia_mismatch_is_small(layout):
    model = paper_model(layout)
    power, dE, _, tau = balance(model, TS)
    _, _, _, tau_sym = balance(axisymmetric(model), TS)
    peak = np.abs(power).max()
    mismatch = np.abs(power - dE).max()
    dforce = np.abs(tau - tau_sym).max()
    print(
        f"{layout}: paper leg inertias: power mismatch {mismatch:.2e} W of peak {peak:.0f} W; "
        f"force change vs axisymmetric {dforce:.2e} N (max force {np.abs(tau).max():.0f} N)"
    )
    assert mismatch < 1e-5 * peak
    assert dforce < 0.1
