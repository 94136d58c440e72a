r"""Capacity margin: how much wrench the legs can still add at each sample.

At a sample the legs can produce the wrenches :math:`Z_t = \{J_t \tau : lo \le \tau \le hi\}`,
a zonotope in :math:`R^6` with one generator per leg. The **capacity margin** is the largest
``s`` such that every wrench perturbation ``D u`` with :math:`\|u\|_\infty \le s` can be added to
the required wrench ``b_t`` within the bounds, ``D = diag(1, 1, 1, L, L, L)``: a perturbation
of ``s`` newtons on each force axis and ``s L`` newton-metres on each moment axis, with the
characteristic length ``L`` weighing moments against forces. By convexity the box is inside
:math:`Z_t` when its 64 vertices are, so

.. math:: m_t = \min_{v \in \{-1, 1\}^6} \max\{ s \ge 0 : b_t + s D v \in Z_t \},

64 LPs of six equality rows per sample, solved by the compiled simplex of
:mod:`allocator.backends.capacity_lp`, each warm-started from the same direction's basis at
the previous sample. Each LP's multipliers certify an upper bound (weak duality), so the
margin lies in ``[margin, bound]`` with ``bound - margin`` the certified gap. A sample whose
``b_t`` lies outside :math:`Z_t` (no allocation within the bounds) has a negative margin: minus
the smallest ``s`` with ``b_t + s D u`` in :math:`Z_t` for some ``||u||_inf <= 1``, one LP by
HiGHS. The margin is zero exactly on the boundary of feasibility.
"""

from __future__ import annotations

import itertools
import logging
from dataclasses import dataclass

import numpy as np

from .backends import capacity_lp as _lp
from .backends.active_set import AVAILABLE
from .errors import InvalidProblemError, NotOptimalError

__all__ = ["Capacity", "capacity_margin", "DIRECTIONS"]

log = logging.getLogger(__name__)

DIRECTIONS = np.array(list(itertools.product((-1.0, 1.0), repeat=6)))
"""The 64 vertex directions ``v`` of the unit box, ``(64, 6)``."""


@dataclass(frozen=True)
class Capacity:
    """The capacity margin along a trajectory.

    Attributes
    ----------
    margin : (T,) [N]
        Certified from below: every box of half-width ``margin`` fits (negative: the sample is
        infeasible and ``-margin`` is how far its wrench lies outside).
    bound : (T,) [N]
        Certified from above (equal to ``margin`` on an infeasible sample).
    direction : (T, 6)
        The vertex ``v`` that limits the margin.
    binding : (T, n) bool
        Legs at a bound whose bound limits the margin (nonzero multiplier) in that direction.
    sensitivity : (T, n) [1]
        ``d margin / d bound`` of each binding leg (how much the margin gains per newton of
        rating), zero for the others.
    feasible : (T,) bool
    moment_length : float [m]
    fallbacks : int
        Direction LPs the compiled simplex could not certify, solved by HiGHS.
    pivots : int
        Simplex pivots in all.
    """

    margin: np.ndarray
    bound: np.ndarray
    direction: np.ndarray
    binding: np.ndarray
    sensitivity: np.ndarray
    feasible: np.ndarray
    moment_length: float
    fallbacks: int
    pivots: int

    @property
    def gap(self) -> np.ndarray:
        """``bound - margin`` (T,) [N]."""
        return self.bound - self.margin

    @property
    def worst(self) -> int:
        """The sample of the smallest margin."""
        return int(np.argmin(self.margin))


def _bounds(value, T, n, name):
    a = np.asarray(value, dtype=float)
    if a.ndim <= 1:
        a = np.broadcast_to(a, (n,))
        a = np.broadcast_to(a, (T, n))
    if a.shape != (T, n):
        raise InvalidProblemError(name, f"expected a value, ({n},) or ({T}, {n}); got {a.shape}")
    if not np.isfinite(a).all():
        raise InvalidProblemError(name, "the capacity needs finite force bounds")
    return a


def _highs_direction(J, b, lo, hi, d):
    """``(s, y)`` of one direction LP by HiGHS (``None`` when infeasible)."""
    from scipy.optimize import linprog

    n = J.shape[1]
    A = np.hstack([J, -d[:, None]])
    c = np.zeros(n + 1)
    c[n] = -1.0
    res = linprog(c, A_eq=A, b_eq=b, bounds=[*zip(lo, hi, strict=True), (0, None)],
                  method="highs")
    if res.status == 2:
        return None
    if res.status != 0:
        raise NotOptimalError(f"HiGHS: capacity LP status {res.status}: {res.message}")
    return res.x, -res.eqlin.marginals


def _deficit(J, b, lo, hi, D):
    """``min t`` with ``J tau - D u = b``, ``|u| <= t``, ``tau`` in the bounds (HiGHS)."""
    from scipy.optimize import linprog

    n = J.shape[1]
    # variables tau (n), u (6), t
    A_eq = np.hstack([J, -np.diag(D), np.zeros((6, 1))])
    A_ub = np.zeros((12, n + 7))
    A_ub[:6, n:n + 6], A_ub[:6, -1] = np.eye(6), -1.0
    A_ub[6:, n:n + 6], A_ub[6:, -1] = -np.eye(6), -1.0
    c = np.zeros(n + 7)
    c[-1] = 1.0
    res = linprog(c, A_ub=A_ub, b_ub=np.zeros(12), A_eq=A_eq, b_eq=b,
                  bounds=[*zip(lo, hi, strict=True), *[(None, None)] * 6, (0, None)],
                  method="highs")
    if res.status != 0:
        raise NotOptimalError(f"HiGHS: capacity deficit LP status {res.status}: {res.message}")
    return float(res.x[-1])


def capacity_margin(J, b, lower, upper, *, moment_length: float = 0.5, passive=None,
                    tol: float = 1e-9, max_pivots: int = 500) -> Capacity:
    """The capacity margin of every sample (see the module docstring).

    Parameters
    ----------
    J : (T, 6, n) [1, m]
    b : (T, 6) [N, N·m]
        The wrench the legs must produce.
    lower, upper : float, (n,) or (T, n) [N]
        Finite force bounds.
    moment_length : float [m]
        ``L``: a moment of ``L`` newton-metres weighs as much as a force of one newton.
    passive : sequence of int, optional
        Failed legs (force zero).
    tol : float
        Largest accepted certified gap and residual, relative to the sample's force scale.
    max_pivots : int
        Pivot limit of one direction LP (then HiGHS solves it).
    """
    J = np.ascontiguousarray(J, dtype=float)
    b = np.ascontiguousarray(b, dtype=float)
    if J.ndim != 3 or J.shape[1] != 6 or b.shape != (J.shape[0], 6):
        raise InvalidProblemError("J", f"expected J (T, 6, n) and b (T, 6), got {J.shape} and "
                                  f"{b.shape}")
    if not (np.isfinite(J).all() and np.isfinite(b).all()):
        raise InvalidProblemError("J", "NaN or inf in J or b")
    if not (np.isfinite(moment_length) and moment_length > 0):
        raise InvalidProblemError("moment_length", f"must be > 0, got {moment_length}")
    T, _, n = J.shape
    lo = _bounds(lower, T, n, "lower").copy()
    hi = _bounds(upper, T, n, "upper").copy()
    if passive is not None:
        legs = np.asarray(list(passive), dtype=int)
        if legs.size and (legs.min() < 0 or legs.max() >= n):
            raise InvalidProblemError("passive", f"legs are 0 to {n - 1}, got {legs.tolist()}")
        lo[:, legs] = 0.0
        hi[:, legs] = 0.0
    if np.any(lo > hi):
        t, k = np.argwhere(lo > hi)[0]
        raise InvalidProblemError("lower", f"leg {k}: lower bound above upper at sample {t + 1}")
    if not AVAILABLE:
        raise InvalidProblemError("capacity", "the capacity margin needs numba")
    D = np.array([1.0, 1.0, 1.0, moment_length, moment_length, moment_length])
    dirs = DIRECTIONS * D
    V = len(dirs)
    F = np.maximum(np.maximum(np.abs(lo).max(axis=1), np.abs(hi).max(axis=1)), 1.0)  # (T,)
    bs, ls, hs = b / F[:, None], lo / F[:, None], hi / F[:, None]  # each sample in its unit
    S, U = np.zeros((T, V)), np.zeros((T, V))
    Y = np.zeros((T, V, 6))
    flag = np.zeros((T, V), dtype=np.int64)
    pivots = _lp.solve_trajectory(J, bs, ls, hs, dirs, tol, max_pivots, S, U, Y, flag)
    fallbacks = 0
    for t, v in np.argwhere(flag == 2):  # not certified by the compiled simplex: HiGHS
        fallbacks += 1
        got = _highs_direction(J[t], bs[t], ls[t], hs[t], dirs[v])
        if got is None:
            flag[t, v] = 1
            continue
        xs, yv = got
        S[t, v] = xs[-1]
        u = _lp.dual_bound(J[t], bs[t], ls[t], hs[t], dirs[v], yv)
        U[t, v] = max(u, S[t, v]) if np.isfinite(u) else S[t, v]
        Y[t, v] = yv
        flag[t, v] = 0
    feasible = ~(flag == 1).any(axis=1)
    best = np.argmin(np.where(flag == 0, S, np.inf), axis=1)
    rows = np.arange(T)
    margin = S[rows, best] * F
    bound = np.where(flag == 0, U, np.inf).min(axis=1) * F
    bound = np.maximum(bound, margin)
    for t in np.flatnonzero(~feasible):
        margin[t] = bound[t] = -_deficit(J[t], bs[t], ls[t], hs[t], D) * F[t]
    direction = DIRECTIONS[best]
    g = np.einsum("tin,ti->tn", J, Y[rows, best])  # minus the legs' reduced costs
    binding = (np.abs(g) > 1e-9) & (hs > ls) & feasible[:, None]
    sens = np.where(binding, np.abs(g), 0.0)
    direction[~feasible] = 0.0
    log.info("capacity: %d samples, %d pivots, %d fallbacks", T, pivots, fallbacks)
    return Capacity(margin, bound, direction, binding, sens, feasible, float(moment_length),
                    fallbacks, int(pivots))
