r"""Inverse dynamics of the MCPM (paper Section 3), vectorised over samples.

By the principle of virtual work, leg forces :math:`\tau \in \mathbb{R}^n` (positive when
extending) realise the trajectory if and only if

.. math::
    J_t \tau_t = b_t, \qquad b_t = -\Big(\sum_{\text{bodies}} Q_{\text{body},t}\Big),

where :math:`J_t` is the ``(6, n)`` matrix of leg unit wrenches (column ``k``:
:math:`(s_k, r_k \times s_k)`, see :mod:`dynamics.kinematics`) and :math:`Q` is the generalised
force of gravity and d'Alembert inertia of each body on the platform twist
:math:`\xi = (v_P, \omega)` (``{O}`` components, moments about ``P``):

* platform-side bodies (load, integrated platform, module platforms), centroid arm
  :math:`\rho = R c`:
  :math:`f = m(g - a_c)`, :math:`\mu = -(I\alpha + \omega\times I\omega)`,
  :math:`Q = (f,\ \rho\times f + \mu)`;
* cylinder (centroid :math:`a + l_1 s`) and piston (centroid :math:`b - l_2 s`) of each leg,
  angular velocity :math:`\omega_k = s\times\dot s` (no spin, as the paper), inertia
  :math:`I = R_A\,{}^AI\,R_A^\top` in the leg frame ``{A}``; their velocities are linear in the
  joint velocity :math:`v_b`:
  :math:`v_{c1} = \tfrac{l_1}{L}(I - ss^\top) v_b`,
  :math:`v_{c2} = (ss^\top + \tfrac{L-l_2}{L}(I - ss^\top)) v_b`,
  :math:`\omega_k = \tfrac1L s\times v_b`, so each leg's inertia and weight act as one force
  :math:`e_k` at the joint ``b``.

So :math:`b_t` [N, N·m] is the wrench (force, moment about ``P``, in ``{O}``) that the legs
must exert on the platform. Units: ``J`` force rows [N/N], moment rows [m].
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from .errors import NonFiniteError
from .kinematics import LegKinematics, leg_frames, leg_kinematics
from .resources import check_memory, inverse_dynamics_memory
from .trajectory import Trajectory

__all__ = ["InverseDynamics", "inverse_dynamics", "platform_bodies_wrench", "leg_joint_forces"]


@dataclass(frozen=True)
class InverseDynamics:
    """Dynamics of a trajectory: ``J_t tau_t = b_t`` for every sample.

    Attributes
    ----------
    t : (T,) [s]
    J : (T, 6, n) [1 for force rows, m for moment rows]
    b : (T, 6) [N, N·m]
    kinematics : LegKinematics or None
        Per-sample kinematic state (``None`` when not kept, see :func:`inverse_dynamics`).
    labels : list[str]
        Leg names in force order (``f11_1``, ...).
    """

    t: np.ndarray
    J: np.ndarray
    b: np.ndarray
    kinematics: LegKinematics
    labels: list

    @property
    def n_samples(self) -> int:
        return self.J.shape[0]

    @property
    def n_legs(self) -> int:
        return self.J.shape[2]

    def least_norm(self) -> np.ndarray:
        """Moore--Penrose forces ``J_t^+ b_t``, ``(T, n)`` [N]."""
        return np.einsum("tni,ti->tn", np.linalg.pinv(self.J), self.b)


def _body_wrench(m, c_body, I_body, R, a, omega, alpha, g):
    """Gravity + inertia wrench about P of one platform-side body, ``(T, 6)``."""
    rho = R @ c_body
    ac = a + np.cross(alpha, rho) + np.cross(omega, np.cross(omega, rho))
    f = m * (g - ac)
    Iw = R @ I_body @ np.transpose(R, (0, 2, 1))
    Iwo = np.einsum("tij,tj->ti", Iw, omega)
    mu = -(np.einsum("tij,tj->ti", Iw, alpha) + np.cross(omega, Iwo))
    return np.concatenate([f, np.cross(rho, f) + mu], axis=-1)


def platform_bodies_wrench(model, kin: LegKinematics) -> np.ndarray:
    """Sum over load, integrated platform and module platforms of gravity + inertia
    wrenches about ``P`` in ``{O}``, ``(T, 6)`` [N, N·m]."""
    g = model.gravity
    total = np.zeros((kin.R.shape[0], 6))
    for body in model.bodies:
        if body.mass == 0 and not body.inertia.any():
            continue
        total += _body_wrench(body.mass, body.com, body.inertia, kin.R, kin.a, kin.omega,
                              kin.alpha, g)
    return total


def leg_joint_forces(model, kin: LegKinematics) -> np.ndarray:
    r"""Gravity + inertia of each leg's cylinder and piston, reduced to a force :math:`e_k`
    at the joint ``b_k``, ``(T, n, 3)`` [N] (the generalised force is
    :math:`\sum_k (e_k, r_k \times e_k)`)."""
    leg = model.module.leg
    g = model.gravity
    s, L = kin.s, kin.L[..., None]
    RA = leg_frames(s)
    wl, al = kin.w_leg, kin.alpha_leg

    # leg-frame components of the angular velocity and acceleration (no (T, n, 3, 3) inertias)
    wA = np.einsum("tnji,tnj->tni", RA, wl)
    aA = np.einsum("tnji,tnj->tni", RA, al)

    def moment(I_A):
        mom_A = -(aA @ I_A.T + np.cross(wA, wA @ I_A.T))
        return np.einsum("tnij,tnj->tni", RA, mom_A)

    def perp(f):
        return f - np.einsum("tni,tni->tn", f, s)[..., None] * s

    a1 = leg.l1 * kin.sdd
    a2 = (kin.Ldd[..., None] * s + 2.0 * kin.Ld[..., None] * kin.sd
          + (L - leg.l2) * kin.sdd)
    f1 = leg.cylinder.mass * (g - a1)
    f2 = leg.piston.mass * (g - a2)
    mom = moment(leg.cylinder.inertia) + moment(leg.piston.inertia)
    e = (leg.l1 / L) * perp(f1)
    e = e + np.einsum("tni,tni->tn", f2, s)[..., None] * s + ((L - leg.l2) / L) * perp(f2)
    e = e + np.cross(mom, s) / L
    return e


def _chunk_b(model, traj, sl: slice, check: bool):
    sub = Trajectory(traj.t[sl], traj.q[sl], traj.qd[sl], traj.qdd[sl])
    kin = leg_kinematics(model, sub, check=check, sample_offset=sl.start)
    with np.errstate(all="ignore"):  # overflow on absurd values is checked below
        Q = platform_bodies_wrench(model, kin)
        e = leg_joint_forces(model, kin)
        Q = Q + np.concatenate([e.sum(axis=1), np.cross(kin.r, e).sum(axis=1)], axis=-1)
    if check:
        _check_wrench(Q, sl.start)
    return kin, -Q


def _check_wrench(Q: np.ndarray, offset: int) -> None:
    """Raise :class:`NonFiniteError` at the first sample whose wrench overflows."""
    bad = ~np.isfinite(Q).all(axis=1)
    if bad.any():
        t = int(np.flatnonzero(bad)[0]) + offset
        raise NonFiniteError(f"sample {t + 1}: the wrench b_t is not finite (a mass, an "
                             f"inertia, gravity or a rate of the trajectory is too large)",
                             sample=t)


def inverse_dynamics(model, traj, check: bool = True, chunk: int = 4096,
                     keep_kinematics: bool | None = None,
                     memory_limit: float | None = None) -> InverseDynamics:
    """``J`` and ``b`` of the trajectory (see module docstring).

    Parameters
    ----------
    model : dynamics.model.MCPM
    traj : dynamics.trajectory.Trajectory
    check : bool
        Check leg strokes, the conditioning of ``J_t`` (see
        :func:`dynamics.kinematics.leg_kinematics`) and that ``b_t`` is finite
        (:class:`~dynamics.errors.NonFiniteError`); errors name the sample (from 1) and the
        leg.
    chunk : int
        Samples processed at a time (bounds the temporaries; results do not depend on it).
    keep_kinematics : bool, optional
        Keep the per-leg kinematic state in the result (default: when ``T * n <= 2e6``).
    memory_limit : float [bytes], optional
        Refuse (:class:`~dynamics.errors.ConfigError`) when the estimated memory
        (:func:`dynamics.resources.inverse_dynamics_memory`) exceeds it (default: the
        machine's physical memory).
    """
    T, n = len(traj), model.n_legs
    check_memory(inverse_dynamics_memory(n, T), f"the inverse dynamics of {T} samples and "
                 f"{n} legs", "trajectory", memory_limit)
    keep = T * n <= 2_000_000 if keep_kinematics is None else keep_kinematics
    if T <= chunk:
        kin, b = _chunk_b(model, traj, slice(0, T), check)
        return InverseDynamics(traj.t, kin.J, b, kin if keep else None, model.leg_labels)
    J = np.empty((T, 6, n))
    b = np.empty((T, 6))
    kins = []
    for start in range(0, T, chunk):
        sl = slice(start, min(start + chunk, T))
        kin, b[sl] = _chunk_b(model, traj, sl, check)
        J[sl] = kin.J
        if keep:
            kins.append(kin)
    kin = None
    if keep:
        kin = LegKinematics(*(np.concatenate([getattr(k, f.name) for k in kins])
                              if f.name != "base" else kins[0].base
                              for f in fields(LegKinematics)))
    return InverseDynamics(traj.t, J, b, kin, model.leg_labels)
