r"""The fastest move along a path within the force bounds: time-optimal path parametrisation by
reachability analysis (TOPP-RA; Pham and Pham, *IEEE T-RO* 2018), with the leg forces kept as
LP variables.

Along a path ``q(s)``, ``s`` in ``[0, 1]``, the wrench the legs must produce is
``a(s) s'' + b(s) s'^2 + c(s)`` (inverse dynamics with ``q' = q_s s'``,
``q'' = q_s s'' + q_ss s'^2``). With ``x = s'^2`` and ``u = s''`` on a grid ``s_0 .. s_N``
(``x_(i+1) = x_i + 2 (s_(i+1) - s_i) u_i``), the interval ``i`` is admissible from ``x`` with
``u`` when an allocation exists at both its ends: ``J_i tau_i = a_i u + b_i x + c_i`` and
``J_(i+1) tau_(i+1) = a_(i+1) u + b_(i+1) (x + 2 d_i u) + c_(i+1)``, within
``lo <= tau <= hi`` (TOPP-RA's first-order interpolation scheme: the re-timed trajectory is
feasible at every grid point with either interval's acceleration). The admissible set is the
projection of the allocation polytope, so every step is an LP over ``(u, x, tau_i,
tau_(i+1))`` with ``2 n + 2`` variables and twelve equality rows:

* backward, the controllable sets ``K_i = [x_lo, x_hi]``: the ``x`` from which some admissible
  ``u`` reaches ``K_(i+1)`` (two LPs, ``min x`` and ``max x``), from ``K_N = {0}`` (rest at
  the end);
* forward, from ``x_0 = 0`` (rest at the start): the largest admissible ``u`` with
  ``x_i + 2 d_i u`` in ``K_(i+1)`` (one LP).

TOPP-RA's greedy forward pass is time-optimal for the discretised problem. The LPs are solved
by HiGHS; each chosen ``(u_i, x_i)`` comes with its forces, re-checked after the fact.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from .errors import InfeasibleError, InvalidProblemError, NotOptimalError

__all__ = ["FastestMove", "fastest_parametrisation", "grid_times"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class FastestMove:
    """A time-optimal parametrisation.

    Attributes
    ----------
    s : (N + 1,)
        Grid of the path parameter.
    x : (N + 1,) [1/s²]
        ``s'^2`` at the grid points (0 at both ends).
    u : (N,) [1/s²]
        ``s''`` over each interval.
    t : (N + 1,) [s]
        Time at the grid points; ``t[-1]`` is the duration of the move.
    forces : (N + 1, n) [N]
        An allocation within the bounds at every grid point (the LP's).
    controllable : (N + 1, 2)
        The controllable sets ``[x_lo, x_hi]``.
    """

    s: np.ndarray
    x: np.ndarray
    u: np.ndarray
    t: np.ndarray
    forces: np.ndarray
    controllable: np.ndarray

    @property
    def duration(self) -> float:
        return float(self.t[-1])


def grid_times(s: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Times [s] at the grid points of a parametrisation with ``s'^2 = x`` (constant ``s''``
    over each interval: ``dt = 2 ds / (sqrt(x_i) + sqrt(x_(i+1)))``)."""
    v = np.sqrt(np.maximum(x, 0.0))
    den = v[:-1] + v[1:]
    if np.any(den <= 0):
        raise InvalidProblemError("x", "two consecutive grid points at rest: the move never "
                                  "gets there")
    return np.concatenate([[0.0], np.cumsum(2.0 * np.diff(s) / den)])


class _LP:
    """The LP of interval ``i`` over ``z = (u, x, tau_i, tau_(i+1))``, solved by HiGHS."""

    def __init__(self, J0, a0, b0, c0, J1, a1, b1, c1, d, lo, hi):
        n = J0.shape[1]
        self.n = n
        A = np.zeros((12, 2 * n + 2))
        A[:6, 0], A[:6, 1], A[:6, 2:n + 2] = -a0, -b0, J0
        A[6:, 0], A[6:, 1], A[6:, n + 2:] = -(a1 + 2.0 * d * b1), -b1, J1
        self.A_eq = A
        self.b_eq = np.concatenate([c0, c1])
        self.bounds = [(None, None), (0.0, None), *zip(lo, hi, strict=True),
                       *zip(lo, hi, strict=True)]
        self.d = d

    def solve(self, cost, K_next, x_fixed=None):
        """``cost . z`` minimised with ``x + 2 d u`` in ``K_next``; ``None`` if infeasible."""
        from scipy.optimize import linprog

        bounds = list(self.bounds)
        if x_fixed is not None:
            bounds[1] = (x_fixed, x_fixed)
        row = np.zeros(2 * self.n + 2)
        row[0], row[1] = 2.0 * self.d, 1.0
        res = linprog(cost, A_ub=np.vstack([row, -row]),
                      b_ub=np.array([K_next[1], -K_next[0]]), A_eq=self.A_eq,
                      b_eq=self.b_eq, bounds=bounds, method="highs")
        if res.status == 2:
            return None
        if res.status != 0:
            raise NotOptimalError(f"HiGHS: TOPP-RA LP status {res.status}: {res.message}")
        return res.x


def fastest_parametrisation(s, J, a, b, c, lower, upper, *, tol: float = 1e-9) -> FastestMove:
    """TOPP-RA on the grid ``s`` (see the module docstring).

    Parameters
    ----------
    s : (N + 1,)
        Increasing grid of the path parameter.
    J : (N + 1, 6, n) [1, m]
    a, b, c : (N + 1, 6) [N, N·m]
        ``a s'' + b s'^2 + c`` is the wrench the legs must produce.
    lower, upper : float or (n,) [N]
        Force bounds.

    Raises
    ------
    InfeasibleError
        The path cannot be followed at all (not even at rest), naming the first grid point.
    """
    s = np.asarray(s, dtype=float)
    N1 = s.size
    if N1 < 2 or not np.all(np.diff(s) > 0):
        raise InvalidProblemError("s", "needs at least 2 increasing grid points")
    n = J.shape[2]
    lo = np.broadcast_to(np.asarray(lower, float), (n,))
    hi = np.broadcast_to(np.asarray(upper, float), (n,))
    d = np.diff(s)
    lps = [_LP(J[i], a[i], b[i], c[i], J[i + 1], a[i + 1], b[i + 1], c[i + 1], d[i], lo, hi)
           for i in range(N1 - 1)]
    K = np.zeros((N1, 2))
    e_x = np.zeros(2 * n + 2)
    e_x[1] = 1.0
    for i in range(N1 - 2, -1, -1):  # backward: the controllable sets, from K_N = {0}
        lo_x = lps[i].solve(e_x, K[i + 1])
        if lo_x is None:
            raise InfeasibleError(f"the path is not controllable at grid point {i} "
                                  f"(s = {s[i]:.6g}): no admissible acceleration reaches the "
                                  "rest of the path within the bounds", sample=i)
        hi_x = lps[i].solve(-e_x, K[i + 1])
        K[i] = max(lo_x[1], 0.0), max(hi_x[1], lo_x[1])
    if K[0, 0] > tol:
        raise InfeasibleError("the path cannot start from rest within the bounds", sample=0)
    x = np.zeros(N1)
    u = np.zeros(N1 - 1)
    forces = np.zeros((N1, n))
    e_u = np.zeros(2 * n + 2)
    e_u[0] = -1.0
    for i in range(N1 - 1):  # forward: the greedy largest acceleration
        z = lps[i].solve(e_u, K[i + 1], x_fixed=x[i])
        if z is None:  # x[i] a hair outside K[i] by rounding: take it back in
            x[i] = min(max(x[i], K[i, 0]), K[i, 1])
            z = lps[i].solve(e_u, K[i + 1], x_fixed=x[i])
            if z is None:
                raise NotOptimalError(f"TOPP-RA: the forward pass left the controllable set "
                                      f"at grid point {i}")
        u[i] = z[0]
        forces[i] = z[2:n + 2]
        if i == N1 - 2:
            forces[i + 1] = z[n + 2:]
        x[i + 1] = min(max(x[i] + 2.0 * d[i] * u[i], K[i + 1, 0]), K[i + 1, 1])
    x[-1] = 0.0
    for i in range(N1):  # every chosen point is checked from its forces
        ui = u[min(i, N1 - 2)]
        need = a[i] * ui + b[i] * x[i] + c[i]
        scale = max(np.abs(need).max(), 1.0)
        if np.abs(J[i] @ forces[i] - need).max() > 1e-7 * scale or \
                np.any(forces[i] < lo - 1e-7 * scale) or np.any(forces[i] > hi + 1e-7 * scale):
            raise NotOptimalError(f"TOPP-RA: the forces at grid point {i} do not produce the "
                                  "wrench within the bounds")
    t = grid_times(s, x)
    log.info("fastest move: %d grid points, %.4g s", N1, t[-1])
    return FastestMove(s, x, u, t, forces, K)
