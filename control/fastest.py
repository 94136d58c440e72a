"""The fastest move along a trajectory's path within the leg force bounds, and its checks.

:func:`fastest_move` re-times the path of a trajectory (:func:`dynamics.path.path_of`) by
TOPP-RA with the leg forces as LP variables (:func:`allocator.fastest.fastest_parametrisation`)
and returns the re-timed trajectory. :func:`check_fastest` allocates it exactly (min-max within
the bounds, every sample certified) and the same path 1 % faster, which must be infeasible
somewhere if the move is the fastest.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from allocator import AllocationProblem, InfeasibleError, allocate
from allocator.fastest import FastestMove, fastest_parametrisation
from dynamics import inverse_dynamics
from dynamics.path import path_dynamics, path_of, retime
from dynamics.trajectory import Trajectory

__all__ = ["FastestResult", "fastest_move", "check_fastest", "scaled"]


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


def scaled(traj: Trajectory, factor: float) -> Trajectory:
    """``traj`` run with its times multiplied by ``factor`` (rates divided by it, accelerations
    by its square)."""
    return Trajectory(traj.t * factor, traj.q, traj.qd / factor, traj.qdd / factor**2)


def check_fastest(model, result: FastestResult, lower, upper, faster: float = 0.99) -> dict:
    """Allocate the re-timed trajectory by min-max within the bounds (exact, certified), and
    the same trajectory with its times scaled by ``faster``: the first must be feasible at
    every sample, the second infeasible somewhere. Returns the figures."""
    tr = result.trajectory
    dyn = inverse_dynamics(model, tr)
    res = allocate(AllocationProblem(dyn.J, dyn.b, lower=lower, upper=upper), "minmax")
    fast = scaled(tr, faster)
    dyn_f = inverse_dynamics(model, fast)
    try:
        allocate(AllocationProblem(dyn_f.J, dyn_f.b, lower=lower, upper=upper), "minmax")
        infeasible_at = None
    except InfeasibleError as err:
        infeasible_at = err.sample
    return {"duration_s": result.duration, "samples": len(tr), "H_N": float(res.H),
            "gap": float(res.certificate.gap), "faster_factor": faster,
            "faster_infeasible_sample": None if infeasible_at is None else infeasible_at + 1,
            "forces": res.forces}

