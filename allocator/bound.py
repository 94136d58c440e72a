r"""A lower bound on the whole-trajectory optima from any multipliers, in :math:`O(T)`.

Weak duality by summation by parts (the proof is in ``docs/methods.md``, "Trajectory dual
bound"). Given per-sample multipliers :math:`y_t` of :math:`J_t \tau_t = b_t` and signed
per-leg weights on the forces and on their changes, every force history that satisfies the
dynamics obeys

.. math::
    \sum_t y_t\cdot b_t = \sum_t (a_t + \rho_t)\cdot\tau_t
        + (\beta_t + \delta_t)\cdot\Delta\tau_t + r_t\cdot\tau_t ,

where :math:`r_t = J_t^\top y_t - \nu_t` is the part of the dual residual the weights do not
absorb (:math:`\nu_t = a_t + \rho_t + \beta_t - \beta_{t+1} + \delta_t - \delta_{t+1}`). Each
term is bounded by what it is charged at: :math:`a_t` at the peak force :math:`H_t`,
:math:`\beta_t` at the mutation :math:`U_t`, :math:`\rho_t` at the force bounds, :math:`\delta_t`
at the per-leg mutation bound; the residual :math:`r_t` at the force bound where the bound in its
direction is finite, else at :math:`H_t`. That turns the identity into a bound on ``V`` (penalty
form), on ``H`` (constrained form), and on :math:`\sum_t V_t` under a cap (stage 2). The inputs
need not be optimal or dual feasible: the arithmetic is exact on whatever is given.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .problem import AllocationProblem

__all__ = ["Multipliers", "BoundTerms", "trajectory_bound", "bound_terms",
           "charge_at_bounds"]


@dataclass(frozen=True)
class Multipliers:
    """Dual weights of a whole-trajectory LP, in force space (any values are valid).

    Attributes
    ----------
    force : (T, n) [1/N-free weights]
        Weights ``a_t`` on the forces, charged at the peak force ``H_t``.
    mutation : (T, n) or None
        Weights ``beta_t`` on ``Delta tau_t = tau_t - tau_(t-1)``, charged at the mutation
        ``U_t`` (penalty form) or at ``K`` (constrained form). Row 0 is ignored.
    limit : (T, n) or None
        Weights ``rho_t`` on the forces, charged at the force bounds ``lower``/``upper``.
    mutation_limit : (T, n) or None
        Weights ``delta_t`` on ``Delta tau_t``, charged at the per-leg mutation bound.
    dynamics : (T, 6) or None
        Multipliers ``y_t`` of ``J_t tau_t = b_t``; ``None`` takes the least-squares ``y_t``
        (the projection of ``nu_t`` onto ``range J_t^T``), which leaves the smallest residual.
    """

    force: np.ndarray
    mutation: np.ndarray | None = None
    limit: np.ndarray | None = None
    mutation_limit: np.ndarray | None = None
    dynamics: np.ndarray | None = None

    def scaled(self, factor: float) -> Multipliers:
        """The same weights times ``factor`` (the bound does not change for ``factor > 0``)."""
        def f(a):
            return None if a is None else a * factor
        return Multipliers(self.force * factor, f(self.mutation), f(self.limit),
                           f(self.mutation_limit), f(self.dynamics))


@dataclass(frozen=True)
class BoundTerms:
    r"""The pieces of the bound: :math:`\kappa - \Phi \le \sum_t \gamma_t V_t` (penalty form),
    or :math:`\le \sum_t \gamma_t H_t` (constrained form, with the mutation terms in ``phi``).

    Attributes
    ----------
    budget : float [N]
        :math:`\kappa - \Phi`: the dynamics term minus what the bounds absorb.
    gamma : (T,)
        Weight of each sample's ``V_t`` (or ``H_t``).
    """

    budget: float
    gamma: np.ndarray


def _zeros_like(a, shape):
    return np.zeros(shape) if a is None else np.asarray(a, dtype=float)


def bound_terms(problem: AllocationProblem, kind: str, mult: Multipliers, *, w: float = 0.0,
                max_mutation: float | None = None,
                price: float | np.ndarray | None = None) -> BoundTerms:
    r"""Budget and sample weights of the bound (see the module docstring), in :math:`O(T n m)`.

    Parameters
    ----------
    problem : AllocationProblem
    kind : {"penalty", "constrained"}
    mult : Multipliers
    w : float
        Penalty weight (``kind="penalty"``); with ``w = 0`` there is no mutation term and
        ``mult.mutation`` is charged at the per-leg bound if there is one, else at ``H``.
    max_mutation : float or None [N]
        ``K`` (``kind="constrained"``), combined with ``problem.max_mutation`` by the minimum.
    price : float or (T,) [N], optional
        What one unit of ``gamma_t`` is expected to cost the bound: ``V`` of a force history
        near the optimum (in stage 2 too: a large ``gamma_t`` is charged at the cap). A weight
        on a force with a finite bound is then charged at the bound only where that is
        cheaper than at ``price_t``; without it, always at the bound. Either choice is valid.
    """
    return _signed_terms(problem, kind, mult, w, max_mutation, price, (1.0,))[0]


def _signed_terms(problem, kind, mult, w, max_mutation, price, signs) -> tuple[BoundTerms, ...]:
    """:func:`bound_terms` of ``sign * mult`` for each of ``signs``: the projection and the
    dynamics term are linear in the multipliers, so they are computed once."""
    T, n = problem.n_samples, problem.n_forces
    a = np.array(mult.force, dtype=float)
    beta = _zeros_like(mult.mutation, (T, n)).copy()
    rho = _zeros_like(mult.limit, (T, n)).copy()
    delta = _zeros_like(mult.mutation_limit, (T, n)).copy()
    beta[0] = 0.0
    delta[0] = 0.0
    lim_mut = None  # per-leg bound on |Delta tau| that delta (and beta, constrained) is charged at
    if problem.max_mutation is not None:
        lim_mut = np.asarray(problem.max_mutation, dtype=float)
    if kind == "constrained":
        K = np.inf if max_mutation is None else float(max_mutation)
        lim_mut = np.full((T, n), K) if lim_mut is None else np.minimum(lim_mut, K)
        delta += beta  # in the constrained form every change is charged at its bound
        beta[:] = 0.0
    elif kind == "penalty":
        if w <= 0:
            delta += beta
            beta[:] = 0.0
    else:
        raise ValueError(f"kind must be 'penalty' or 'constrained', got {kind!r}")
    nu = a + rho + beta + delta
    nu[:-1] -= beta[1:] + delta[1:]
    # a change weight with no finite bound to be charged at is charged at
    # |d . (tau_t - tau_(t-1))| <= |d| . (|tau_t| + |tau_(t-1)|) <= ||d||_1 (H_t + H_(t-1))
    free = delta != 0
    if lim_mut is not None:
        free &= ~np.isfinite(lim_mut)
    extra_H = np.zeros(T)
    if free.any():
        moved = np.abs(np.where(free, delta, 0.0)).sum(axis=1)
        delta = np.where(free, 0.0, delta)
        extra_H += moved
        extra_H[:-1] += moved[1:]
    C1 = problem.null_basis
    C2 = problem.least_norm
    if mult.dynamics is None:
        # least-squares y_t: J_t^T y_t = nu_t - C1 C1^T nu_t, and y_t . b_t = (J_t^T y_t) . C2_t
        r = -np.einsum("tnm,tm->tn", C1, np.einsum("tnm,tn->tm", C1, nu))
        kappa = float(np.sum((nu + r) * C2))
    else:
        y = np.asarray(mult.dynamics, dtype=float)
        r = np.einsum("tin,ti->tn", problem.J, y) - nu
        kappa = float(np.sum(y * problem.b))
    # the residual r_t . tau_t: at a finite force bound in its direction, else at H_t
    rho = rho + r
    up = np.full((T, n), np.inf) if problem.upper is None else problem.upper
    lo = np.full((T, n), -np.inf) if problem.lower is None else problem.lower
    cost = (None if price is None
            else np.broadcast_to(np.asarray(price, dtype=float), (T,))[:, None])
    b1 = np.abs(beta).sum(axis=1)
    phi_mut = 0.0
    if lim_mut is not None:  # |delta| is the same for both signs
        with np.errstate(invalid="ignore"):
            phi_mut = float(np.sum(np.where(delta != 0, np.abs(delta) * lim_mut, 0.0)))

    def charge(sign: float) -> BoundTerms:
        """The terms of the multipliers times ``sign`` (everything above is linear in them)."""
        rho_s = sign * rho
        charged, at_bound = charge_at_bounds(rho_s, up, lo, cost)
        phi = float(np.sum(at_bound))
        a1 = np.abs(sign * a + np.where(charged, 0.0, rho_s)).sum(axis=1) + extra_H
        gamma = np.maximum(a1, b1 / w) if kind == "penalty" and w > 0 else a1
        return BoundTerms(sign * kappa - phi - phi_mut, gamma)

    return tuple(charge(sg) for sg in signs)


def charge_at_bounds(x: np.ndarray, upper: np.ndarray, lower: np.ndarray,
                     price: float | np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    r"""Which force weights ``x`` (..., n) are charged at the force bound in their direction,
    and at what: :math:`x_k\,up_k` where :math:`x_k > 0` and :math:`x_k\,lo_k` where
    :math:`x_k < 0`, if that bound is finite and, given a ``price`` [N] (broadcast against
    ``x``), no dearer than :math:`|x_k|` ``price``. The caller charges the others at the peak
    force. Either charge is valid, so the choice only affects tightness.

    Returns
    -------
    charged : bool, shape of ``x``
    charge : shape of ``x`` [N]
        :math:`x_k` times the bound where charged, else 0.
    """
    at = np.where(x > 0, upper, np.where(x < 0, lower, 0.0))
    charged = np.isfinite(at)
    if price is not None:
        with np.errstate(invalid="ignore"):
            charged &= x * at <= np.abs(x) * price
    return charged, np.where(charged, x * np.where(charged, at, 0.0), 0.0)


def trajectory_bound(problem: AllocationProblem, kind: str, mult: Multipliers, *,
                     w: float = 0.0, max_mutation: float | None = None,
                     cap: float | None = None, price: float | np.ndarray | None = None) -> float:
    r"""Valid lower bound [N] from any multipliers (``-inf`` if they say nothing).

    * ``cap=None`` (stage 1): on ``V = max_t (H_t + w U_t)`` (penalty form), or on ``H`` under
      ``U_t <= K`` (constrained form): :math:`(\kappa - \Phi) / \sum_t \gamma_t`.
    * ``cap`` given (stage 2): on :math:`\sum_t V_t` (or :math:`\sum_t H_t`) over the forces with
      every ``V_t <= cap``: the least :math:`\sum_t V_t` with :math:`0 \le V_t \le` cap and
      :math:`\sum_t \gamma_t V_t \ge \kappa - \Phi` (a fractional knapsack, solved greedily).

    The bound holds for any multipliers, whatever their sign or accuracy; the sign of the whole
    set is chosen for the larger bound. ``price`` [N]: see :func:`bound_terms`.
    Costs :math:`O(T n m)`.
    """
    terms = _signed_terms(problem, kind, mult, w, max_mutation, price, (1.0, -1.0))
    return max(_from_terms(t, cap) for t in terms)


def _from_terms(terms: BoundTerms, cap: float | None) -> float:
    budget, gamma = terms.budget, terms.gamma
    if cap is None:
        total = float(gamma.sum())
        if total > 0:
            return budget / total
        return np.inf if budget > 0 else -np.inf
    if budget <= 0:
        return 0.0
    order = np.argsort(-gamma, kind="stable")
    g = gamma[order]
    filled = np.cumsum(g * cap)
    k = int(np.searchsorted(filled, budget))
    if k >= g.size or g[k] <= 0:
        return np.inf  # no forces under the cap: the cap is infeasible
    prev = filled[k - 1] if k > 0 else 0.0
    return k * cap + (budget - prev) / g[k]
