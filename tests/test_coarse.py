"""Target-gap trajectories (allocator.coarse): the coarse problem is a relaxation, its bound is
below the exact optimum, the fine forces are feasible, and the reported gap holds."""

from __future__ import annotations

import numpy as np
import pytest

from allocator import AllocationProblem, InvalidProblemError, Settings, Status, allocate
from allocator.coarse import coarse_problem, interpolate_forces, solve_coarse
from allocator.metrics import mutation, peak_force, penalty_values
from allocator.stage import TrajectoryObjective, solve_stage
from allocator.synthetic import synthetic_problem

W = 500.0


@pytest.fixture(scope="module")
def fine(paper_dynamics):
    """2 x 2 on the paper trajectory resampled to 1,500 samples, and its exact stage 1."""
    dyn = paper_dynamics("2x2", 1500)
    prob = AllocationProblem(dyn.J, dyn.b)
    exact = solve_stage(prob, TrajectoryObjective("penalty", W), 1, "ipm",
                        Settings(gap_tol=1e-9))
    return prob, exact


def test_the_shifted_coarse_problem_is_a_relaxation_of_the_fine_one(fine):
    """For the fine optimum, every coarse sample's V_c,j exceeds the fine V by at most its
    shift c_j (peak forces change by at most the mutation per sample), and the unshifted
    coarse V may exceed it: the shift is needed."""
    from allocator.step import StepAllocator

    prob, exact = fine
    F = exact.forces
    V_t = penalty_values(F, W)
    V = V_t.max()
    alloc = StepAllocator(prob.n_forces, 0.0, force_scale=prob.force_scale)
    H_min = np.array([alloc.step(prob.J[t], prob.b[t]).bound for t in range(prob.n_samples)])
    assert np.all(H_min <= peak_force(F) * (1 + 1e-9))
    U_bar = np.maximum(V - H_min, 0) / W
    assert np.all(mutation(F) <= U_bar * (1 + 1e-9) + 1e-12)
    exceeded = False
    for k in (2, 3, 7, 20):
        _, idx = coarse_problem(prob, k)
        Vc = penalty_values(F[idx], W / k)
        c = np.zeros(idx.size)
        for j in range(1, idx.size):
            c[j] = U_bar[idx[j - 1] + 2: idx[j] + 1].sum()
        assert np.all(Vc - c <= V * (1 + 1e-12))
        exceeded |= bool(Vc.max() > V * (1 + 1e-9))
    assert exceeded


@pytest.mark.parametrize("stride", [2, 5, 12])
def test_coarse_bound_is_below_the_exact_optimum_and_the_forces_above_it(fine, stride):
    prob, exact = fine
    V_star = float(penalty_values(exact.forces, W).max())
    lb_star = exact.lower_bound()
    a = solve_coarse(prob, W, stride, Settings(gap_tol=1e-3))
    assert a.certificate.bound <= V_star * (1 + 1e-12)
    assert a.V >= lb_star * (1 - 1e-12)
    assert a.gap == pytest.approx((a.V - a.certificate.bound) / a.V, rel=1e-12)
    # the forces satisfy the dynamics at every sample, not only the coarse ones
    r = np.abs(np.einsum("tin,tn->ti", prob.J, a.forces) - prob.b).max()
    assert r <= 1e-9 * np.abs(prob.b).max()
    assert a.forces.shape == (prob.n_samples, prob.n_forces)


def test_interpolation_keeps_the_coarse_samples_and_projects_the_rest(fine):
    prob, exact = fine
    _, idx = coarse_problem(prob, 4)
    F = interpolate_forces(prob, idx, exact.forces[idx])
    assert np.allclose(F[idx], exact.forces[idx], rtol=0, atol=1e-9)
    assert np.abs(np.einsum("tin,tn->ti", prob.J, F) - prob.b).max() <= 1e-9 * 1e4


def test_allocate_to_a_gap_meets_it_against_the_exact_optimum(fine):
    prob, exact = fine
    V_star = float(penalty_values(exact.forces, W).max())
    for gap in (1e-2, 1e-3):
        a = allocate(prob, "penalty", w=W, horizon="trajectory", gap=gap)
        assert a.status == Status.OPTIMAL and a.gap <= gap
        assert V_star * (1 - 1e-12) <= a.V <= V_star * (1 + gap)
        assert a.info["stride"] >= 1


def test_a_limited_problem_stays_within_its_limits_or_is_not_certified():
    """With force bounds and a per-leg mutation bound, the returned forces satisfy them."""
    prob = synthetic_problem(T=120, n=12, seed=5, limits=True)
    a = allocate(prob, "penalty", w=20.0, horizon="trajectory", gap=1e-2)
    assert a.gap <= 1e-2
    tol = 1e-7 * prob.force_scale
    assert prob.bound_violation(a.forces) <= tol and prob.mutation_violation(a.forces) <= tol


def test_gap_applies_to_the_penalty_trajectory_only(fine):
    prob, _ = fine
    for kw in (dict(method="minmax"), dict(method="penalty", w=W),
               dict(method="penalty", w=W, horizon="trajectory", solver="highs"),
               dict(method="constrained", max_mutation=1.0)):
        with pytest.raises(InvalidProblemError) as err:
            allocate(prob, gap=1e-3, **kw)
        assert err.value.argument == "gap"
    with pytest.raises(InvalidProblemError):
        allocate(prob, "penalty", w=W, horizon="trajectory", gap=1e-9)


def _exact_peak(prob, t):
    """The least peak force of sample ``t`` alone (with its bounds), by HiGHS."""
    from scipy.optimize import linprog

    n = prob.n_forces
    c = np.r_[np.zeros(n), 1.0]
    A_ub = np.block([[np.eye(n), -np.ones((n, 1))], [-np.eye(n), -np.ones((n, 1))]])
    lo = None if prob.lower is None else prob.lower[t]
    up = None if prob.upper is None else prob.upper[t]
    bounds = [(None if lo is None or not np.isfinite(lo[k]) else lo[k],
               None if up is None or not np.isfinite(up[k]) else up[k]) for k in range(n)]
    res = linprog(c, A_ub=A_ub, b_ub=np.zeros(2 * n),
                  A_eq=np.c_[prob.J[t], np.zeros(6)], b_eq=prob.b[t],
                  bounds=bounds + [(0, None)], method="highs")
    assert res.status == 0
    return res.fun


@pytest.mark.parametrize("limits", [False, True])
def test_peak_bounds_hold_for_any_multipliers_and_are_tight_at_the_samples_own(limits):
    """Weak duality per sample: random dynamics multipliers never bound the peak force above
    the exact optimum (HiGHS), and the sample's own optimal multipliers are tight."""
    from allocator.coarse import peak_lower_bounds
    from allocator.step import StepAllocator

    prob = synthetic_problem(T=40, n=12, seed=3, limits=limits)
    exact = np.array([_exact_peak(prob, t) for t in range(prob.n_samples)])
    rows = np.arange(prob.n_samples)
    rng = np.random.default_rng(0)
    for _ in range(20):
        lb = peak_lower_bounds(prob, rows, rng.standard_normal((rows.size, 6)),
                               float(exact.max()))
        assert np.all(lb <= exact * (1 + 1e-12) + 1e-12)
    alloc = StepAllocator(prob.n_forces, 0.0, force_scale=prob.force_scale, lower=None
                          if prob.lower is None else prob.lower[0], upper=None
                          if prob.upper is None else prob.upper[0])
    Y = np.array([alloc.step(prob.J[t], prob.b[t], lower=None if prob.lower is None else
                             prob.lower[t], upper=None if prob.upper is None else
                             prob.upper[t]).dynamics_dual for t in rows])
    own = peak_lower_bounds(prob, rows, Y, exact)  # priced at each sample's own peak
    assert np.all(own <= exact * (1 + 1e-12) + 1e-12)
    assert np.all(own >= exact * (1 - 1e-8))


def test_peak_bounds_from_the_neighbouring_samples_multipliers_are_nearly_tight(fine):
    """On the paper trajectory (1,500 samples) the multipliers of sample t - 1, as the coarse
    bound uses those of the coarse samples around an interval, bound sample t's peak force
    from below, to within 1e-3."""
    from allocator.coarse import peak_lower_bounds
    from allocator.step import StepAllocator

    prob, _ = fine
    rows = np.arange(0, prob.n_samples - 1, 25)
    exact = np.array([_exact_peak(prob, t) for t in rows + 1])
    alloc = StepAllocator(prob.n_forces, 0.0, force_scale=prob.force_scale)
    Y = np.array([alloc.step(prob.J[t], prob.b[t]).dynamics_dual for t in rows])
    lb = peak_lower_bounds(prob, rows + 1, Y, float(exact.max()))
    assert np.all(lb <= exact * (1 + 1e-12))
    assert np.all(lb >= exact * (1 - 1e-3))


def test_each_next_stride_is_smaller_and_scaled_to_the_gap_still_missing():
    from allocator.coarse import _next_stride

    assert _next_stride(25, 1.22e-4, 1e-4) == 17  # 25 * 0.85 / 1.22
    assert _next_stride(3, 5.6e-4, 1e-4) == 1
    assert _next_stride(10, 1.01e-4, 1e-4) == 8
    assert _next_stride(2, 1.0001e-4, 1e-4) == 1
    assert _next_stride(16, np.inf, 1e-4) == 8  # no certificate: halve
    for k in range(2, 60):
        for reached in (1.0001e-4, 2e-4, 1e-3, 1e-1):
            assert 1 <= _next_stride(k, reached, 1e-4) < k


def test_least_norm_solution_is_the_moore_penrose_split_and_sets_the_force_scale(fine):
    """The batched normal-equation solve that the coarse path uses (no SVD) equals the
    null-space split's least-norm forces, and force_scale is their peak."""
    from allocator.problem import least_norm_solution

    prob, _ = fine
    F = least_norm_solution(prob.J, prob.b)
    scale = np.abs(prob.least_norm).max()
    assert np.abs(F - prob.least_norm).max() <= 1e-12 * scale
    assert prob.force_scale == pytest.approx(max(scale, 1.0), rel=1e-12)
