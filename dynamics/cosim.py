r"""Forward co-simulation in MuJoCo: allocated forces drive the machine (Jiang et al., Figs 5-7).

Six legs (one module; by default the last, as in the paper) are driven by motion: they follow
the inverse-kinematics lengths and rates. Every other leg is driven by the given forces,
interpolated by a cubic spline between samples. MuJoCo integrates the whole machine; at every
sample the simulated pose is compared with the trajectory (the paper's Fig 6) and the forces
the simulator needs on the motion-driven legs with the allocated ones (Fig 7). If the
allocation is dynamically consistent with the model, both agree to the softness of the
simulator's constraints, whatever the allocation method.

With six motion legs and a well-conditioned Jacobian their forces are unique; with more, the
split among them is not, and the comparison would mean nothing, so exactly six are required.

:func:`open_loop` drives every leg by force instead. A machine under fixed leg forces is
exponentially unstable (the load is an inverted pendulum and compressed legs have a negative
stiffness), so the platform leaves the path; the drift's growth rate is set beside the rate
that a linearisation of :mod:`dynamics` predicts (:func:`predicted_growth_rate`).

The method, its settings and the accuracy reached are described in ``docs/validation.md``.
"""

from __future__ import annotations

import logging
import time
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field

import numpy as np
from scipy.interpolate import BPoly, CubicSpline

from .errors import CosimError, SimulationError
from .kinematics import leg_kinematics
from .mjcf import MujocoMCPM, build_mujoco
from .trajectory import Trajectory

__all__ = [
    "CosimSettings",
    "CosimTolerances",
    "CosimResult",
    "DivergenceError",
    "OpenLoopResult",
    "cosimulate",
    "open_loop",
    "predicted_growth_rate",
    "linearisation",
    "mass_matrix",
    "motion_legs_of",
]

_log = logging.getLogger(__name__)


@dataclass(frozen=True)
class CosimSettings:
    """Integrator and constraint settings of the co-simulation."""

    timestep: float = 1e-3
    """Integrator step [s]; a sample time between steps is reached by a shorter last step."""
    integrator: str = "RK4"
    """MuJoCo integrator; RK4 keeps faster trajectories accurate (Euler loses 20-100x there)."""
    time_constant: float | None = None
    """Constraint time constant [s] (``solref``); default the timestep. The constraints sag
    by about ``1e-4 force tc^2``, which sets the force error."""
    damping_ratio: float = 1.0
    """Constraint damping ratio."""
    impedance: float = 0.9999
    """Constraint impedance (``solimp``): close to 1 is stiff."""
    lead_in: float | None = None
    """Simulated time [s] before the first sample, for the constraints to settle; default
    ``50 time_constant``. The trajectory and the forces are extrapolated over it."""
    driver_mass: float = 1e9
    """Mass [kg] of each motion driver."""
    solver_tolerance: float = 1e-10
    """Tolerance of MuJoCo's Newton constraint solver."""
    solver_iterations: int = 100
    """Iteration limit of MuJoCo's Newton constraint solver."""

    def __post_init__(self):
        for name in ("timestep", "damping_ratio", "driver_mass", "solver_tolerance"):
            if not getattr(self, name) > 0:
                raise ValueError(f"CosimSettings.{name} must be > 0")
        if not 0 < self.impedance < 1:
            raise ValueError("CosimSettings.impedance must be in (0, 1)")
        if self.integrator not in ("RK4", "Euler", "implicitfast", "implicit"):
            raise ValueError(f"CosimSettings.integrator: unknown {self.integrator!r}")

    @property
    def tc(self) -> float:
        """The constraint time constant in use [s]."""
        return self.timestep if self.time_constant is None else self.time_constant

    @property
    def lead(self) -> float:
        """The lead-in in use [s]."""
        return 50.0 * self.tc if self.lead_in is None else self.lead_in


@dataclass(frozen=True)
class CosimTolerances:
    """What a co-simulation must reach to confirm an allocation."""

    position: float = 1e-5
    """Largest position error of ``P`` [m]."""
    attitude: float = 1e-5
    """Largest attitude error [rad] (angle of ``R_ref^T R``)."""
    force_max: float = 1e-3
    """Largest motion-leg force error, relative to the largest allocated force ``max |F|``."""
    force_rms: float = 2e-4
    """RMS motion-leg force error over legs and samples, relative to ``max |F|``."""


@dataclass(frozen=True)
class CosimResult:
    """A co-simulation along a trajectory.

    Attributes
    ----------
    t : (T,) [s]
        Sample times.
    pose, pose_ref : (T, 6) [m, rad]
        Simulated and reference pose ``(x, y, z, phi_x, phi_y, phi_z)``.
    position_error, attitude_error : (T,) [m, rad]
    motion_legs : (6,) int
        Motion-driven legs (force order).
    labels : tuple of str
        Their labels (``f12_1`` ...).
    forces_sim, forces_alloc : (T, 6) [N]
        Forces the simulator needs on the motion legs, and the allocated ones.
    force_scale : float [N]
        ``max |F|`` of the whole allocation.
    wall_time : float [s]
    settings : CosimSettings
    tolerances : CosimTolerances
    diverged : str or None
        Why the run stopped early (the simulation diverged before a sample), ``None`` for a
        run over every sample. A diverged run holds the samples before that one.
    """

    t: np.ndarray
    pose: np.ndarray
    pose_ref: np.ndarray
    position_error: np.ndarray
    attitude_error: np.ndarray
    motion_legs: np.ndarray
    labels: tuple
    forces_sim: np.ndarray
    forces_alloc: np.ndarray
    force_scale: float
    wall_time: float
    settings: CosimSettings
    tolerances: CosimTolerances = field(default_factory=CosimTolerances)
    diverged: str | None = None

    @property
    def force_error(self) -> np.ndarray:
        """``forces_sim - forces_alloc``, (T, 6) [N]."""
        return self.forces_sim - self.forces_alloc

    def failures(self) -> list[str]:
        """One message per tolerance the run misses (empty: the allocation is confirmed)."""
        tol, s = self.tolerances, self.summary()
        out = [self.diverged] if self.diverged else []
        if not self.t.size:
            return out
        if s["max_position_error_m"] > tol.position:
            out.append(f"position error {s['max_position_error_m']:.3g} m exceeds "
                       f"{tol.position:g} m")
        if s["max_attitude_error_rad"] > tol.attitude:
            out.append(f"attitude error {s['max_attitude_error_rad']:.3g} rad exceeds "
                       f"{tol.attitude:g} rad")
        worst = int(np.argmax(s["force_error_max_N"]))
        if s["force_error_max_relative"] > tol.force_max:
            out.append(f"motion-leg force error {s['force_error_max_N'][worst]:.4g} N on "
                       f"{self.labels[worst]} at t = {s['force_error_worst_t_s']:.6g} s is "
                       f"{s['force_error_max_relative']:.2e} of max |F| (limit "
                       f"{tol.force_max:g})")
        if s["force_error_rms_relative"] > tol.force_rms:
            out.append(f"RMS motion-leg force error {s['force_error_rms_relative']:.2e} of "
                       f"max |F| exceeds {tol.force_rms:g}")
        return out

    @property
    def passed(self) -> bool:
        """Whether every tolerance holds."""
        return not self.failures()

    def summary(self) -> dict:
        """The errors and the settings, as JSON-ready data (an error is ``None`` when no
        sample was reached; ``diverged`` says why a run stopped early)."""
        if not self.t.size:
            return {"samples": 0, "duration_s": 0.0, "motion_legs": list(self.labels),
                    "max_position_error_m": None, "max_attitude_error_rad": None,
                    "force_scale_N": self.force_scale, "force_error_max_N": None,
                    "force_error_rms_N": None, "force_error_max_relative": None,
                    "force_error_rms_relative": None, "force_error_worst_t_s": None,
                    "wall_time_s": self.wall_time, "diverged": self.diverged,
                    "settings": asdict(self.settings), "tolerances": asdict(self.tolerances)}
        err = self.force_error
        absmax = np.abs(err).max(axis=0)
        t_worst = self.t[int(np.unravel_index(np.argmax(np.abs(err)), err.shape)[0])]
        rms_leg = np.sqrt((err**2).mean(axis=0))
        rms = float(np.sqrt((err**2).mean()))
        return {
            "samples": int(self.t.size),
            "duration_s": float(self.t[-1] - self.t[0]),
            "motion_legs": list(self.labels),
            "max_position_error_m": float(self.position_error.max()),
            "max_attitude_error_rad": float(self.attitude_error.max()),
            "force_scale_N": self.force_scale,
            "force_error_max_N": [float(v) for v in absmax],
            "force_error_rms_N": [float(v) for v in rms_leg],
            "force_error_max_relative": float(absmax.max() / self.force_scale),
            "force_error_rms_relative": rms / self.force_scale,
            "force_error_worst_t_s": float(t_worst),
            "wall_time_s": self.wall_time,
            "diverged": self.diverged,
            "settings": asdict(self.settings),
            "tolerances": asdict(self.tolerances),
        }


@dataclass(frozen=True)
class OpenLoopResult:
    """Every leg driven by force: how the platform leaves the path.

    Attributes
    ----------
    t, drift : (k,) [s, m]
        Simulated times (one per step) and the position error of ``P`` there.
    drift_limit : float [m]
        The run stopped once the drift passed it (or at the end of the trajectory).
    drift_time : float or None [s]
        Time after the start when the drift passed ``drift_limit`` (``None``: never).
    growth_rate : float [1/s]
        Fitted slope of ``log(drift)`` over its last decade below the limit.
    predicted_rate : float [1/s]
        The largest growth rate of the linearised model under fixed leg forces.
    wall_time : float [s]
    diverged : str or None
        Why the run stopped before the drift passed the limit or the trajectory ended (the
        simulation diverged), else ``None``.
    """

    t: np.ndarray
    drift: np.ndarray
    drift_limit: float
    drift_time: float | None
    growth_rate: float
    predicted_rate: float
    wall_time: float
    diverged: str | None = None

    def summary(self) -> dict:
        """JSON-ready figures."""
        return {"drift_limit_m": self.drift_limit, "drift_time_s": self.drift_time,
                "growth_rate_per_s": self.growth_rate,
                "predicted_rate_per_s": self.predicted_rate, "wall_time_s": self.wall_time,
                "diverged": self.diverged}


class DivergenceError(SimulationError):
    """The co-simulation diverged: MuJoCo flagged its state as unstable, or the pose is not
    finite, before a sample.

    Attributes
    ----------
    result : CosimResult or OpenLoopResult
        The run up to the last sample (step) reached, with ``diverged`` saying where it
        stopped: the report of the run (``dynamics.cosim_report.write_cosim`` or
        ``write_open_loop`` writes it).
    """

    def __init__(self, message: str, result: CosimResult):
        self.result = result
        super().__init__(message)


# ------------------------------------------------------------------ inputs
def motion_legs_of(model, module: str | tuple[int, int] | None = None) -> np.ndarray:
    """The six legs (force order) of ``module`` (``"12"``, ``"1.10"`` or ``(1, 2)``; default:
    the last module)."""
    from .errors import ConfigError
    from .model import parse_module

    mods = model.module_indices
    if module is None:
        ij = mods[-1]
    else:
        if isinstance(module, str):
            try:
                ij = parse_module(module)
            except ConfigError as err:
                raise CosimError(f"motion module: {err}") from err
        else:
            ij = tuple(int(v) for v in module)
        if ij not in mods:
            raise CosimError(f"motion module {ij[0]}.{ij[1]} (row, column) is not in the "
                             f"{model.rows} x {model.cols} layout")
    k = mods.index(ij)
    return np.arange(6 * k, 6 * k + 6)


def _check_forces(model, traj, forces) -> np.ndarray:
    F = np.asarray(forces, dtype=float)
    if F.ndim != 2 or F.shape != (len(traj), model.n_legs):
        raise CosimError(f"forces must have shape ({len(traj)}, {model.n_legs}) (samples, legs "
                         f"of the {model.rows} x {model.cols} layout), got {F.shape}")
    bad = ~np.isfinite(F)
    if bad.any():
        t, k = np.argwhere(bad)[0]
        raise CosimError(f"force of leg {model.leg_labels[k]} at sample {t + 1} is not "
                         "finite")
    return F


def _check_motion_jacobian(model, kin, legs: np.ndarray) -> None:
    J = kin.J[:, :, legs].copy()
    J[:, 3:, :] /= model.moment_scale
    cond = np.linalg.cond(J)
    t = int(np.argmax(cond))
    if not cond[t] <= model.max_condition:
        raise CosimError(f"the Jacobian of the motion-driven legs is ill-conditioned at sample "
                         f"{t + 1} (condition {cond[t]:.3g} > {model.max_condition:g}): their "
                         "forces are not determined by the motion")


# ------------------------------------------------------------------ kinematics on the grid
class _Path:
    """Pose, rate and acceleration at any time: quintic Hermite through the samples
    (extrapolated by the end pieces)."""

    def __init__(self, traj):
        y = np.stack([traj.q, traj.qd, traj.qdd], axis=1)  # (T, 3, 6)
        self.poly = BPoly.from_derivatives(traj.t, y, extrapolate=True) if len(traj) > 1 \
            else None
        self.traj = traj

    def __call__(self, t: np.ndarray):
        t = np.atleast_1d(np.asarray(t, dtype=float))
        if self.poly is None:
            raise CosimError("a co-simulation needs at least 2 samples")
        return self.poly(t), self.poly(t, 1), self.poly(t, 2)


def _leg_motion(model, path: _Path, t: np.ndarray, chunk: int = 4096):
    """Leg lengths, rates and accelerations ``(k, n)`` at the times ``t`` along ``path``
    (:func:`~dynamics.kinematics.leg_kinematics`, a chunk of times at a time)."""
    out = [], [], []
    for a in range(0, t.size, chunk):
        tt = t[a:a + chunk]
        kin = leg_kinematics(model, Trajectory(tt, *path(tt)), check=False)
        for acc, v in zip(out, (kin.L, kin.Ld, kin.Ldd), strict=True):
            acc.append(v)
    return tuple(np.concatenate(v) for v in out)


def _unstable(d) -> bool:
    """MuJoCo flagged the state as unstable (a NaN, an infinity or a value beyond its limit in
    ``qpos``, ``qvel`` or ``qacc``). A huge value can still be finite, and with auto-reset off
    MuJoCo keeps it, so its warning counters are checked as well as finiteness."""
    import mujoco

    bad = (mujoco.mjtWarning.mjWARN_BADQPOS, mujoco.mjtWarning.mjWARN_BADQVEL,
           mujoco.mjtWarning.mjWARN_BADQACC)
    return any(d.warning[int(k)].number > 0 for k in bad)


@contextmanager
def _mujoco_warnings_logged():
    """Route MuJoCo's own warnings (an unstable simulation) to ``logging`` while a run lasts,
    instead of ``MUJOCO_LOG.TXT`` in the current directory; the previous handler is restored."""
    import mujoco

    previous = mujoco.get_mju_user_warning()
    mujoco.set_mju_user_warning(lambda msg: _log.info("MuJoCo: %s", msg))
    try:
        yield
    finally:
        mujoco.set_mju_user_warning(previous)


def _pose_from(qpos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(pose (6,), R) of the platform from the free joint's qpos."""
    import mujoco

    R = np.zeros(9)
    mujoco.mju_quat2Mat(R, qpos[3:7])
    R = R.reshape(3, 3)
    phi = np.array([np.arctan2(R[2, 1], R[2, 2]), -np.arcsin(np.clip(R[2, 0], -1, 1)),
                    np.arctan2(R[1, 0], R[0, 0])])
    return np.concatenate([qpos[:3], phi]), R


def _attitude_error(R: np.ndarray, R_ref: np.ndarray) -> float:
    """Angle [rad] of the rotation ``R_ref^T R`` (accurate for small angles too)."""
    A = R_ref.T @ R
    w = np.array([A[2, 1] - A[1, 2], A[0, 2] - A[2, 0], A[1, 0] - A[0, 1]])
    return float(np.arctan2(0.5 * np.linalg.norm(w), 0.5 * (np.trace(A) - 1.0)))


def _set_state(mm: MujocoMCPM, d, model, kin, i: int = 0) -> None:
    """A consistent state at sample ``i`` of the kinematics ``kin``: hinge angles in closed
    form, leg joint rates from the closure constraints."""
    import mujoco

    m = mm.m
    n = model.n_legs
    p, R, v, omega = kin.p[i], kin.R[i], kin.v[i], kin.omega[i]
    L, Ld, s = kin.L[i], kin.Ld[i], kin.s[i]
    qpos = m.qpos0.copy()
    qpos[:3] = p
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, np.ascontiguousarray(R).ravel())
    qpos[3:7] = quat
    for k in range(n):
        u = mm.frames0[k].T @ s[k]
        qpos[mm.hinge1[k] + 1] = np.arctan2(-u[1], u[2])
        qpos[mm.hinge2[k] + 1] = np.arcsin(np.clip(u[0], -1, 1))
        qpos[mm.slide[k] + 1] = L[k] - mm.L0[k]
    for i, k in enumerate(mm.motion_legs):
        qpos[mm.driver_dofs[i] + 1] = L[k] - mm.L0[k]
    d.qpos[:] = qpos
    d.qvel[:] = 0.0
    mujoco.mj_kinematics(m, d)
    mujoco.mj_comPos(m, d)
    nv = m.nv
    Jc = np.zeros((3 * n, nv))
    j1, j2 = np.zeros((3, nv)), np.zeros((3, nv))
    for k in range(n):
        pt = d.xpos[mm.piston_ids[k]].copy()
        mujoco.mj_jac(m, d, j1, None, pt, mm.piston_ids[k])
        mujoco.mj_jac(m, d, j2, None, pt, mm.platform_id)
        Jc[3 * k:3 * k + 3] = j1 - j2
    legs = np.concatenate([mm.hinge1, mm.hinge2, mm.slide])
    xi = np.concatenate([v, R.T @ omega])
    qvel = np.zeros(nv)
    qvel[:6] = xi
    qvel[legs] = np.linalg.solve(Jc[:, legs], -Jc[:, :6] @ xi)
    for i, k in enumerate(mm.motion_legs):
        qvel[mm.driver_dofs[i]] = Ld[k]
    d.qvel[:] = qvel
    d.time = 0.0


def _step_grid(t_start: float, t_samples: np.ndarray, dt: float):
    """Step start times and sizes from ``t_start`` through every sample time, and, per sample,
    the index of the step that ends on it."""
    starts, sizes, ends = [], [], []
    now = t_start
    for ts in t_samples:
        span = ts - now
        k = int(np.floor(span / dt + 1e-9))
        if k > 0:
            starts.append(now + dt * np.arange(k))
            sizes.append(np.full(k, dt))
        rest = span - k * dt
        if rest > 1e-9 * dt:
            starts.append(np.array([now + k * dt]))
            sizes.append(np.array([rest]))
        ends.append(sum(a.size for a in starts) - 1)
        now = ts
    return np.concatenate(starts), np.concatenate(sizes), np.array(ends)


# ------------------------------------------------------------------ co-simulation
@_mujoco_warnings_logged()
def cosimulate(model, traj, forces, motion_module=None, *, motion_legs=None,
               settings: CosimSettings | None = None,
               tolerances: CosimTolerances | None = None, progress=None,
               between=None) -> CosimResult:
    """Drive ``model`` along ``traj`` with ``forces`` on all but six motion-driven legs.

    Parameters
    ----------
    model : dynamics.MCPM
    traj : dynamics.Trajectory
        ``T`` samples.
    forces : (T, n) [N]
        Allocated leg forces in force order (any method, or a file).
    motion_module : str or (int, int), optional
        The motion-driven module (``"12"``; default: the last one).
    motion_legs : sequence of int, optional
        Motion-driven legs instead of a module; exactly six.
    settings : CosimSettings, optional
    tolerances : CosimTolerances, optional
        Recorded in the result; :meth:`CosimResult.failures` checks them.
    progress : callable, optional
        ``progress(done, total)`` every sample.
    between : object, optional
        The motion and the forces between samples when they are known exactly and not smooth
        (a re-timed trajectory whose acceleration jumps): ``between.motion(t)`` gives
        ``(q, qd, qdd)`` (k, 6) and ``between.forces(t)`` the leg forces (k, n) at the
        times ``t`` (k,). Default: a quintic Hermite through the samples and a cubic spline
        of the forces.

    Returns
    -------
    CosimResult

    Raises
    ------
    CosimError
        Bad forces (shape, non-finite), not exactly six motion legs, or an ill-conditioned
        motion Jacobian.
    DivergenceError
        The simulation diverged (a :class:`~dynamics.errors.SimulationError`); its
        ``result`` holds the samples before, for the report.
    """
    import mujoco

    settings = settings or CosimSettings()
    tolerances = tolerances or CosimTolerances()
    F = _check_forces(model, traj, forces)
    legs = motion_legs_of(model, motion_module) if motion_legs is None else np.array(
        sorted(set(int(k) for k in motion_legs)))
    if legs.size != 6 or legs.min() < 0 or legs.max() >= model.n_legs:
        raise CosimError(f"exactly six motion-driven legs are needed (their forces are then "
                         f"unique), got {legs.size}")
    if len(traj) < 2:
        raise CosimError("a co-simulation needs at least 2 samples")
    kin = leg_kinematics(model, traj, check=False)  # the samples: reference and read-out
    _check_motion_jacobian(model, kin, legs)
    t0 = time.perf_counter()
    mm = build_mujoco(model, legs, timestep=settings.timestep, integrator=settings.integrator,
                      time_constant=settings.tc, damping_ratio=settings.damping_ratio,
                      impedance=settings.impedance, driver_mass=settings.driver_mass,
                      solver_tolerance=settings.solver_tolerance,
                      solver_iterations=settings.solver_iterations)
    m = mm.m
    d = mujoco.MjData(m)
    path = _Path(traj) if between is None else between.motion
    t_start = traj.t[0] - settings.lead
    starts, sizes, ends = _step_grid(t_start, traj.t, settings.timestep)
    # motion targets at every step start, their acceleration (a force on the heavy driver)
    # at every step middle, and the force legs' forces there
    L, Ld, _ = _leg_motion(model, path, starts)
    drive_pos = L[:, legs] - mm.L0[legs]
    drive_vel = Ld[:, legs]
    drive_frc = settings.driver_mass * _leg_motion(model, path, starts + 0.5 * sizes)[2][:, legs]
    spline = CubicSpline(traj.t, F[:, mm.force_legs], axis=0) if mm.force_legs.size else None
    if spline is None:
        ctrl = np.zeros((starts.size, 0))
    elif between is None:
        ctrl = spline(starts + 0.5 * sizes)
    else:
        ctrl = np.asarray(between.forces(starts + 0.5 * sizes))[:, mm.force_legs]
    t_first = np.array([t_start])
    _set_state(mm, d, model, leg_kinematics(model, Trajectory(t_first, *path(t_first)),
                                            check=False))
    d.time = t_start
    qadr = mm.driver_dofs + 1
    dadr = mm.driver_dofs
    # samples: reference, simulated
    qr = traj.q
    L_s, Ld_s, Ldd_s, R_ref = kin.L, kin.Ld, kin.Ldd, kin.R
    pose = np.empty((len(traj), 6))
    f_sim = np.empty((len(traj), 6))
    pos_err = np.empty(len(traj))
    att_err = np.empty(len(traj))
    dt = settings.timestep
    j = 0
    for i, end in enumerate(ends):
        while j <= end:
            if sizes[j] != dt:
                m.opt.timestep = sizes[j]
            d.qpos[qadr] = drive_pos[j]
            d.qvel[dadr] = drive_vel[j]
            d.qfrc_applied[dadr] = drive_frc[j]
            d.ctrl[:] = ctrl[j]
            mujoco.mj_step(m, d)
            if sizes[j] != dt:
                m.opt.timestep = dt
            j += 1
        # the state at the sample: drivers on target, forces at the sample time, then forward
        d.qpos[qadr] = L_s[i, legs] - mm.L0[legs]
        d.qvel[dadr] = Ld_s[i, legs]
        d.qfrc_applied[dadr] = settings.driver_mass * Ldd_s[i, legs]
        if spline is not None:
            d.ctrl[:] = F[i, mm.force_legs]
        mujoco.mj_forward(m, d)
        if _unstable(d) or not (np.isfinite(d.qpos).all() and abs(d.time - traj.t[i]) < 1e-6):
            why = f"the simulation diverged before sample {i + 1} (t = {traj.t[i]:g} s)"
            result = _result(model, traj, F, legs, i, pose, pos_err, att_err, f_sim,
                             time.perf_counter() - t0, settings, tolerances, why)
            raise DivergenceError(why, result)
        pose[i], R = _pose_from(d.qpos)
        pos_err[i] = float(np.linalg.norm(d.qpos[:3] - qr[i, :3]))
        att_err[i] = _attitude_error(R, R_ref[i])
        f_sim[i] = -d.qfrc_constraint[dadr]
        if progress is not None:
            progress(i + 1, len(traj))
    wall = time.perf_counter() - t0
    _log.info("co-simulation: %d samples in %.1f s", len(traj), wall)
    return _result(model, traj, F, legs, len(traj), pose, pos_err, att_err, f_sim, wall,
                   settings, tolerances)


def _result(model, traj, F, legs, k, pose, pos_err, att_err, f_sim, wall, settings,
            tolerances, diverged=None) -> CosimResult:
    """The result of the first ``k`` samples."""
    labels = tuple(model.leg_labels[j] for j in legs)
    return CosimResult(traj.t[:k].copy(), pose[:k].copy(), traj.q[:k].copy(),
                       pos_err[:k].copy(), att_err[:k].copy(), legs, labels,
                       f_sim[:k].copy(), F[:k, legs].copy(),
                       float(max(np.abs(F).max(), 1.0)), wall, settings, tolerances,
                       diverged)


# ------------------------------------------------------------------ open loop
def linearisation(model, traj, tau, sample: int = 0, h: float = 1e-6):
    """``(M, K)`` (6, 6) of the platform under the fixed leg forces ``tau`` (n,) [N] about a
    sample: ``M dqdd = K dq`` with ``M = db/dqdd`` and ``K = d(J tau - b)/dq`` (central
    differences of :func:`dynamics.inverse_dynamics`; ``q`` the trajectory's coordinates)."""
    from .inverse import inverse_dynamics
    from .trajectory import Trajectory

    tau = np.asarray(tau, dtype=float)
    q0, qd0, qdd0 = traj.q[sample], traj.qd[sample], traj.qdd[sample]
    E = np.eye(6)
    qs = np.concatenate([q0 + h * E, q0 - h * E])
    dyn = inverse_dynamics(model, Trajectory(np.arange(12.0), qs, np.repeat(qd0[None], 12, 0),
                                             np.repeat(qdd0[None], 12, 0)), check=False)
    f = np.einsum("tij,j->ti", dyn.J, tau) - dyn.b
    return mass_matrix(model, traj, sample), (f[:6] - f[6:]).T / (2 * h)


def mass_matrix(model, traj, sample: int = 0) -> np.ndarray:
    """``M = db/dqdd`` (6, 6) at a sample [kg, kg·m, kg·m²]: ``b`` is affine in ``qdd``."""
    from .inverse import inverse_dynamics
    from .trajectory import Trajectory

    q, qd, qdd = traj.q[sample], traj.qd[sample], traj.qdd[sample]
    qdds = np.concatenate([qdd + np.eye(6), qdd[None]])
    dyn = inverse_dynamics(model, Trajectory(np.arange(7.0), np.repeat(q[None], 7, 0),
                                             np.repeat(qd[None], 7, 0), qdds), check=False)
    return (dyn.b[:6] - dyn.b[6][None]).T


def predicted_growth_rate(model, traj, forces, sample: int = 0, h: float = 1e-6) -> float:
    """The largest growth rate [1/s] of the platform under fixed leg forces, by linearisation.

    With the leg forces ``tau`` held at their values at ``sample``, the platform obeys
    ``J(q) tau = b(q, qd, qdd)``; linearised about the sample (:func:`linearisation`),
    ``M dqdd = K dq``, and the rate is ``sqrt`` of the largest real eigenvalue of ``M^-1 K``
    (0 if none is positive).
    """
    M, K = linearisation(model, traj, np.asarray(forces, dtype=float)[sample], sample, h)
    mu = np.linalg.eigvals(np.linalg.solve(M, K))
    real = mu.real[np.abs(mu.imag) < 1e-9 * max(1.0, np.abs(mu).max())]
    return float(np.sqrt(real.max())) if real.size and real.max() > 0 else 0.0


@_mujoco_warnings_logged()
def open_loop(model, traj, forces, *, drift_limit: float = 1e-3,
              settings: CosimSettings | None = None) -> OpenLoopResult:
    """Drive every leg by ``forces`` (no motion legs) from the first sample's exact state until
    the position of ``P`` drifts by ``drift_limit`` [m] from the trajectory.

    Returns the drift history, the time it took, its fitted growth rate and the rate the
    linearised model predicts (:func:`predicted_growth_rate`). A diverged simulation raises
    :class:`DivergenceError` holding the result up to the last step reached.
    """
    import mujoco

    settings = settings or CosimSettings()
    F = _check_forces(model, traj, forces)
    if not drift_limit > 0:
        raise CosimError("the drift limit must be > 0")
    t0 = time.perf_counter()
    mm = build_mujoco(model, [], timestep=settings.timestep, integrator=settings.integrator,
                      time_constant=settings.tc, damping_ratio=settings.damping_ratio,
                      impedance=settings.impedance, solver_tolerance=settings.solver_tolerance,
                      solver_iterations=settings.solver_iterations)
    m = mm.m
    d = mujoco.MjData(m)
    path = _Path(traj)
    dt = settings.timestep
    n_steps = int(np.floor((traj.t[-1] - traj.t[0]) / dt + 1e-9))
    starts = traj.t[0] + dt * np.arange(n_steps)
    ctrl = CubicSpline(traj.t, F, axis=0)(starts + 0.5 * dt)
    q_ref, _, _ = path(starts + dt)
    first = Trajectory(traj.t[:1], traj.q[:1], traj.qd[:1], traj.qdd[:1])
    _set_state(mm, d, model, leg_kinematics(model, first, check=False))
    d.time = traj.t[0]
    ts, drift = [], []
    drift_time = diverged = None
    for j in range(n_steps):
        d.ctrl[:] = ctrl[j]
        mujoco.mj_step(m, d)
        e = float(np.linalg.norm(d.qpos[:3] - q_ref[j, :3]))
        if _unstable(d) or not np.isfinite(e):
            diverged = f"the open-loop simulation diverged at t = {d.time:g} s"
            break
        ts.append(d.time - traj.t[0])
        drift.append(e)
        if e > drift_limit:
            drift_time = float(d.time - traj.t[0])
            break
    ts, drift = np.array(ts), np.array(drift)
    band = (drift > 0.1 * min(drift_limit, drift.max(initial=0.0))) & (drift > 0)
    if band.sum() >= 3:
        growth = float(np.polyfit(ts[band], np.log(drift[band]), 1)[0])
    else:
        growth = float("nan")
    predicted = predicted_growth_rate(model, traj, F, 0)
    result = OpenLoopResult(ts, drift, drift_limit, drift_time, growth, predicted,
                            time.perf_counter() - t0, diverged)
    if diverged:
        raise DivergenceError(diverged, result)
    return result
