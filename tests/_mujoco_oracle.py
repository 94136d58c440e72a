"""An independent rigid-body oracle for the MCPM inverse dynamics, built on MuJoCo.

The model (``docs/validation.md``, "The MuJoCo oracle"), assembled at the home pose:

* ``platform``: a body with a free joint, frame at ``P`` (axes of ``{P}``), carrying the
  integrated platform's inertia; the load and every module platform are welded children
  (no joint) with their own mass, centroid and centroidal inertia (``{P}`` axes).
* leg ``k``: a ``cyl{k}`` body at ``a_k`` whose frame is the home leg frame ``{A}`` (Z along the
  leg), with two hinge joints about its X then (rotated) Y axis -- a universal joint with axes
  fixed to the base -- and the cylinder's inertia at ``(0, 0, l1)``; a child ``pis{k}`` body on a
  slide joint along Z, frame at ``b_k`` at home, piston inertia at ``(0, 0, -l2)``; a ``connect``
  equality from the piston's origin (``b_k``) to the platform (a ball joint: U-P-S leg).

:func:`evaluate` sets a consistent state (hinge angles by closed-form inverse kinematics, leg
joint rates from ``Jc qvel = 0``, accelerations from ``Jc qacc = -Jcdot qvel`` with
``mj_jacDot``), calls ``mj_inverse`` with constraints disabled and returns ``qfrc_inverse``, its
gravity-only part, the closure Jacobian ``Jc`` and the selector ``S`` of the slide dofs. Every
admissible leg-force vector satisfies ``qfrc_inverse = Jc^T lambda + S tau`` for some ``lambda``.

Nothing here uses the package's kinematics or dynamics: only the raw model data.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np


def _fmt(v) -> str:
    return " ".join(repr(float(x)) for x in np.ravel(v))


def _leg_frame(s: np.ndarray) -> np.ndarray:
    """Z = s, Y parallel to e_z x s, X = Y x Z (columns)."""
    y = np.cross([0.0, 0.0, 1.0], s)
    y = y / np.linalg.norm(y)
    return np.column_stack([np.cross(y, s), y, s])


def _quat(R: np.ndarray) -> np.ndarray:
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(R).ravel())
    return q


def _fullinertia(I: np.ndarray) -> str:
    return _fmt([I[0, 0], I[1, 1], I[2, 2], I[0, 1], I[0, 2], I[1, 2]])


def _leg_inertia(I: np.ndarray, axial_floor: float) -> np.ndarray:
    I = np.array(I, dtype=float)
    I[2, 2] = max(I[2, 2], axial_floor)
    return I


@dataclass
class Oracle:
    model: object  # the MCPM
    m: mujoco.MjModel
    d: mujoco.MjData
    frames0: np.ndarray  # (n, 3, 3) home leg frames
    L0: np.ndarray  # (n,) home leg lengths
    hinge1: np.ndarray  # (n,) qpos/dof addresses
    hinge2: np.ndarray
    slide: np.ndarray
    cyl_ids: np.ndarray
    pis_ids: np.ndarray
    platform_id: int


def build_mjcf(model, axial_floor: float = 1e-10) -> tuple[str, np.ndarray, np.ndarray]:
    """MJCF text of the oracle for ``model`` (an :class:`dynamics.MCPM`).

    ``axial_floor`` is the smallest axial inertia given to the leg bodies (MuJoCo wants a
    positive inertia; the spin-free leg model needs zero).
    Returns ``(xml, home leg frames (n, 3, 3), home leg lengths (n,))``.
    """
    home = np.asarray(model.home_pose, dtype=float)
    if np.abs(home[3:]).max() > 0:
        raise NotImplementedError("oracle assumes an unrotated home pose")
    P0 = home[:3]
    a = model.base_joints
    b_world = P0 + model.platform_joints
    d0 = b_world - a
    L0 = np.linalg.norm(d0, axis=1)
    frames = np.array([_leg_frame(v / n) for v, n in zip(d0, L0, strict=True)])
    leg = model.module.leg
    Icyl = _leg_inertia(leg.cylinder.inertia, axial_floor)
    Ipis = _leg_inertia(leg.piston.inertia, axial_floor)
    bodies = model.bodies
    plat = next(bd for bd in bodies if bd.name == "platform")
    others = [bd for bd in bodies if bd is not plat]
    gx = _fmt(model.gravity)
    lines = [
        '<mujoco model="mcpm_oracle">',
        f'  <option gravity="{gx}" timestep="0.001" integrator="RK4"/>',
        "  <worldbody>",
        f'    <body name="platform" pos="{_fmt(P0)}">',
        '      <freejoint name="free"/>',
        f'      <inertial pos="{_fmt(plat.com)}" mass="{plat.mass!r}" '
        f'fullinertia="{_fullinertia(plat.inertia)}"/>',
    ]
    for bd in others:
        lines += [
            f'      <body name="w_{bd.name}">',
            f'        <inertial pos="{_fmt(bd.com)}" mass="{bd.mass!r}" '
            f'fullinertia="{_fullinertia(bd.inertia)}"/>',
            "      </body>",
        ]
    lines.append("    </body>")
    for k in range(model.n_legs):
        lines += [
            f'    <body name="cyl{k}" pos="{_fmt(a[k])}" quat="{_fmt(_quat(frames[k]))}">',
            f'      <joint name="u1_{k}" type="hinge" axis="1 0 0"/>',
            f'      <joint name="u2_{k}" type="hinge" axis="0 1 0"/>',
            f'      <inertial pos="0 0 {leg.l1!r}" mass="{leg.cylinder.mass!r}" '
            f'fullinertia="{_fullinertia(Icyl)}"/>',
            f'      <body name="pis{k}" pos="0 0 {float(L0[k])!r}">',
            f'        <joint name="p_{k}" type="slide" axis="0 0 1"/>',
            f'        <inertial pos="0 0 {-leg.l2!r}" mass="{leg.piston.mass!r}" '
            f'fullinertia="{_fullinertia(Ipis)}"/>',
            "      </body>",
            "    </body>",
        ]
    lines += ["  </worldbody>", "  <equality>"]
    lines += [
        f'    <connect body1="pis{k}" body2="platform" anchor="0 0 0"/>'
        for k in range(model.n_legs)
    ]
    lines += ["  </equality>", "</mujoco>"]
    return "\n".join(lines), frames, L0


def build(model, axial_floor: float = 1e-10) -> Oracle:
    xml, frames, L0 = build_mjcf(model, axial_floor)
    m = mujoco.MjModel.from_xml_string(xml)
    m.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONSTRAINT
    d = mujoco.MjData(m)
    n = model.n_legs

    def jadr(name):
        jid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, name)
        assert m.jnt_qposadr[jid] == m.jnt_dofadr[jid] + 1  # one free joint first (7 vs 6)
        return m.jnt_dofadr[jid]

    def bid(name):
        return mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, name)

    return Oracle(
        model,
        m,
        d,
        frames,
        L0,
        np.array([jadr(f"u1_{k}") for k in range(n)]),
        np.array([jadr(f"u2_{k}") for k in range(n)]),
        np.array([jadr(f"p_{k}") for k in range(n)]),
        np.array([bid(f"cyl{k}") for k in range(n)]),
        np.array([bid(f"pis{k}") for k in range(n)]),
        bid("platform"),
    )


@dataclass
class State:
    qfrc: np.ndarray  # (nv,) qfrc_inverse with gravity
    qfrc_gravity: np.ndarray  # (nv,) at the same pose, zero velocity and acceleration
    Jc: np.ndarray  # (3n, nv) closure Jacobian
    S: np.ndarray  # (nv, n) slide-dof selector
    s: np.ndarray  # (n, 3) leg unit vectors
    omega_cyl: np.ndarray  # (n, 3) cylinder angular velocities (world)
    closure_error: float  # max |piston origin - platform point| [m]
    velocity_closure_error: float  # max |Jc qvel|
    qvel: np.ndarray
    qacc: np.ndarray

    def residual(self, tau: np.ndarray) -> float:
        """min over lambda of |qfrc - Jc^T lambda - S tau|, relative to |qfrc - qfrc_gravity|."""
        r = self.qfrc - self.S @ tau
        lam = np.linalg.lstsq(self.Jc.T, r, rcond=None)[0]
        return float(
            np.linalg.norm(r - self.Jc.T @ lam) / np.linalg.norm(self.qfrc - self.qfrc_gravity)
        )

    def least_norm(self) -> np.ndarray:
        """The least-norm admissible tau implied by MuJoCo alone."""
        Jt = self.Jc.T
        Pn = np.eye(Jt.shape[0]) - Jt @ np.linalg.pinv(Jt)
        return np.linalg.pinv(Pn @ self.S, rcond=1e-12) @ (Pn @ self.qfrc)


def _rot_world_to_hinges(frame0: np.ndarray, s: np.ndarray) -> tuple[float, float]:
    """Hinge angles with frame0 Rx(t1) Ry(t2) e_z = s."""
    u = frame0.T @ s
    return float(np.arctan2(-u[1], u[2])), float(np.arcsin(np.clip(u[0], -1, 1)))


def evaluate(orc: Oracle, p, R, v, omega, acc, alpha) -> State:
    """Inverse dynamics of the open tree at a consistent state.

    ``p, R``: pose of ``P``; ``v, omega``: velocity of ``P`` and angular velocity (world);
    ``acc, alpha``: their time derivatives (world).
    """
    model, m, d = orc.model, orc.m, orc.d
    n, nv = model.n_legs, m.nv
    bw = p + model.platform_joints @ R.T
    dvec = bw - model.base_joints
    L = np.linalg.norm(dvec, axis=1)
    s = dvec / L[:, None]
    qpos = np.zeros(m.nq)
    qpos[:3] = p
    qpos[3:7] = _quat(R)
    for k in range(n):
        t1, t2 = _rot_world_to_hinges(orc.frames0[k], s[k])
        qpos[orc.hinge1[k] + 1] = t1
        qpos[orc.hinge2[k] + 1] = t2
        qpos[orc.slide[k] + 1] = L[k] - orc.L0[k]
    d.qpos[:] = qpos
    d.qvel[:] = 0
    d.qacc[:] = 0
    mujoco.mj_kinematics(m, d)
    mujoco.mj_comPos(m, d)
    closure = float(np.abs(d.xpos[orc.pis_ids] - bw).max())

    jp1, jp2 = np.zeros((3, nv)), np.zeros((3, nv))
    Jc = np.zeros((3 * n, nv))
    for k in range(n):
        pt = d.xpos[orc.pis_ids[k]].copy()
        mujoco.mj_jac(m, d, jp1, None, pt, orc.pis_ids[k])
        mujoco.mj_jac(m, d, jp2, None, pt, orc.platform_id)
        Jc[3 * k : 3 * k + 3] = jp1 - jp2
    free = np.arange(6)
    legs = np.setdiff1d(np.arange(nv), free)
    xi = np.concatenate([v, R.T @ omega])
    qvel = np.zeros(nv)
    qvel[free] = xi
    qvel[legs] = np.linalg.solve(Jc[:, legs], -Jc[:, free] @ xi)
    d.qvel[:] = qvel
    mujoco.mj_comVel(m, d)
    Jcd = np.zeros((3 * n, nv))
    for k in range(n):
        pt = d.xpos[orc.pis_ids[k]].copy()
        mujoco.mj_jacDot(m, d, jp1, None, pt, orc.pis_ids[k])
        mujoco.mj_jacDot(m, d, jp2, None, pt, orc.platform_id)
        Jcd[3 * k : 3 * k + 3] = jp1 - jp2
    xid = np.concatenate([acc, R.T @ alpha])
    qacc = np.zeros(nv)
    qacc[free] = xid
    qacc[legs] = np.linalg.solve(Jc[:, legs], -Jc[:, free] @ xid - Jcd @ qvel)
    omega_cyl = np.zeros((n, 3))
    res = np.zeros(6)
    for k in range(n):
        mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_BODY, orc.cyl_ids[k], res, 0)
        omega_cyl[k] = res[:3]

    d.qacc[:] = qacc
    mujoco.mj_inverse(m, d)
    qfrc = d.qfrc_inverse.copy()
    d.qvel[:] = 0
    d.qacc[:] = 0
    mujoco.mj_inverse(m, d)
    qfrc_g = d.qfrc_inverse.copy()
    S = np.zeros((nv, n))
    S[orc.slide, np.arange(n)] = 1.0
    return State(
        qfrc, qfrc_g, Jc, S, s, omega_cyl, closure, float(np.abs(Jc @ qvel).max()), qvel, qacc
    )
