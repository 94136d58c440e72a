"""A MuJoCo model of an :class:`~dynamics.model.MCPM`, for forward co-simulation.

Built from the model object, assembled at the home pose, with every mass and inertia:

* ``platform``: a body with a free joint, frame at ``P`` (axes of ``{P}``), carrying the
  integrated platform's inertia; the load and every module platform are welded children.
* leg ``k``: a body ``cyl{k}`` at the base joint ``a_k`` whose frame is the home leg frame
  ``{A}``, with two hinges (a universal joint: X, then the rotated Y) and the cylinder's
  inertia at ``l1`` along the leg; a child ``pis{k}`` on a slide joint along the leg, frame at
  ``b_k`` at home, the piston's inertia at ``-l2``; a ``connect`` equality from the piston to
  the platform at ``b_k`` (a ball joint: a U-P-S leg, which is not over-constrained).
* force-driven leg: a ``motor`` on its slide (``ctrl`` = leg force [N], positive extending);
  with actuator time constants, a first-order actuator instead (``dyntype="filter"``: the
  force follows ``ctrl`` with ``d f / dt = (ctrl - f) / tau_k``, integrated with the rest of
  the state: under RK4 off the exact step response by ``(h / tau)^5 / 120`` of the change per
  step, where ``filterexact`` under RK4 falls 9 % short of it at ``h / tau = 0.2``),
  optionally clamped to a force range.
* motion-driven leg: its slide tied by a joint equality to a heavy driver body on a horizontal
  slide of its own, whose position and rate the simulation resets to the inverse-kinematics
  length and rate at every step, so every integrator stage sees a moving target.

The equality constraints are stiff (time constant a small multiple of the timestep, impedance
near 1) and solved by Newton's method; contacts are off. The reasons are in
``docs/validation.md``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .kinematics import leg_frames

__all__ = ["MujocoMCPM", "build_mujoco"]


def _fmt(v) -> str:
    return " ".join(repr(float(x)) for x in np.ravel(v))


def _fullinertia(I: np.ndarray) -> str:
    return _fmt([I[0, 0], I[1, 1], I[2, 2], I[0, 1], I[0, 2], I[1, 2]])


@dataclass(frozen=True)
class MujocoMCPM:
    """A compiled MuJoCo model of an MCPM and the addresses the co-simulation needs.

    Attributes
    ----------
    m : mujoco.MjModel
    xml : str
        The MJCF it was compiled from.
    frames0 : (n, 3, 3)
        Home leg frames ``{A}`` (columns in ``{O}``).
    L0 : (n,) [m]
        Home leg lengths (slide position 0).
    hinge1, hinge2, slide : (n,) int
        Dof addresses of each leg's joints.
    force_legs, motion_legs : (k,) int
        Legs (force order) driven by force and by motion.
    driver_dofs : (6,) int
        Dof addresses of the motion legs' drivers, in ``motion_legs`` order.
    piston_ids : (n,) int
        Body ids of the pistons.
    platform_id : int
    """

    m: object
    xml: str
    frames0: np.ndarray
    L0: np.ndarray
    hinge1: np.ndarray
    hinge2: np.ndarray
    slide: np.ndarray
    force_legs: np.ndarray
    motion_legs: np.ndarray
    driver_dofs: np.ndarray
    piston_ids: np.ndarray
    platform_id: int


def build_mujoco(model, motion_legs, *, timestep: float = 1e-3, integrator: str = "RK4",
                 time_constant: float | None = None, damping_ratio: float = 1.0,
                 impedance: float = 0.9999, driver_mass: float = 1e9,
                 solver_tolerance: float = 1e-10, solver_iterations: int = 100,
                 actuator_time_constants=None, force_range=None) -> MujocoMCPM:
    """Compile the MuJoCo model of ``model`` with the legs ``motion_legs`` driven by motion.

    Parameters
    ----------
    model : dynamics.MCPM
        Its home pose must be unrotated.
    motion_legs : sequence of int
        Legs (force order) driven by motion; every other leg is driven by force.
    timestep : float [s]
    integrator : {"RK4", "Euler", "implicitfast"}
    time_constant : float [s], optional
        Constraint time constant (``solref``); default the timestep (MuJoCo's own floor of
        two timesteps is then switched off).
    damping_ratio, impedance : float
        Constraint damping ratio and impedance (``solimp``).
    driver_mass : float [kg]
        Mass of each motion driver (its acceleration under the leg force must be negligible).
    solver_tolerance, solver_iterations
        Of MuJoCo's Newton constraint solver.
    actuator_time_constants : (n,) [s], optional
        First-order lag of each leg's force actuator (force order; ``0``: an ideal motor).
        The actuator's state ``act`` is the force it delivers.
    force_range : ((n,), (n,)) [N], optional
        Lower and upper limits of each leg's delivered force.
    """
    import mujoco

    home = np.asarray(model.home_pose, dtype=float)
    if np.abs(home[3:]).max() > 0:
        raise ValueError("the MuJoCo model is assembled at an unrotated home pose")
    tc = timestep if time_constant is None else float(time_constant)
    n = model.n_legs
    motion = np.array(sorted(int(k) for k in motion_legs), dtype=int)
    force = np.setdiff1d(np.arange(n), motion)
    P0 = home[:3]
    a = model.base_joints
    d0 = P0 + model.platform_joints - a
    L0 = np.linalg.norm(d0, axis=1)
    frames = leg_frames(d0 / L0[:, None])
    leg = model.module.leg
    bodies = model.bodies
    plat = next(bd for bd in bodies if bd.name == "platform")
    lines = [
        '<mujoco model="mcpm">',
        f'  <option gravity="{_fmt(model.gravity)}" timestep="{timestep!r}" '
        f'integrator="{integrator}" solver="Newton" jacobian="sparse" '
        f'tolerance="{solver_tolerance!r}" iterations="{int(solver_iterations)}">',
        '    <flag contact="disable"/>',
        "  </option>",
        f'  <default><equality solref="{tc!r} {damping_ratio!r}" '
        f'solimp="{impedance!r} {impedance!r} 0.001 0.5 2"/></default>',
        "  <worldbody>",
        f'    <body name="platform" pos="{_fmt(P0)}">',
        '      <freejoint name="free"/>',
        f'      <inertial pos="{_fmt(plat.com)}" mass="{plat.mass!r}" '
        f'fullinertia="{_fullinertia(plat.inertia)}"/>',
    ]
    for bd in bodies:
        if bd is plat:
            continue
        lines += [f'      <body name="w_{bd.name}">',
                  f'        <inertial pos="{_fmt(bd.com)}" mass="{bd.mass!r}" '
                  f'fullinertia="{_fullinertia(bd.inertia)}"/>',
                  "      </body>"]
    lines.append("    </body>")
    for k in range(n):
        q = np.zeros(4)
        mujoco.mju_mat2Quat(q, np.ascontiguousarray(frames[k]).ravel())
        lines += [
            f'    <body name="cyl{k}" pos="{_fmt(a[k])}" quat="{_fmt(q)}">',
            f'      <joint name="u1_{k}" type="hinge" axis="1 0 0"/>',
            f'      <joint name="u2_{k}" type="hinge" axis="0 1 0"/>',
            f'      <inertial pos="0 0 {leg.l1!r}" mass="{leg.cylinder.mass!r}" '
            f'fullinertia="{_fullinertia(leg.cylinder.inertia)}"/>',
            f'      <body name="pis{k}" pos="0 0 {float(L0[k])!r}">',
            f'        <joint name="p_{k}" type="slide" axis="0 0 1"/>',
            f'        <inertial pos="0 0 {-leg.l2!r}" mass="{leg.piston.mass!r}" '
            f'fullinertia="{_fullinertia(leg.piston.inertia)}"/>',
            "      </body>",
            "    </body>",
        ]
    for k in motion:
        lines += [f'    <body name="drv{k}" pos="0 0 -1">',
                  f'      <joint name="d_{k}" type="slide" axis="1 0 0"/>',
                  f'      <inertial pos="0 0 0" mass="{driver_mass!r}" diaginertia="1 1 1"/>',
                  "    </body>"]
    lines += ["  </worldbody>", "  <equality>"]
    lines += [f'    <connect body1="pis{k}" body2="platform" anchor="0 0 0"/>' for k in range(n)]
    lines += [f'    <joint joint1="p_{k}" joint2="d_{k}" polycoef="0 1 0 0 0"/>' for k in motion]
    lines += ["  </equality>", "  <actuator>"]
    tcs = np.zeros(n) if actuator_time_constants is None else np.broadcast_to(
        np.asarray(actuator_time_constants, dtype=float), (n,))
    for k in force:
        limit = "" if force_range is None else (
            f' forcelimited="true" forcerange="{float(force_range[0][k])!r} '
            f'{float(force_range[1][k])!r}"')
        if tcs[k] > 0:
            lines.append(f'    <general joint="p_{k}" gear="1" ctrllimited="false" '
                         f'dyntype="filter" dynprm="{float(tcs[k])!r}" gaintype="fixed" '
                         f'gainprm="1" biastype="none"{limit}/>')
        else:
            lines.append(f'    <motor joint="p_{k}" gear="1" ctrllimited="false"{limit}/>')
    lines += ["  </actuator>", "</mujoco>"]
    xml = "\n".join(lines)
    m = mujoco.MjModel.from_xml_string(xml)
    m.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_AUTORESET
    if tc < 2.0 * timestep:  # MuJoCo would otherwise raise the time constant to 2 timestep
        m.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_REFSAFE

    def dof(name):
        return int(m.jnt_dofadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, name)])

    def body(name):
        return int(mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, name))

    return MujocoMCPM(
        m=m, xml=xml, frames0=frames, L0=L0,
        hinge1=np.array([dof(f"u1_{k}") for k in range(n)]),
        hinge2=np.array([dof(f"u2_{k}") for k in range(n)]),
        slide=np.array([dof(f"p_{k}") for k in range(n)]),
        force_legs=force, motion_legs=motion,
        driver_dofs=np.array([dof(f"d_{k}") for k in motion], dtype=int),
        piston_ids=np.array([body(f"pis{k}") for k in range(n)]),
        platform_id=body("platform"),
    )
