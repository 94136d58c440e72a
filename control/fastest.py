"""The fastest move along a trajectory's path within the leg force bounds, and its checks.

:func:`fastest_move` re-times the path of a trajectory (:func:`dynamics.path.path_of`) by
TOPP-RA with the leg forces as LP variables (:func:`allocator.fastest.fastest_parametrisation`)
and returns the re-timed trajectory. :func:`check_fastest` allocates it exactly (min-max within
the bounds, every sample certified) and the same path 1 % faster, which must be infeasible
somewhere if the move is the fastest.

The move's ``s''`` is constant over each grid interval and jumps at the grid points, and so do
the accelerations and the leg forces: every grid point has a left limit (the interval that
ends there; at rest before the start) and a right limit (the interval that starts there; at
rest after the end), :func:`limits`. :func:`check_fastest` certifies the allocation at both.
:func:`confirm_fastest` runs the move in the co-simulation (:func:`dynamics.cosim.cosimulate`)
with its exact motion between grid points and an exact allocation along it
(:class:`ExactMove`), and compares the motion legs' forces at the left limits: there the
simulator's soft constraints have settled over the whole interval of constant ``s''``, while
right after a jump their forces are in a transient of a few tens of constraint time
constants (``docs/methods.md``, "The fastest move").
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from allocator import AllocationProblem, InfeasibleError, allocate
from allocator.fastest import FastestMove, fastest_parametrisation
from dynamics import inverse_dynamics
from dynamics.cosim import CosimSettings
from dynamics.path import path_dynamics, path_of, retime
from dynamics.trajectory import Trajectory

__all__ = ["FastestResult", "ExactMove", "FASTEST_COSIM", "INTERVALS_PER_TIME_CONSTANT",
           "fastest_move", "check_fastest",
           "confirm_fastest", "limits", "scaled"]

FASTEST_COSIM = CosimSettings(timestep=5e-6, time_constant=2e-5)
"""Co-simulation settings for a fastest move whose shortest grid interval is at least
:data:`INTERVALS_PER_TIME_CONSTANT` constraint time constants (1.5 ms on Eq. (27)'s path at
2 x 2): the transient after each jump of the forces has then died out at the next grid point.
The step is a quarter of the time constant: with a step equal to it a force error remains
that grows with the square of the speed and does not shrink with the step.
:func:`confirm_fastest` shortens both for a move with shorter intervals."""
INTERVALS_PER_TIME_CONSTANT = 75.0
"""Shortest grid interval over the constraint time constant that :func:`confirm_fastest`
keeps."""


@dataclass(frozen=True)
class FastestResult:
    """The fastest move and the trajectory it gives.

    Attributes
    ----------
    move : allocator.fastest.FastestMove
    trajectory : dynamics.Trajectory
        The path re-timed: samples at the grid points, from rest to rest.
    source : dynamics.Trajectory
        The trajectory whose path it is.
    """

    move: FastestMove
    trajectory: Trajectory
    source: Trajectory

    @property
    def duration(self) -> float:
        return self.move.duration


def fastest_move(model, traj, lower, upper, grid: int = 200) -> FastestResult:
    """The minimum-time move along ``traj``'s path, from rest to rest, with an allocation
    within ``[lower, upper]`` at each of ``grid + 1`` grid points."""
    path = path_of(traj)
    s = np.linspace(0.0, 1.0, grid + 1)
    J, a, b, c = path_dynamics(model, path, s)
    move = fastest_parametrisation(s, J, a, b, c, lower, upper)
    return FastestResult(move, retime(path, s, move.x, move.u, move.t), traj)


def limits(result: FastestResult) -> tuple[Trajectory, Trajectory]:
    """The left and right limits of the move at its grid points, two trajectories with the
    grid points as samples: the left limit takes the ``s''`` of the interval that ends there
    (0 at the first point: at rest before the start), the right limit that of the interval
    that starts there (0 at the last point: at rest after the end)."""
    mv = result.move
    path = path_of(result.source)
    u = np.asarray(mv.u, float)
    q, qs, qss = path(mv.s)
    sd = np.sqrt(np.maximum(mv.x, 0.0))

    def side(sdd):
        return Trajectory(mv.t, q, qs * sd[:, None], qs * sdd[:, None] + qss * (sd**2)[:, None])

    return side(np.concatenate([[0.0], u])), side(np.append(u, 0.0))


class ExactMove:
    """The motion of a fastest move at any time, and an exact allocation along it, for
    :func:`dynamics.cosim.cosimulate` (``between=``).

    Over interval ``i`` (``t_i <= t < t_(i+1)``), ``s = s_i + s'_i tau + u_i tau^2 / 2`` with
    ``tau = t - t_i``; before the start the machine is at rest at ``s = 0``, after the end at
    ``s = 1``. The forces over the interval are ``w(t) + J^+ (b - J w(t))``, where ``w`` runs
    linearly from the right-limit allocation at ``t_i`` to the left-limit one at ``t_(i+1)``:
    they produce the wrench exactly at every time, are continuous within each interval and
    equal the given allocations at its ends.

    Parameters
    ----------
    model : dynamics.MCPM
    result : FastestResult
    left, right : (N + 1, n) [N]
        Allocations at the left and right limits of the grid points (:func:`limits`).
    """

    def __init__(self, model, result: FastestResult, left, right):
        self.model, self.result = model, result
        self.left, self.right = np.asarray(left, float), np.asarray(right, float)
        self._path = path_of(result.source)
        self._sd = np.sqrt(np.maximum(result.move.x, 0.0))

    def _at(self, t):
        mv = self.result.move
        t = np.atleast_1d(np.asarray(t, dtype=float))
        i = np.clip(np.searchsorted(mv.t, t, side="right") - 1, 0, mv.u.size - 1)
        inside = (t >= mv.t[0]) & (t < mv.t[-1])
        u = np.where(inside, mv.u[i], 0.0)
        tau = np.where(inside, t - mv.t[i], 0.0)
        sd = np.where(inside, self._sd[i] + u * tau, 0.0)
        s = np.where(inside, mv.s[i] + self._sd[i] * tau + 0.5 * u * tau**2,
                     np.where(t < mv.t[0], mv.s[0], mv.s[-1]))
        return t, i, inside, s, sd, u

    def motion(self, t):
        """``(q, qd, qdd)`` (k, 6) at the times ``t`` (k,)."""
        _, _, _, s, sd, u = self._at(t)
        q, qs, qss = self._path(s)
        return q, qs * sd[:, None], qs * u[:, None] + qss * (sd**2)[:, None]

    def forces(self, t):
        """Leg forces (k, n) [N] at the times ``t`` (k,)."""
        mv = self.result.move
        t, i, inside, _, _, _ = self._at(t)
        q, qd, qdd = self.motion(t)
        dyn = inverse_dynamics(self.model, Trajectory(np.arange(t.size, dtype=float), q, qd,
                                                      qdd), check=False)
        w = np.clip((t - mv.t[i]) / (mv.t[i + 1] - mv.t[i]), 0.0, 1.0)[:, None]
        base = (1.0 - w) * self.right[i] + w * self.left[i + 1]
        base[t < mv.t[0]] = self.left[0]
        base[t >= mv.t[-1]] = self.right[-1]
        resid = dyn.b - np.einsum("tij,tj->ti", dyn.J, base)
        return base + np.einsum("tji,ti->tj", np.linalg.pinv(dyn.J), resid)


def confirm_fastest(model, result: FastestResult, lower, upper, *, settings=None,
                    tolerances=None, motion_module=None, progress=None):
    """The fastest move in the co-simulation: min-max within the bounds at both limits of every
    grid point (certified), the exact motion and forces between them (:class:`ExactMove`),
    the motion legs' forces compared at the left limits (see the module docstring).

    Parameters
    ----------
    model : dynamics.MCPM
    result : FastestResult
    lower, upper : float or (n,) [N]
        The force bounds the move was planned for.
    settings : dynamics.cosim.CosimSettings, optional
        Default :data:`FASTEST_COSIM`, with the time constant and the step shortened for a
        move whose shortest interval is below :data:`INTERVALS_PER_TIME_CONSTANT` time
        constants.
    tolerances, motion_module, progress
        As for :func:`dynamics.cosim.cosimulate`.

    Returns
    -------
    dynamics.cosim.CosimResult
        Its ``t`` are the grid times, its comparison the left limits'.
    """
    from dynamics.cosim import cosimulate

    left, right = limits(result)
    forces = []
    for tr in (left, right):
        dyn = inverse_dynamics(model, tr)
        forces.append(allocate(AllocationProblem(dyn.J, dyn.b, lower=lower, upper=upper),
                               "minmax").forces)
    if settings is None:
        shortest = float(np.min(np.diff(result.move.t)))
        tc = min(FASTEST_COSIM.time_constant, shortest / INTERVALS_PER_TIME_CONSTANT)
        settings = dataclasses.replace(FASTEST_COSIM, time_constant=tc,
                                       timestep=min(FASTEST_COSIM.timestep, tc / 4.0))
    return cosimulate(model, left, forces[0], motion_module,
                      settings=settings, tolerances=tolerances,
                      progress=progress, between=ExactMove(model, result, *forces))


def scaled(traj: Trajectory, factor: float) -> Trajectory:
    """``traj`` run with its times multiplied by ``factor`` (rates divided by it, accelerations
    by its square)."""
    return Trajectory(traj.t * factor, traj.q, traj.qd / factor, traj.qdd / factor**2)


def check_fastest(model, result: FastestResult, lower, upper, faster: float = 0.99) -> dict:
    """Allocate the re-timed trajectory by min-max within the bounds (exact, certified) at both
    limits of every grid point (:func:`limits`), and the same trajectory with its times
    scaled by ``faster``: the first must be feasible at every sample, the second infeasible
    somewhere. Returns the figures (``H_N`` and ``gap`` the worse of the two limits,
    ``forces`` the allocation of :attr:`FastestResult.trajectory`)."""
    tr = result.trajectory
    dyn = inverse_dynamics(model, tr)
    res = allocate(AllocationProblem(dyn.J, dyn.b, lower=lower, upper=upper), "minmax")
    sides = []
    for side in limits(result):
        dyn_s = inverse_dynamics(model, side)
        sides.append(allocate(AllocationProblem(dyn_s.J, dyn_s.b, lower=lower, upper=upper),
                              "minmax"))
    fast = scaled(tr, faster)
    dyn_f = inverse_dynamics(model, fast)
    try:
        allocate(AllocationProblem(dyn_f.J, dyn_f.b, lower=lower, upper=upper), "minmax")
        infeasible_at = None
    except InfeasibleError as err:
        infeasible_at = err.sample
    return {"duration_s": result.duration, "samples": len(tr),
            "H_N": float(max(res.H, *(a.H for a in sides))),
            "gap": float(max(res.certificate.gap, *(a.certificate.gap for a in sides))),
            "H_left_N": float(sides[0].H), "H_right_N": float(sides[1].H),
            "faster_factor": faster,
            "faster_infeasible_sample": None if infeasible_at is None else infeasible_at + 1,
            "forces": res.forces}

