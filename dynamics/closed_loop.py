r"""Closed-loop co-simulation in MuJoCo: the allocator inside the machine's controller.

Every leg is force-driven through an actuator model; a task-space controller closes the loop
on the platform's pose at a control rate, and an allocation policy turns its wrench command
into leg forces at every control tick:

* **actuators**: first-order lag ``d f_k / dt = (u_k - f_k) / tau_k`` from the commanded force
  ``u_k`` (held over the control tick) to the delivered force ``f_k``, with a seeded per-leg
  spread of ``tau_k``, optional force noise and force limits (MuJoCo's ``filter`` actuator
  dynamics, integrated by RK4 with the rest of the state; see
  :func:`dynamics.mjcf.build_mujoco`);
* **controller** (:class:`Controller`): computed torque in the trajectory's coordinates
  ``q = (x, y, z, phi_x, phi_y, phi_z)``: the feedforward wrench ``b`` of
  :func:`dynamics.inverse_dynamics` at the reference, plus ``M (Kp e + Kd de/dt + Ki int e)``
  with ``M = db/dqdd`` (the model's mass matrix in those coordinates) and gains that place the
  error poles at the stated closed-loop bandwidth;
* **allocation** (:class:`Policy`): any callable that returns leg forces with
  ``J_t tau = w`` for the commanded wrench ``w``; :class:`LeastNormPolicy` and
  :class:`PlanPolicy` are here, the optimising policies are built on the allocator by
  :mod:`control.policies`;
* **leg failure** (:class:`LegFailure`): at a chosen time a leg's force goes to zero (it is
  passive); after a detection delay the policy drops the leg and reallocates.

The controller sees the exact state (pose and twist, no sensor noise). Its Jacobian and
feedforward are evaluated at the reference pose: the tracking errors are micrometres, and the
difference to the measured pose's is of second order in them.

With ideal actuators every allocation that satisfies ``J_t tau = w`` gives the same motion;
with a lag the wrench error is ``-sum_k tau_k J_t[:, k] du_k/dt`` to first order, so a change
of the forces inside the null space of ``J_t`` disturbs the platform only through the spread of
the ``tau_k``. The method and what it measures are described in ``docs/validation.md``.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import asdict, dataclass, field
from typing import Protocol

import numpy as np
import scipy.linalg

from .cosim import (
    CosimSettings,
    DivergenceError,
    _mujoco_warnings_logged,
    _Path,
    _set_state,
    linearisation,
    mass_matrix,
)
from .errors import CosimError
from .inverse import inverse_dynamics
from .kinematics import angular_velocity, leg_kinematics
from .mjcf import build_mujoco
from .trajectory import Trajectory

__all__ = [
    "Actuators",
    "Controller",
    "LegFailure",
    "Policy",
    "LeastNormPolicy",
    "PlanPolicy",
    "ClosedLoopResult",
    "closed_loop",
    "controller_gains",
    "loop_spectral_radius",
    "mass_matrix",
]

_log = logging.getLogger(__name__)

SETTLE = 1.0
"""Time [s] after the start that the summary's "after the first second" figures leave out."""


# ------------------------------------------------------------------ settings
@dataclass(frozen=True)
class Actuators:
    """The legs' force actuators.

    Attributes
    ----------
    time_constant : float [s]
        Nominal first-order lag ``tau`` (default 5 ms; ``0``: ideal actuators).
    spread : float
        Relative spread of ``tau`` between legs: leg ``k`` has ``tau (1 + spread u_k)`` with
        ``u_k`` uniform in ``[-1, 1]`` (default 0.10, i.e. +-10 %).
    seed : int
        Seed of the spread and of the noise.
    noise : float [N]
        Standard deviation of a white force noise added to every command at every tick.
    lower, upper : float or (n,) [N], optional
        Limits of the delivered force (clamped by the actuator).
    """

    time_constant: float = 5e-3
    spread: float = 0.10
    seed: int = 0
    noise: float = 0.0
    lower: float | np.ndarray | None = None
    upper: float | np.ndarray | None = None

    def __post_init__(self):
        if not (math.isfinite(self.time_constant) and self.time_constant >= 0):
            raise CosimError(f"actuator time constant must be >= 0 s, got {self.time_constant}")
        if not (math.isfinite(self.spread) and 0 <= self.spread < 1):
            raise CosimError(f"actuator spread must be in [0, 1), got {self.spread}")
        if not (math.isfinite(self.noise) and self.noise >= 0):
            raise CosimError(f"force noise must be >= 0 N, got {self.noise}")

    def time_constants(self, n: int) -> np.ndarray:
        """Per-leg time constants ``(n,)`` [s] (seeded)."""
        u = np.random.default_rng(self.seed).uniform(-1.0, 1.0, n)
        return self.time_constant * (1.0 + self.spread * u)

    def limits(self, n: int):
        """``(lower, upper)`` as ``(n,)`` arrays [N], or ``None`` when unlimited."""
        if self.lower is None and self.upper is None:
            return None
        lo = np.broadcast_to(-np.inf if self.lower is None else self.lower, (n,)).astype(float)
        hi = np.broadcast_to(np.inf if self.upper is None else self.upper, (n,)).astype(float)
        if np.any(lo > hi):
            raise CosimError("actuator force limits: a lower limit is above its upper limit")
        return lo, hi

    @property
    def ideal(self) -> bool:
        return self.time_constant == 0


@dataclass(frozen=True)
class Controller:
    """Task-space controller: feedforward plus PD or PID on the pose error.

    Attributes
    ----------
    bandwidth : float [Hz]
        Closed-loop bandwidth ``f``: with ``omega = 2 pi f`` the error poles sit at ``-omega``
        (a double pole for PD, ``Kp = omega^2, Kd = 2 omega``; a triple one with the integral
        term, ``Kp = 3 omega^2, Kd = 3 omega, Ki = omega^3``).
    rate : float [Hz]
        Control rate: the allocator is called and the command held once per tick.
    integral : bool
        Add the integral term (removes a steady error, such as a wrong payload mass).
    """

    bandwidth: float = 10.0
    rate: float = 1000.0
    integral: bool = True

    def __post_init__(self):
        for name in ("bandwidth", "rate"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise CosimError(f"controller {name} must be > 0 Hz, got {v}")

    @property
    def period(self) -> float:
        return 1.0 / self.rate


@dataclass(frozen=True)
class LegFailure:
    """A leg whose force goes to zero during the run.

    Attributes
    ----------
    leg : int
        The leg (force order, from 0).
    time : float [s]
        When it fails (trajectory time).
    detection_delay : float [s]
        After this delay the policy drops the leg and reallocates (default 10 ms).
    reallocate : bool
        ``False``: the policy is never told and keeps commanding the leg.
    """

    leg: int
    time: float
    detection_delay: float = 0.01
    reallocate: bool = True

    def __post_init__(self):
        if not (math.isfinite(self.detection_delay) and self.detection_delay >= 0):
            raise CosimError(f"detection delay must be >= 0 s, got {self.detection_delay}")


# ------------------------------------------------------------------ policies
class Policy(Protocol):
    """An allocator in the loop: leg forces for a commanded wrench, once per control tick."""

    name: str

    def __call__(self, k: int, t: float, J: np.ndarray, w: np.ndarray,
                 out: np.ndarray) -> None:
        """Write into ``out`` (n,) [N] forces with ``J tau = w``; ``J``: (6, n), ``w``: (6,)
        [N, N·m]; ``k``: the tick, ``t``: its time [s]."""

    def drop(self, leg: int) -> None:
        """The leg is passive from now on: its force is zero."""

    # optional: ``stats() -> dict``, counts of the run (recorded in the result)


def _solve_rows(J: np.ndarray, r: np.ndarray, alive: np.ndarray | None) -> np.ndarray:
    """The least-norm ``x`` with ``J x = r`` over the legs ``alive`` (all when ``None``)."""
    if alive is None:
        return J.T @ np.linalg.solve(J @ J.T, r)
    x = np.zeros(J.shape[1])
    Ja = J[:, alive]
    x[alive] = Ja.T @ np.linalg.solve(Ja @ Ja.T, r)
    return x


class LeastNormPolicy:
    """Moore--Penrose allocation ``tau = J^+ w`` over the legs not dropped."""

    name = "least_norm"

    def __init__(self, n: int):
        self.n = n
        self._alive: np.ndarray | None = None

    def __call__(self, k, t, J, w, out):
        out[:] = _solve_rows(J, w, self._alive)

    def drop(self, leg: int) -> None:
        alive = np.ones(self.n, bool) if self._alive is None else self._alive.copy()
        alive[leg] = False
        self._alive = alive


class PlanPolicy:
    """A whole-trajectory plan as feedforward; the rest of the wrench allocated online by the
    least change from the plan: ``tau = tau_plan(t) + J^+ (w - J tau_plan(t))``.

    Parameters
    ----------
    t : (T,) [s]
        The plan's sample times.
    forces : (T, n) [N]
        The planned forces (a cubic spline between samples).
    """

    name = "plan"

    def __init__(self, t, forces):
        from scipy.interpolate import CubicSpline

        self.n = forces.shape[1]
        spline = CubicSpline(np.asarray(t, float), np.asarray(forces, float), axis=0)
        self._x = spline.x
        self._c = np.ascontiguousarray(spline.c)  # (4, T - 1, n): the cubic of each interval
        self._plan = np.empty(self.n)
        self._alive: np.ndarray | None = None

    def plan(self, t: float) -> np.ndarray:
        """The planned forces at ``t`` [s] (n,) [N] (the workspace's array: overwritten by the
        next call)."""
        i = min(max(int(np.searchsorted(self._x, t, side="right")) - 1, 0), self._x.size - 2)
        dt = t - self._x[i]
        c = self._c
        p = self._plan
        np.multiply(c[0, i], dt, out=p)
        for k in (1, 2):
            p += c[k, i]
            p *= dt
        p += c[3, i]
        return p

    def __call__(self, k, t, J, w, out):
        plan = self.plan(t)
        if self._alive is not None:
            plan[~self._alive] = 0.0
        out[:] = plan + _solve_rows(J, w - J @ plan, self._alive)

    def drop(self, leg: int) -> None:
        alive = np.ones(self.n, bool) if self._alive is None else self._alive.copy()
        alive[leg] = False
        self._alive = alive


# ------------------------------------------------------------------ gains and stability
def controller_gains(controller: Controller) -> tuple[float, float, float]:
    """``(Kp, Kd, Ki)`` [1/s², 1/s, 1/s³] of the error dynamics (see :class:`Controller`)."""
    w = 2.0 * math.pi * controller.bandwidth
    if controller.integral:
        return 3.0 * w * w, 3.0 * w, w ** 3
    return w * w, 2.0 * w, 0.0


def loop_spectral_radius(M: np.ndarray, K: np.ndarray, controller: Controller,
                         time_constant: float) -> float:
    """Spectral radius of the sampled closed loop, linearised about a sample.

    Plant: ``M dq'' = K dq + w`` (``K``: the stiffness of the machine under fixed leg forces,
    :func:`dynamics.cosim.linearisation`), the delivered wrench ``w`` following the command
    with the lag ``time_constant`` (none when 0), the command held over the control period
    (zero-order hold, discretised exactly) and set from the state at the tick's start. Below
    1 the loop is stable.
    """
    h = controller.period
    kp, kd, ki = controller_gains(controller)
    Minv = np.linalg.inv(M)
    Z, I = np.zeros((6, 6)), np.eye(6)
    if time_constant > 0:
        A = np.block([[Z, I, Z], [Minv @ K, Z, Minv], [Z, Z, -I / time_constant]])
        B = np.vstack([Z, Z, I / time_constant])
    else:
        A = np.block([[Z, I], [Minv @ K, Z]])
        B = np.vstack([Z, Minv])
    ns = A.shape[0]
    big = np.zeros((ns + 6, ns + 6))
    big[:ns, :ns], big[:ns, ns:] = A * h, B * h
    ex = scipy.linalg.expm(big)
    Ad, Bd = ex[:ns, :ns], ex[:ns, ns:]
    # state (x, z) with z the integral of the error; command u = -M (kp q + kd qd + ki z)
    C = np.zeros((6, ns))
    C[:, :6], C[:, 6:12] = kp * M, kd * M
    top = np.hstack([Ad - Bd @ C, -Bd @ (ki * M)])
    bottom = np.hstack([np.zeros((6, ns)), I])
    bottom[:, :6] += h * I
    cl = np.vstack([top, bottom]) if ki else np.asarray(Ad - Bd @ C)
    return float(np.abs(np.linalg.eigvals(cl)).max())


# ------------------------------------------------------------------ result
@dataclass(frozen=True)
class ClosedLoopResult:
    """A closed-loop run along a trajectory, one row per control tick.

    Attributes
    ----------
    policy : str
        The allocation policy's name.
    t : (K,) [s]
        Tick times.
    pose_error : (K, 6) [m, rad]
        Reference minus simulated pose ``(x, y, z, phi_x, phi_y, phi_z)`` at the tick.
    position_error, attitude_error : (K,) [m, rad]
        ``|p_ref - p|`` and the angle of ``R_ref^T R``.
    mutation : (K,) [N]
        ``max_k |u_k(t) - u_k(t - h)|``: the largest change of a commanded force over a tick.
    null_rate : (K,) [N/s]
        ``|P_null (u(t) - u(t - h))| / h``: the rate of the commanded forces inside the null
        space of ``J_t`` (``P_null = I - J^+ J``).
    wrench_error : (K, 6) [N, N·m]
        ``J_t (f - u)`` at the end of the tick: delivered minus commanded wrench.
    latency : (K,) [s]
        Wall time of the policy's call.
    forces, delivered : (K, n) [N] or None
        Commanded and delivered (end of tick) forces, when kept.
    time_constants : (n,) [s]
    failure : LegFailure or None
    wall_time : float [s]
    stopped : str or None
        Why the run ended before the trajectory did (the simulation diverged, the policy
        failed), else ``None``; the arrays hold the ticks before.
    settings : dict
        The controller, actuator and simulation settings.
    policy_stats : dict
        The policy's own counts (``stats()``, when it has one), e.g. fallbacks.
    """

    policy: str
    t: np.ndarray
    pose_error: np.ndarray
    position_error: np.ndarray
    attitude_error: np.ndarray
    mutation: np.ndarray
    null_rate: np.ndarray
    wrench_error: np.ndarray
    latency: np.ndarray
    forces: np.ndarray | None
    delivered: np.ndarray | None
    time_constants: np.ndarray
    failure: LegFailure | None
    wall_time: float
    stopped: str | None = None
    settings: dict = field(default_factory=dict)
    policy_stats: dict = field(default_factory=dict)

    def after(self, t_from: float) -> np.ndarray:
        """Mask of the ticks at or after ``t_from`` [s]."""
        return self.t >= t_from - 1e-12

    def settled(self) -> np.ndarray:
        """Mask of the ticks after the first second (:data:`SETTLE`; every tick of a
        shorter run)."""
        m = self.after(self.t[0] + SETTLE) if self.t.size else np.zeros(0, bool)
        return m if m.any() else np.ones_like(self.t, bool)

    def summary(self, reference: ClosedLoopResult | None = None) -> dict:
        """JSON-ready figures: errors after the first second (max, RMS), mutation, null-space
        rate, latency; with a failure, its peak error and the time to return within the
        ``reference`` (intact) run's maximum."""
        s: dict = {"policy": self.policy, "ticks": int(self.t.size),
                   "wall_time_s": self.wall_time, "stopped": self.stopped,
                   "policy_stats": self.policy_stats, "settings": self.settings}
        if not self.t.size:
            return s
        m = self.settled()
        pe, ae = self.position_error[m], self.attitude_error[m]
        lat = self.latency[1:] if self.latency.size > 1 else self.latency
        s.update({
            "settle_s": SETTLE,
            "position_error_max_um": float(pe.max() * 1e6),
            "position_error_rms_um": float(np.sqrt((pe**2).mean()) * 1e6),
            "attitude_error_max_urad": float(ae.max() * 1e6),
            "attitude_error_rms_urad": float(np.sqrt((ae**2).mean()) * 1e6),
            "mutation_max_N": float(self.mutation[1:].max(initial=0.0)),
            "null_rate_max_N_per_s": float(self.null_rate[1:].max(initial=0.0)),
            "null_rate_rms_N_per_s": float(np.sqrt((self.null_rate[1:] ** 2).mean())
                                           if self.null_rate.size > 1 else 0.0),
            "wrench_error_max_N": float(np.abs(self.wrench_error[m, :3]).max()),
            "latency_median_us": float(np.median(lat) * 1e6),
            "latency_p99_us": float(np.percentile(lat, 99) * 1e6),
            "latency_max_us": float(lat.max() * 1e6),
        })
        if self.failure is not None:
            f = self.failure
            s["failure"] = {"leg": f.leg, "time_s": f.time,
                            "detection_delay_s": f.detection_delay,
                            "reallocate": f.reallocate}
            after = self.after(f.time)
            if after.any():
                s["failure"]["peak_position_error_um"] = float(
                    self.position_error[after].max() * 1e6)
                s["failure"]["peak_attitude_error_urad"] = float(
                    self.attitude_error[after].max() * 1e6)
            if reference is not None and reference.t.size:
                s["failure"].update(_recovery(self, reference, f.time))
        return s


RETURN_FACTOR = 2.0
"""A failed run has returned once both its errors stay within this multiple of the intact
run's maximum (after the first second)."""


def _recovery(run: ClosedLoopResult, ref: ClosedLoopResult, t_fail: float) -> dict:
    """Time after the failure from which both errors stay within :data:`RETURN_FACTOR` times
    the intact run's maximum after the first second (``None``: not by the end of the run;
    a run of a second or less: over all its ticks)."""
    rm = ref.settled()
    p_lim, a_lim = ref.position_error[rm].max(), ref.attitude_error[rm].max()
    after = run.after(t_fail)
    out_of = after & ((run.position_error > RETURN_FACTOR * p_lim)
                      | (run.attitude_error > RETURN_FACTOR * a_lim))
    limits = {"intact_position_error_max_um": float(p_lim * 1e6),
              "intact_attitude_error_max_urad": float(a_lim * 1e6),
              "return_factor": RETURN_FACTOR}
    if not out_of.any():
        return {**limits, "return_time_s": 0.0}
    last = int(np.flatnonzero(out_of)[-1])
    if last == run.t.size - 1:
        return {**limits, "return_time_s": None}
    return {**limits, "return_time_s": float(run.t[last + 1] - t_fail)}


# ------------------------------------------------------------------ the loop
def _reference(ctrl_model, path: _Path, ticks: np.ndarray):
    """Reference pose, rates, feedforward ``J, b`` and ``E^-1`` (Euler rates from the angular
    velocity) at the tick times."""
    q, qd, qdd = path(ticks)
    dyn = inverse_dynamics(ctrl_model, Trajectory(ticks, q, qd, qdd), check=False,
                           keep_kinematics=True)
    phi = q[:, 3:]
    E = np.stack([angular_velocity(phi, np.repeat(e[None], len(ticks), 0),
                                   np.zeros_like(phi))[0] for e in np.eye(3)], axis=-1)
    return q, qd, dyn.J, dyn.b, dyn.kinematics.R, np.linalg.inv(E)


def _null_rate(J: np.ndarray, du: np.ndarray, h: float) -> np.ndarray:
    """``|(I - J^+ J) du| / h`` per row: ``J`` (c, 6, n), ``du`` (c, n)."""
    r = np.einsum("cin,cn->ci", J, du)
    y = np.linalg.solve(np.einsum("cin,cjn->cij", J, J), r[..., None])[..., 0]
    return np.linalg.norm(du - np.einsum("cin,ci->cn", J, y), axis=1) / h


@_mujoco_warnings_logged()
def closed_loop(model, traj, policy: Policy, *, actuators: Actuators | None = None,
                controller: Controller | None = None, failure: LegFailure | None = None,
                controller_model=None, settings: CosimSettings | None = None,
                keep_forces: bool = False, duration: float | None = None,
                progress=None, chunk: int = 2048) -> ClosedLoopResult:
    """Run ``model`` along ``traj`` under closed-loop force control with ``policy``.

    Parameters
    ----------
    model : dynamics.MCPM
        The plant (simulated in MuJoCo).
    traj : dynamics.Trajectory
        The reference; the run starts at its first sample, in its exact state.
    policy : Policy
        The allocator in the loop.
    actuators : Actuators, optional
    controller : Controller, optional
    failure : LegFailure, optional
    controller_model : dynamics.MCPM, optional
        The model the controller believes in (feedforward and mass matrix); default ``model``.
    settings : CosimSettings, optional
        Physics step and constraint settings; the control period must be a whole number of
        physics steps.
    keep_forces : bool
        Keep the commanded and delivered forces of every tick in the result.
    duration : float [s], optional
        Simulate only this long from the first sample (default: the whole trajectory).
    progress : callable, optional
        ``progress(done, total)`` after every chunk of ticks.

    Raises
    ------
    CosimError
        Settings that do not fit (a leg or failure time out of range, a control period that
        is not a whole number of physics steps, gains that make the linearised loop
        unstable).
    DivergenceError
        The simulation diverged; its ``result`` holds the ticks before.
    """
    import mujoco

    actuators = actuators or Actuators()
    controller = controller or Controller()
    settings = settings or CosimSettings()
    ctrl_model = controller_model or model
    n = model.n_legs
    if len(traj) < 2:
        raise CosimError("a co-simulation needs at least 2 samples")
    h, dt = controller.period, settings.timestep
    sub = int(round(h / dt))
    if sub < 1 or abs(sub * dt - h) > 1e-9 * h:
        raise CosimError(f"the control period {h:g} s must be a whole number of physics steps "
                         f"({dt:g} s)")
    t_first, t_last = float(traj.t[0]), float(traj.t[-1])
    span = t_last - t_first if duration is None else min(float(duration), t_last - t_first)
    if not span > 0:
        raise CosimError(f"duration must be > 0 s, got {duration}")
    n_ticks = int(math.floor(span / h + 1e-9))
    if failure is not None:
        if not 0 <= failure.leg < n:
            raise CosimError(f"failed leg {failure.leg} is out of range: the layout has legs "
                             f"0 to {n - 1}")
        if not t_first <= failure.time < t_first + n_ticks * h:
            raise CosimError(f"failure time {failure.time:g} s is outside the run "
                             f"({t_first:g} to {t_first + n_ticks * h:g} s)")
    taus = np.zeros(n) if actuators.ideal else actuators.time_constants(n)
    limits = actuators.limits(n)
    # stability of the linearised loop (slowest and fastest actuator), before any work
    M = mass_matrix(ctrl_model, traj, 0)
    tau0 = np.empty(n)
    dyn0 = inverse_dynamics(ctrl_model, Trajectory(traj.t[:1], traj.q[:1], traj.qd[:1],
                                                   traj.qdd[:1]), check=False)
    tau0[:] = _solve_rows(dyn0.J[0], dyn0.b[0], None)
    _, K = linearisation(model, traj, tau0, 0)
    rho = max(loop_spectral_radius(M, K, controller, float(tc))
              for tc in {float(taus.min()), float(taus.max())})
    if not rho < 1.0:
        raise CosimError(f"the loop is unstable with a {controller.bandwidth:g} Hz bandwidth at "
                         f"{controller.rate:g} Hz control and {taus.max() * 1e3:g} ms actuator "
                         f"lag (spectral radius {rho:.4f} of the linearised loop): lower the "
                         "bandwidth or raise the control rate")
    kp, kd, ki = controller_gains(controller)
    t0 = time.perf_counter()
    mm = build_mujoco(model, [], timestep=dt, integrator=settings.integrator,
                      time_constant=settings.tc, damping_ratio=settings.damping_ratio,
                      impedance=settings.impedance, solver_tolerance=settings.solver_tolerance,
                      solver_iterations=settings.solver_iterations,
                      actuator_time_constants=taus, force_range=limits)
    m = mm.m
    d = mujoco.MjData(m)
    path = _Path(traj)
    first = Trajectory(traj.t[:1], traj.q[:1], traj.qd[:1], traj.qdd[:1])
    _set_state(mm, d, model, leg_kinematics(model, first, check=False))
    d.time = t_first
    lagged = m.na == n
    if lagged:
        d.act[:] = tau0  # actuators in steady state on the first sample's least-norm forces
    rng = np.random.default_rng(actuators.seed + 1)
    bad = [int(j) for j in (mujoco.mjtWarning.mjWARN_BADQPOS, mujoco.mjtWarning.mjWARN_BADQVEL,
                            mujoco.mjtWarning.mjWARN_BADQACC)]  # as cosim._unstable
    ticks = t_first + h * np.arange(n_ticks)
    pose_err = np.zeros((n_ticks, 6))
    pos_err = np.zeros(n_ticks)
    att_err = np.zeros(n_ticks)
    mutation = np.zeros(n_ticks)
    null_rate = np.zeros(n_ticks)
    wrench_err = np.zeros((n_ticks, 6))
    latency = np.zeros(n_ticks)
    keep_u = np.zeros((n_ticks, n)) if keep_forces else None
    keep_f = np.zeros((n_ticks, n)) if keep_forces else None
    z = np.zeros(6)
    u = np.zeros(n)
    u_prev = tau0.copy()
    R = np.zeros(9)
    failed = detected = False
    stopped = None
    done = 0
    for a in range(0, n_ticks, chunk):
        c = min(chunk, n_ticks - a)
        q_ref, qd_ref, J, b, R_ref, Einv = _reference(ctrl_model, path, ticks[a:a + c])
        U = np.empty((c, n))
        Fd = np.empty((c, n))
        for i in range(c):
            k = a + i
            tk = ticks[k]
            qpos, qvel = d.qpos, d.qvel
            mujoco.mju_quat2Mat(R, qpos[3:7])
            phi = (math.atan2(R[7], R[8]), -math.asin(max(-1.0, min(1.0, R[6]))),
                   math.atan2(R[3], R[0]))
            e = q_ref[i].copy()
            e[:3] -= qpos[:3]
            e[3:] -= phi
            Rm = R.reshape(3, 3)
            wv = Rm @ qvel[3:6]
            de = qd_ref[i].copy()
            de[:3] -= qvel[:3]
            de[3:] -= Einv[i] @ wv
            pose_err[k] = e
            pos_err[k] = math.sqrt(e[0] * e[0] + e[1] * e[1] + e[2] * e[2])
            A = R_ref[i].T @ Rm  # attitude error: the angle of R_ref^T R
            sx, sy, sz = A[2, 1] - A[1, 2], A[0, 2] - A[2, 0], A[1, 0] - A[0, 1]
            att_err[k] = math.atan2(0.5 * math.sqrt(sx * sx + sy * sy + sz * sz),
                                    0.5 * (A[0, 0] + A[1, 1] + A[2, 2] - 1.0))
            z += h * e
            w = b[i] + M @ (kp * e + kd * de + ki * z)
            if failure is not None:
                if not failed and tk >= failure.time - 1e-12:
                    m.actuator_gainprm[failure.leg, 0] = 0.0
                    failed = True
                if (failed and not detected and failure.reallocate
                        and tk >= failure.time + failure.detection_delay - 1e-12):
                    policy.drop(failure.leg)
                    detected = True
            s0 = time.perf_counter()
            try:
                policy(k, tk, J[i], w, u)
            except Exception as err:  # the allocator's own error, reported with the run
                stopped = f"the allocator failed at t = {tk:g} s: {err}"
                break
            latency[k] = time.perf_counter() - s0
            U[i] = u
            if actuators.noise:
                d.ctrl[:] = u + actuators.noise * rng.standard_normal(n)
            else:
                d.ctrl[:] = u
            for _ in range(sub):
                mujoco.mj_step(m, d)
            if any(d.warning[j].number for j in bad) or not np.isfinite(d.qpos[:3]).all():
                stopped = f"the simulation diverged after t = {tk:g} s"
                break
            # the force at the tick's end: the filter state (MuJoCo's actuator_force is the
            # one its last step started from)
            np.multiply(d.act if lagged else d.ctrl, m.actuator_gainprm[:, 0], out=Fd[i])
            if limits is not None:
                np.clip(Fd[i], limits[0], limits[1], out=Fd[i])
        else:
            i = c
        # per-chunk figures of the ticks reached
        if i:
            prev = np.vstack([u_prev[None], U[:i - 1]])
            du = U[:i] - prev
            mutation[a:a + i] = np.abs(du).max(axis=1)
            null_rate[a:a + i] = _null_rate(J[:i], du, h)
            wrench_err[a:a + i] = np.einsum("cin,cn->ci", J[:i], Fd[:i] - U[:i])
            u_prev = U[i - 1].copy()
            if keep_forces:
                keep_u[a:a + i], keep_f[a:a + i] = U[:i], Fd[:i]
        done = a + i
        if progress is not None:
            progress(done, n_ticks)
        if stopped:
            break
    wall = time.perf_counter() - t0
    cfg = {"controller": asdict(controller), "physics": asdict(settings),
           "actuators": {**asdict(actuators), "lower": _jsonable(actuators.lower),
                         "upper": _jsonable(actuators.upper)},
           "gains": {"kp": kp, "kd": kd, "ki": ki}, "spectral_radius": rho}
    sl = slice(0, done)
    result = ClosedLoopResult(
        getattr(policy, "name", type(policy).__name__), ticks[sl].copy(), pose_err[sl].copy(),
        pos_err[sl].copy(), att_err[sl].copy(), mutation[sl].copy(), null_rate[sl].copy(),
        wrench_err[sl].copy(), latency[sl].copy(),
        None if keep_u is None else keep_u[sl].copy(),
        None if keep_f is None else keep_f[sl].copy(), taus, failure, wall, stopped, cfg,
        dict(policy.stats()) if hasattr(policy, "stats") else {})
    _log.info("closed loop (%s): %d ticks in %.1f s", result.policy, done, wall)
    if stopped:
        raise DivergenceError(stopped, result)
    return result


def _jsonable(v):
    if v is None:
        return None
    a = np.asarray(v, dtype=float)
    return float(a) if a.ndim == 0 else [float(x) for x in a]
