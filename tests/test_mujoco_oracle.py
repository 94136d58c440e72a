"""Inverse dynamics against an independent rigid-body oracle (MuJoCo, see ``_mujoco_oracle``).

The oracle is the open tree (free platform with welded load/platform/module platforms; each leg
a cylinder on a base universal joint and a piston on a slide) with the loops closed by ball
joints at ``b`` (U-P-S legs), evaluated by ``mj_inverse`` at an exactly consistent state.
An admissible ``tau`` satisfies ``qfrc_inverse = Jc^T lambda + S tau``; the residual of the
least-squares fit over ``lambda`` is measured relative to the non-gravity part of
``qfrc_inverse``. The platform's angular velocity and acceleration fed to MuJoCo come from
8th-order finite differences of the rotation matrix (not from the package).

Legs: axisymmetric variant (both transverse inertias the mean of the paper's two values, zero
axial inertia; MuJoCo gets a floor of 1e-10 kg m^2, whose effect is checked to be < 1e-9
relative by comparing with a floor of 1e-8). The spin-free leg model of the paper is exact then.

Measured (mujoco 4.0.1; fast trajectory: 1.1-1.9 Hz, 10-15 mm, 0.04-0.05 rad, leg
|s x sdot| up to 0.75 rad/s, forces up to 5.5 kN):

* max relative residual of our least-norm forces (6 samples): 1x2 2.9e-12, 2x2 2.3e-12
  (bound 1e-6); least norm + a null-space vector of J_t: the same; a wrong tau (least norm +
  1 N on one leg): >= 7e-5, so the test can fail. The least-norm forces computed from MuJoCo
  alone agree with ours to ~1e-9 N. Axial-inertia floor 1e-10 vs 1e-8 (or 0, which MuJoCo
  4.0.1 accepts): no effect above 1e-9 relative.
* leg spin about its own axis through the base universal joints (first hinge axis = home leg
  frame X, second = leg frame Y; the paper neglects spin), full samples: paper trajectory
  (628 samples) max |omega . s| 8.6e-5 rad/s (1x2), 1.3e-4 rad/s (2x2); fast trajectory
  (500 samples over 5 s) 1.7e-2 rad/s (1x2), 2.5e-2 rad/s (2x2).
* with the paper's own leg inertias (0.0413/0.0414/0.002, 0.0147/0.0150/0.001), MuJoCo's
  least-norm forces differ from ours (spin-free, inertia in {A}) by at most 1.4e-7 N on the
  paper trajectory and 1.8e-3 N (1x2) / 1.5e-3 N (2x2) on the fast one; for comparison our
  forces with the paper inertias vs the axisymmetric variant differ by 2e-7 N / 2.7e-3 N.
  Relative residual of our forces in that MuJoCo model: <= 4e-7.
"""

from __future__ import annotations

import numpy as np
import pytest
from _mujoco_oracle import build, evaluate
from _reference import AMP, HOME, OMEGA, PHASE, axisymmetric, rot

from dynamics import inverse_dynamics, paper_model, sinusoidal_trajectory

FAST = dict(amplitude=AMP, omega=OMEGA, offset=HOME, phase=PHASE)
PAPER = dict(
    amplitude=np.array([0.010, 0.007, 0.003, 0.10, 0.07, 0.03]),
    omega=np.full(6, 0.1),
    offset=np.array([0, 0, 0.778, 0, 0, 0]),
    phase=np.zeros(6),
)
C1 = np.array([4 / 5, -1 / 5, 4 / 105, -1 / 280])



def fd1(f, t, h):
    return sum(c * (f(t + (k + 1) * h) - f(t - (k + 1) * h)) for k, c in enumerate(C1)) / h


def platform_state(spec, t):
    """p, R, v, omega, a, alpha at time t, independently of the package."""
    A, w, c, ph = spec["amplitude"], spec["omega"], spec["offset"], spec["phase"]
    q = c + A * np.sin(w * t + ph)
    qd = A * w * np.cos(w * t + ph)
    qdd = -A * w**2 * np.sin(w * t + ph)

    def R_of(tt):
        return rot(c[3:] + A[3:] * np.sin(w[3:] * tt + ph[3:]))

    h = 1e-3 / max(1.0, w.max() / 10)

    def omega_of(tt):
        W = fd1(R_of, tt, h) @ R_of(tt).T
        return np.array([W[2, 1], W[0, 2], W[1, 0]])

    return q[:3], R_of(t), qd[:3], omega_of(t), qdd[:3], fd1(omega_of, t, h)  # p R v w a al




def run(model, spec, ts, axial_floor=1e-10):
    orc = build(model, axial_floor)
    dyn = inverse_dynamics(model, sinusoidal_trajectory(ts, **spec))
    tau = dyn.least_norm()
    states = [evaluate(orc, *platform_state(spec, t)) for t in ts]
    return dyn, tau, states


TS = np.array([0.05, 0.21, 0.37, 0.52, 0.68, 0.91])


@pytest.mark.parametrize("layout", ["1x2", "2x2"])
def test_forces_admissible_in_mujoco(layout):
    model = axisymmetric(paper_model(layout))
    dyn, tau, states = run(model, FAST, TS)
    worst, worst_null, worst_wrong = 0.0, 0.0, np.inf
    for i, st in enumerate(states):
        assert st.closure_error < 1e-12
        assert st.velocity_closure_error < 1e-12
        nongrav = np.linalg.norm(st.qfrc - st.qfrc_gravity)
        assert nongrav > 1e-2 * np.linalg.norm(st.qfrc_gravity)  # inertia matters
        worst = max(worst, st.residual(tau[i]))
        null = np.linalg.svd(dyn.J[i])[2][6:]
        tau2 = tau[i] + 800.0 * null[0] - 400.0 * null[-1]
        assert np.abs(dyn.J[i] @ tau2 - dyn.b[i]).max() < 1e-6
        worst_null = max(worst_null, st.residual(tau2))
        wrong = tau[i].copy()
        wrong[3] += 1.0
        worst_wrong = min(worst_wrong, st.residual(wrong))
        # least-norm forces from MuJoCo alone
        np.testing.assert_allclose(
            st.least_norm(), tau[i], rtol=0, atol=1e-8 * np.abs(tau[i]).max()
        )
    print(
        f"{layout}: max relative residual {worst:.2e} (null-space variant {worst_null:.2e},"
        f" wrong tau >= {worst_wrong:.2e})"
    )
    assert worst <= 1e-6
    assert worst_null <= 1e-6
    assert worst_wrong > 1e-5  # a 1 N error on one leg is seen


def test_axial_floor_has_no_effect():
    model = axisymmetric(paper_model("1x2"))
    ts = TS[:2]
    _, _, s10 = run(model, FAST, ts, axial_floor=1e-10)
    _, _, s8 = run(model, FAST, ts, axial_floor=1e-8)
    for a, b in zip(s10, s8, strict=True):
        rel = np.abs(a.least_norm() - b.least_norm()).max() / np.abs(a.least_norm()).max()
        assert rel < 1e-9


def test_leg_angular_velocity_is_spin_free_part_of_mujoco():
    """Our w_leg = s x sdot equals the cylinder's angular velocity in MuJoCo minus its spin."""
    model = axisymmetric(paper_model("1x2"))
    dyn, _, states = run(model, FAST, TS[:3])
    for i, st in enumerate(states):
        spin = np.einsum("ki,ki->k", st.omega_cyl, st.s)
        perp = st.omega_cyl - spin[:, None] * st.s
        np.testing.assert_allclose(dyn.kinematics.w_leg[i], perp, rtol=0, atol=1e-9)


def _spin_and_force_effect(spec, ts):
    model = paper_model("1x2")
    dyn, tau, states = run(model, spec, ts, axial_floor=0.0)
    spin = max(np.abs(np.einsum("ki,ki->k", st.omega_cyl, st.s)).max() for st in states)
    dforce = max(np.abs(st.least_norm() - tau[i]).max() for i, st in enumerate(states))
    return spin, dforce, np.abs(tau).max()


def test_paper_inertia_effect_is_small():
    """With the paper's own leg inertias (non-axisymmetric, axial 0.002/0.001 kg m^2) the
    spin-free model is an approximation; measure the leg spin and its effect on forces."""
    spin_p, df_p, fmax_p = _spin_and_force_effect(PAPER, np.array([3.0, 11.0, 25.0, 40.0]))
    spin_f, df_f, fmax_f = _spin_and_force_effect(FAST, TS)
    print(
        f"paper trajectory: max leg spin {spin_p:.2e} rad/s, max force difference "
        f"{df_p:.2e} N (max force {fmax_p:.0f} N)"
    )
    print(
        f"fast trajectory: max leg spin {spin_f:.2e} rad/s, max force difference "
        f"{df_f:.2e} N (max force {fmax_f:.0f} N)"
    )
    assert spin_f > 1e-3  # the legs do spin
    assert df_f < 0.05 and df_p < 1e-5
