r"""Inverse kinematics of the MCPM (paper Section 2), vectorised over samples.

Twist convention: the platform twist is :math:`\xi = (v_P, \omega)` -- velocity of the point
``P`` and angular velocity, both in ``{O}`` [m/s, rad/s]. The leg-length rates are
:math:`\dot L = J^\top \xi` with ``J`` the ``(6, n)`` matrix whose column ``k`` is
:math:`(s_k,\; r_k \times s_k)`, :math:`r_k = R\,{}^Pb_k` the arm from ``P`` to joint ``b_k``
and :math:`s_k` the leg's unit vector from ``a_k`` to ``b_k``. (By virtual work the same
``J`` maps leg forces to the wrench on the platform at ``P``: :math:`J\tau`.)

Each leg is modelled, as in the paper, without spin about its own axis: its angular velocity
is :math:`\omega_k = s_k \times \dot s_k` (Eq. 8).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import NonFiniteError, PoseError, SingularityError

__all__ = [
    "rotation_matrix",
    "angular_velocity",
    "skew",
    "leg_frames",
    "LegKinematics",
    "leg_kinematics",
]


def skew(v: np.ndarray) -> np.ndarray:
    """Cross-product matrices: ``(..., 3) -> (..., 3, 3)`` with ``skew(a) @ b = a x b``."""
    z = np.zeros(v.shape[:-1])
    x, y, w = v[..., 0], v[..., 1], v[..., 2]
    return np.stack([np.stack([z, -w, y], -1), np.stack([w, z, -x], -1),
                     np.stack([-y, x, z], -1)], -2)


def rotation_matrix(phi: np.ndarray) -> np.ndarray:
    r"""``R = Rz(phi_z) Ry(phi_y) Rx(phi_x)`` for ``phi``: ``(T, 3)`` -> ``(T, 3, 3)``."""
    cx, cy, cz = np.cos(phi).T
    sx, sy, sz = np.sin(phi).T
    R = np.empty(phi.shape[:-1] + (3, 3))
    R[:, 0, 0] = cz * cy
    R[:, 0, 1] = cz * sy * sx - sz * cx
    R[:, 0, 2] = cz * sy * cx + sz * sx
    R[:, 1, 0] = sz * cy
    R[:, 1, 1] = sz * sy * sx + cz * cx
    R[:, 1, 2] = sz * sy * cx - cz * sx
    R[:, 2, 0] = -sy
    R[:, 2, 1] = cy * sx
    R[:, 2, 2] = cy * cx
    return R


def angular_velocity(phi, dphi, ddphi):
    r"""Angular velocity and acceleration in ``{O}`` from Tait--Bryan rates.

    With :math:`R = R_z R_y R_x`,
    :math:`\omega = \dot\varphi_z e_z + \dot\varphi_y R_z e_y + \dot\varphi_x R_z R_y e_x`,
    and :math:`\alpha = \dot\omega` including the rotation of the intermediate axes.

    Parameters
    ----------
    phi, dphi, ddphi : (T, 3) [rad, rad/s, rad/s²]

    Returns
    -------
    omega, alpha : (T, 3) [rad/s, rad/s²]
    """
    _, py, pz = phi.T
    dx, dy, dz = dphi.T
    ez = np.array([0.0, 0.0, 1.0])
    # R_z e_y and R_z R_y e_x
    ey1 = np.stack([-np.sin(pz), np.cos(pz), np.zeros_like(pz)], -1)
    ex2 = np.stack([np.cos(pz) * np.cos(py), np.sin(pz) * np.cos(py), -np.sin(py)], -1)
    omega = dz[:, None] * ez + dy[:, None] * ey1 + dx[:, None] * ex2
    w_z = dz[:, None] * ez  # angular velocity of the frame carrying ey1
    w_zy = w_z + dy[:, None] * ey1  # ... carrying ex2
    alpha = (ddphi[:, 2:3] * ez + ddphi[:, 1:2] * ey1 + ddphi[:, 0:1] * ex2
             + dy[:, None] * np.cross(w_z, ey1) + dx[:, None] * np.cross(w_zy, ex2))
    return omega, alpha


def leg_frames(s: np.ndarray) -> np.ndarray:
    r"""Leg frames ``{A}`` (docs/conventions.md): ``Z = s``, ``Y`` parallel to :math:`e_z \times s`,
    ``X = Y \times Z``. Returns rotation matrices ``(..., 3, 3)`` (columns X, Y, Z in ``{O}``).

    A vertical leg has no ``Y`` by this rule; ``Y = e_y`` is used then.
    """
    ez = np.array([0.0, 0.0, 1.0])
    y = np.cross(np.broadcast_to(ez, s.shape), s)
    ny = np.linalg.norm(y, axis=-1, keepdims=True)
    fallback = np.broadcast_to(np.array([0.0, 1.0, 0.0]), s.shape)
    y = np.where(ny > 1e-12, y / np.where(ny > 1e-12, ny, 1.0), fallback)
    x = np.cross(y, s)
    return np.stack([x, y, s], axis=-1)


@dataclass(frozen=True)
class LegKinematics:
    r"""Kinematic state of the platform and every leg, for every sample.

    Shapes: ``T`` samples, ``n`` legs; everything in ``{O}``.

    Attributes
    ----------
    R : (T, 3, 3)
        Platform orientation.
    p, v, a : (T, 3) [m, m/s, m/s²]
        Position, velocity, acceleration of ``P``.
    omega, alpha : (T, 3) [rad/s, rad/s²]
        Platform angular velocity and acceleration.
    r : (T, n, 3) [m]
        Arms from ``P`` to the joints ``b``.
    base : (n, 3) [m]
        Joints ``a``.
    L, Ld, Ldd : (T, n) [m, m/s, m/s²]
        Leg lengths and their rates.
    s, sd, sdd : (T, n, 3) [1, 1/s, 1/s²]
        Unit vectors and their derivatives.
    w_leg, alpha_leg : (T, n, 3) [rad/s, rad/s²]
        Leg angular velocity :math:`s \times \dot s` and acceleration :math:`s \times \ddot s`.
    vb, ab : (T, n, 3)
        Velocity and acceleration of the joints ``b``.
    J : (T, 6, n) [1 and m]
        Velocity Jacobian (transposed): :math:`\dot L = J^\top \xi`.
    """

    R: np.ndarray
    p: np.ndarray
    v: np.ndarray
    a: np.ndarray
    omega: np.ndarray
    alpha: np.ndarray
    r: np.ndarray
    base: np.ndarray
    L: np.ndarray
    Ld: np.ndarray
    Ldd: np.ndarray
    s: np.ndarray
    sd: np.ndarray
    sdd: np.ndarray
    w_leg: np.ndarray
    alpha_leg: np.ndarray
    vb: np.ndarray
    ab: np.ndarray
    J: np.ndarray

    @property
    def velocity_jacobian(self) -> np.ndarray:
        r"""``(T, n, 6)`` matrices with :math:`\dot L = J_v \xi` (``J_v = J^\top``)."""
        return np.transpose(self.J, (0, 2, 1))


def leg_kinematics(model, traj, check: bool = True, sample_offset: int = 0) -> LegKinematics:
    """Inverse kinematics for every sample of ``traj`` (see :class:`LegKinematics`).

    Parameters
    ----------
    model : dynamics.model.MCPM
    traj : dynamics.trajectory.Trajectory
    check : bool
        Raise :class:`PoseError` on a degenerate leg or one outside the stroke
        ``[model.module.leg.min_length, max_length]``, :class:`NonFiniteError` when a
        velocity or acceleration overflows, and :class:`SingularityError` when the condition
        number of ``J_t`` exceeds ``model.max_condition``. Messages count samples from 1.
    sample_offset : int
        Added to sample indices in error messages (when ``traj`` is a chunk of a longer one).
    """
    with np.errstate(all="ignore"):  # overflow on absurd values is checked below
        kin = _kinematics(model, traj)
    if check:
        leg = model.module.leg
        _check_lengths(kin.L, leg.min_length, leg.max_length, model, sample_offset)
        _check_finite(kin, sample_offset)
        _check_conditioning(kin.J, model, sample_offset)
    return kin


def _kinematics(model, traj) -> LegKinematics:
    q, qd, qdd = traj.q, traj.qd, traj.qdd
    R = rotation_matrix(q[:, 3:])
    omega, alpha = angular_velocity(q[:, 3:], qd[:, 3:], qdd[:, 3:])
    p, v, a = q[:, :3], qd[:, :3], qdd[:, :3]
    base = model.base_joints
    r = np.einsum("tij,nj->tni", R, model.platform_joints)
    d = p[:, None, :] + r - base[None]
    L = np.linalg.norm(d, axis=-1)
    Lsafe = np.where(L > 0, L, 1.0)
    s = d / Lsafe[..., None]
    w = omega[:, None, :]
    vb = v[:, None, :] + np.cross(w, r)
    ab = a[:, None, :] + np.cross(alpha[:, None, :], r) + np.cross(w, np.cross(w, r))
    Ld = np.einsum("tni,tni->tn", s, vb)
    sd = (vb - Ld[..., None] * s) / Lsafe[..., None]
    Ldd = np.einsum("tni,tni->tn", s, ab) + np.einsum("tni,tni->tn", sd, vb)
    sdd = (ab - Ldd[..., None] * s - 2.0 * Ld[..., None] * sd) / Lsafe[..., None]
    w_leg = np.cross(s, sd)
    alpha_leg = np.cross(s, sdd)
    J = np.concatenate([s, np.cross(r, s)], axis=-1).transpose(0, 2, 1)
    return LegKinematics(R, p, v, a, omega, alpha, r, base, L, Ld, Ldd, s, sd, sdd,
                         w_leg, alpha_leg, vb, ab, J)


def _leg_name(model, k: int) -> str:
    return model.leg_labels[k] if k < model.n_legs else f"index {k}"


def _check_lengths(L: np.ndarray, lo: float, hi: float, model, offset: int = 0) -> None:
    bad = (L < lo) | (L > hi) | ~np.isfinite(L)
    if bad.any():
        t, k = (int(i) for i in np.argwhere(bad)[0])
        if not np.isfinite(L[t, k]):
            kind = "length not finite (the pose is out of any reach: overflow)"
        elif L[t, k] <= 1e-12:
            kind = "degenerate (zero length)"
        else:
            kind = f"length {L[t, k]:.6g} m outside the stroke [{lo:g}, {hi:g}] m"
        t += offset
        raise PoseError(f"sample {t + 1}: leg {_leg_name(model, k)} {kind}", sample=t, leg=k)


def _check_finite(kin: LegKinematics, offset: int = 0) -> None:
    """Raise :class:`NonFiniteError` at the first sample whose rates overflow."""
    T = kin.L.shape[0]
    bad = np.zeros(T, dtype=bool)
    for arr in (kin.omega, kin.alpha, kin.Ld, kin.Ldd, kin.sd, kin.sdd, kin.ab, kin.J):
        bad |= ~np.isfinite(arr.reshape(T, -1)).all(axis=1)
    if bad.any():
        t = int(np.flatnonzero(bad)[0]) + offset
        raise NonFiniteError(f"sample {t + 1}: the leg velocities or accelerations are not "
                             f"finite (the trajectory's rates or accelerations are too large)",
                             sample=t)


def _condition_numbers(Js: np.ndarray) -> np.ndarray:
    """2-norm condition number of every ``(6, n)`` matrix (``inf`` when singular or not
    finite)."""
    cond = np.full(Js.shape[0], np.inf)
    ok = np.isfinite(Js).all(axis=(1, 2))
    if ok.any():
        sv = np.linalg.svd(Js[ok], compute_uv=False)
        with np.errstate(divide="ignore", invalid="ignore"):
            cond[ok] = np.where(sv[:, -1] > 0, sv[:, 0] / sv[:, -1], np.inf)
    return cond


def _check_conditioning(J: np.ndarray, model, offset: int = 0) -> None:
    with np.errstate(over="ignore"):
        Js = J.copy()
        Js[:, 3:, :] /= model.moment_scale
    cond = _condition_numbers(Js)
    bad = np.flatnonzero(cond > model.max_condition)
    if bad.size:
        t = int(bad[0])
        blame = ""
        if np.isfinite(Js[t]).all():
            # the leg contributing most to the weakest wrench direction is the one to blame
            _, _, Vt = np.linalg.svd(Js[t])
            k = int(np.argmax(np.abs(Vt[5])))
            blame = f"; leg {_leg_name(model, k)} contributes most to the weakest direction"
        else:
            k = None
        raise SingularityError(
            f"sample {t + offset + 1}: J_t is singular or badly conditioned (condition number "
            f"{cond[t]:.3g} > {model.max_condition:g}){blame}", sample=t + offset, leg=k)
