r"""Long trajectories to a target gap: a coarse solve, interpolated, projected, certified.

The penalty form over ``T`` samples is solved on every ``k``-th sample (stride ``k``) with the
penalty ``w / k`` and the per-leg mutation bound ``k D`` (a coarse change is the sum of ``k``
fine ones). Its forces, linearly interpolated onto every sample and projected onto
:math:`J_t \tau_t = b_t` (least-norm correction), are fine forces: their ``V`` is an upper
bound on the fine optimum :math:`V^*`.

The lower bound comes from the coarse multipliers, through a *shifted* coarse problem that is a
relaxation of the fine one. For the fine optimum :math:`\tau^*` and a coarse sample ``t_j``
closing the interval :math:`I_j = (t_{j-1}, t_j]`, with ``s`` the sample of :math:`I_j` of
largest mutation,

.. math::
    H^*_{t_j} + \tfrac{w}{k} \|\tau^*_{t_j} - \tau^*_{t_{j-1}}\|_\infty
    \le H^*_{t_j} + w U^*_s \le V^*_s + \sum_{r \in (s, t_j]} U^*_r \le V^* + c_j ,
    \qquad c_j = \sum_{r \in I_j \setminus \{t_{j-1} + 1\}} \bar U_r ,

because a peak force changes by at most the mutation per sample, and
:math:`U^*_r \le \bar U_r = (V_{ub} - H^{min}_r) / w` (:math:`H^{min}_r` a certified lower
bound on the peak force of sample ``r`` alone). So the coarse problem with rows
:math:`V_{c,j} - c_j \le S` has an optimum at most :math:`V^*`, and weak duality on the
coarse multipliers bounds it: :math:`V^* \ge (\kappa - \Phi - \sum_j \gamma_j c_j) /
\sum_j \gamma_j` (:mod:`allocator.bound`). ``H^min`` is computed only where the coarse
multipliers weigh (elsewhere ``H^min = 0``, which is valid), by weak duality: the exact
min-max LPs of the coarse samples give dynamics multipliers, and those of the two coarse
samples around an interval bound the peak force of every fine sample in it
(:func:`peak_lower_bounds`), vectorised.

:func:`solve_to_gap` reduces the stride until the certified gap meets the target, each time in
proportion to the gap still missing; stride 1 is the exact stage 1, stopped at that gap. The
cost of one stride is the coarse solve on ``T / k`` samples plus :math:`O(T)`
(``docs/methods.md``).
"""

from __future__ import annotations

import logging
import math
import time

import numpy as np

from .bound import bound_terms, charge_at_bounds
from .errors import InfeasibleError, NotOptimalError
from .metrics import peak_force, penalty_values
from .problem import AllocationProblem, least_norm_solution
from .result import Allocation, Certificate, Status
from .settings import Settings
from .stage import TrajectoryObjective, solve_stage
from .step import StepAllocator

__all__ = ["coarse_problem", "interpolate_forces", "peak_lower_bounds", "solve_coarse",
           "solve_to_gap"]

_log = logging.getLogger(__name__)


def _samples(T: int, stride: int) -> np.ndarray:
    idx = np.arange(0, T, stride)
    return idx if idx[-1] == T - 1 else np.append(idx, T - 1)


def coarse_problem(problem: AllocationProblem, stride: int) -> tuple[AllocationProblem,
                                                                      np.ndarray]:
    """The coarse problem on every ``stride``-th sample (and the last): ``(problem, samples)``.

    Force bounds are those of the kept samples; a per-leg mutation bound ``D`` becomes
    ``stride D`` (the largest sum of ``stride`` fine changes).
    """
    idx = _samples(problem.n_samples, stride)

    def sub(a):
        return None if a is None else a[idx]

    mm = problem.max_mutation
    return AllocationProblem(problem.J[idx], problem.b[idx], lower=sub(problem.lower),
                             upper=sub(problem.upper),
                             max_mutation=None if mm is None else stride * mm[idx]), idx


def interpolate_forces(problem: AllocationProblem, samples: np.ndarray,
                       coarse: np.ndarray) -> np.ndarray:
    r"""Forces (T, n) [N] on every sample: ``coarse`` (len(samples), n) linearly interpolated,
    then projected onto :math:`J_t \tau_t = b_t` by the least-norm correction
    :math:`\tau_t \leftarrow \tau_t - J_t^+ (J_t \tau_t - b_t)`."""
    T, n = problem.n_samples, problem.n_forces
    t = np.arange(T, dtype=float)
    F = np.empty((T, n))
    for k in range(n):
        F[:, k] = np.interp(t, samples, coarse[:, k])
    # the least-norm force of the residual, J_t^+ r_t
    F -= least_norm_solution(problem.J, np.einsum("tin,tn->ti", problem.J, F) - problem.b)
    return F


def solve_coarse(problem: AllocationProblem, w: float, stride: int,
                 settings: Settings | None = None) -> Allocation:
    """Fine forces from the coarse problem at ``stride``, with their certified gap.

    Returns an :class:`Allocation` with ``status`` ``OPTIMAL`` when the gap is within
    ``settings.gap_tol``, else ``INACCURATE``; the certificate's bound is valid for the fine
    problem (the shifted relaxation of the module docstring).
    """
    settings = Settings() if settings is None else settings
    t0 = time.perf_counter()
    if stride <= 1:
        return _exact_stage1(problem, w, settings, t0)
    coarse, idx = coarse_problem(problem, stride)
    build = time.perf_counter() - t0
    # the coarse gap is a small part of the target
    inner = Settings(**{**settings.__dict__, "gap_tol": settings.gap_tol / 10})
    res = solve_stage(coarse, TrajectoryObjective("penalty", w / stride), 1, "ipm", inner)
    if res.forces is None:
        raise _infeasible(problem)
    F = interpolate_forces(problem, idx, res.forces)
    V_ub = float(penalty_values(F, w).max())
    bound = _fine_bound(problem, coarse, idx, res, w, stride, V_ub, peak_force(F), settings)
    return _certified(problem, F, w, bound, settings, f"shifted coarse problem, stride {stride}",
                      res.iterations, build, time.perf_counter() - t0 - build)


def _fine_bound(problem, coarse, idx, res, w, stride, V_ub, H_ub, settings) -> float:
    """The lower bound on the fine ``V*`` from the coarse multipliers (module docstring)."""
    from .formulations.staged import staged_multipliers

    slp, sol = res._staged
    if sol.lam is None:
        return -np.inf
    mult = staged_multipliers(coarse, slp, sol.lam)
    terms = bound_terms(coarse, "penalty", mult, w=w / stride, price=V_ub)
    gamma = terms.gamma
    if not gamma.sum() > 0:
        return -np.inf
    T = problem.n_samples
    # fine samples of the intervals whose coarse sample the multipliers weigh
    owner = np.repeat(np.arange(idx.size), np.diff(np.r_[-1, idx]))  # coarse j of each sample
    # elsewhere H_min = 0 (valid): those coarse samples weigh too little to matter
    weigh = gamma[owner] > 1e-9 * gamma.sum()
    H_min = np.zeros(T)
    if weigh.any():
        # each sample's min-max peak, bounded from below by weak duality with the optimal
        # dynamics multipliers of the coarse samples that close and open its interval (exact
        # per-sample LPs on the coarse grid only; the bound holds for any multipliers)
        js = np.unique(owner[weigh])
        ends = np.unique(np.r_[js, np.maximum(js - 1, 0)])
        alloc = StepAllocator(problem.n_forces, 0.0, force_scale=problem.force_scale,
                              tol=settings.gap_tol)
        Y = np.zeros((idx.size, 6))
        for j in ends:
            Y[j] = alloc.step(problem.J[idx[j]], problem.b[idx[j]]).dynamics_dual
        rows = np.flatnonzero(weigh)
        j = owner[rows]
        price = H_ub[rows]  # the fine forces' peaks: where a force bound is worth charging
        H_min[rows] = peak_lower_bounds(problem, rows, np.stack([Y[j], Y[np.maximum(j - 1, 0)]]),
                                        price)
    U_bar = np.maximum(V_ub - H_min, 0.0) / w
    if problem.max_mutation is not None:
        U_bar = np.minimum(U_bar, problem.max_mutation.max(axis=1))
    csum = np.r_[0.0, np.cumsum(U_bar)]
    c = np.zeros(idx.size)
    # c_j: U_bar summed over (t_(j-1) + 1, t_j], i.e. samples t_(j-1) + 2 ... t_j
    c[1:] = csum[idx[1:] + 1] - csum[np.minimum(idx[:-1] + 2, idx[1:] + 1)]
    # the same multipliers with the opposite sign give a bound too; keep the larger
    neg = bound_terms(coarse, "penalty", mult.scaled(-1.0), w=w / stride, price=V_ub)
    out = [(t.budget - float(np.dot(t.gamma, c))) / t.gamma.sum()
           for t in (terms, neg) if t.gamma.sum() > 0]
    return max(out)


def peak_lower_bounds(problem: AllocationProblem, rows: np.ndarray, y: np.ndarray,
                      price: float | np.ndarray) -> np.ndarray:
    r"""Valid lower bounds [N] on the least peak force of each sample ``rows`` alone, from any
    dynamics multipliers ``y``: (len(rows), 6), or (k, len(rows), 6) for ``k`` sets whose
    best bound is kept (weak duality; 0 where they say nothing).

    For forces with :math:`J_t \tau_t = b_t`, :math:`y \cdot b_t = g \cdot \tau_t` with
    :math:`g = J_t^\top y`; each :math:`g_k \tau_k` is at most :math:`|g_k| H_t`, or
    :math:`g_k` times the force bound in its direction where that is finite and cheaper at
    ``price`` [N] (a peak force near the sample's; scalar or per row;
    :func:`allocator.bound.charge_at_bounds`; at the sample's own peak force and optimal
    multipliers the bound is tight). So :math:`H_t \ge (y \cdot b_t - \Phi_t) / \|g_{rest}\|_1`.
    Both signs of ``y`` are tried. Costs :math:`O(k\,|rows|\, n)`.
    """
    J, b = problem.J[rows], problem.b[rows]
    shape = (rows.size, problem.n_forces)
    up = np.full(shape, np.inf) if problem.upper is None else problem.upper[rows]
    lo = np.full(shape, -np.inf) if problem.lower is None else problem.lower[rows]
    price = np.broadcast_to(np.asarray(price, dtype=float), (rows.size,))[:, None]
    y = np.asarray(y, dtype=float)
    best = np.zeros(rows.size)
    for ys in (y[None] if y.ndim == 2 else y):
        g0 = np.einsum("tin,ti->tn", J, ys)
        k0 = np.einsum("ti,ti->t", ys, b)
        for sign in (1.0, -1.0):
            g = sign * g0
            charged, at_bound = charge_at_bounds(g, up, lo, price)
            den = np.where(charged, 0.0, np.abs(g)).sum(axis=1)
            with np.errstate(divide="ignore", invalid="ignore"):
                val = np.where(den > 0, (sign * k0 - at_bound.sum(axis=1)) / den, 0.0)
            best = np.maximum(best, val)
    return best


def _infeasible(problem: AllocationProblem) -> InfeasibleError:
    problem.check_bounds()  # raises with the first infeasible sample if the bounds alone fail
    return InfeasibleError("infeasible: the force bounds hold at every sample alone but not "
                           "together with the mutation bound")


def _exact_stage1(problem, w, settings, t0) -> Allocation:
    res = solve_stage(problem, TrajectoryObjective("penalty", w), 1, "ipm", settings)
    if res.forces is None:
        raise _infeasible(problem)
    return _certified(problem, res.forces, w, res.lower_bound(), settings,
                      "ipm dual (stage 1)", res.iterations, res.build_time,
                      time.perf_counter() - t0 - res.build_time)


def _certified(problem, F, w, bound, settings, source, iterations, build, solve) -> Allocation:
    fs = problem.force_scale
    excess = max(problem.bound_violation(F), problem.mutation_violation(F))
    V = float(penalty_values(F, w).max())
    if bound is None or not np.isfinite(bound):
        bound = -np.inf
    gap = (V - bound) / max(abs(V), 1.0)
    status = Status.OPTIMAL if gap <= settings.gap_tol else Status.INACCURATE
    if not excess <= settings.gap_tol * fs:
        status = Status.INACCURATE
        gap = np.inf  # not feasible: no certificate
    _log.info("%s: V=%.6f bound=%.6f gap=%.2e (%d IPM iterations)", source, V, bound, gap,
              iterations)
    cert = Certificate(V, float(bound), float(max(gap, 0.0)), source)
    return Allocation(F, "penalty", "ipm", status, w, "trajectory", V, cert, solve, build,
                      info={"iterations": iterations, "limit_excess": excess})


def solve_to_gap(problem: AllocationProblem, w: float, gap: float,
                 settings: Settings | None = None) -> Allocation:
    """Forces with a certified gap at most ``gap``: coarse problems, their stride reduced until
    the gap holds (stride 1: the exact stage 1 stopped at ``gap``).

    The first stride is ``ceil(T / settings.coarse_samples)``; each next one is scaled by
    ``0.85 gap / reached`` (at least one less), from the gap the last one certified.

    Raises
    ------
    NotOptimalError
        No stride, down to the exact stage, certifies ``gap``.
    """
    settings = Settings() if settings is None else settings
    target = Settings(**{**settings.__dict__, "gap_tol": gap})
    stride = max(1, math.ceil(problem.n_samples / settings.coarse_samples))
    t0 = time.perf_counter()
    while True:
        a = solve_coarse(problem, w, stride, target)
        _log.info("stride %d: certified gap %.2e (target %.1e)", stride, a.gap, gap)
        if a.status == Status.OPTIMAL:
            elapsed = time.perf_counter() - t0
            info = {**a.info, "stride": stride}
            return Allocation(a.forces, a.method, a.solver, a.status, a.w, a.horizon,
                              a.objective, a.certificate, elapsed - a.build_time,
                              a.build_time, info=info)
        if stride == 1:
            raise NotOptimalError("ipm", f"certified gap {a.gap:.2e} exceeds the target "
                                  f"{gap:g} at stride 1")
        stride = _next_stride(stride, a.gap, gap)


def _next_stride(stride: int, reached: float, target: float) -> int:
    """The stride to try after ``stride`` certified only ``reached`` (> ``target``).

    The certified gap shrinks at least in proportion to the stride (its shift sums the
    mutation bound over an interval; often faster still, ``docs/methods.md``), so
    ``stride target / reached`` with a margin of 0.85 should meet the target in one more
    solve; halving where the gap says nothing (no certificate).
    """
    if not np.isfinite(reached) or reached <= 0:
        return max(1, stride // 2)
    guess = math.floor(stride * _STRIDE_MARGIN * target / reached)
    return max(1, min(stride - 1, guess))


_STRIDE_MARGIN = 0.85  # the gap is not linear in the stride: aim 15 % below the estimate
