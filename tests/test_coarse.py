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
