"""Identities of the family (docs/methods.md) and optimality conditions."""

from __future__ import annotations

import numpy as np
import pytest

from allocator import AllocationProblem, allocate, null_space_split
from allocator.synthetic import synthetic_problem


def test_null_space_split_is_exact():
    prob = synthetic_problem(T=6, n=18, seed=0)
    C2, C1, _ = null_space_split(prob.J, prob.b)
    np.testing.assert_allclose(np.einsum("tin,tn->ti", prob.J, C2), prob.b, atol=1e-9)
    np.testing.assert_allclose(np.einsum("tin,tnm->tim", prob.J, C1), 0, atol=1e-12)
    eye = np.einsum("tnm,tnk->tmk", C1, C1)
    np.testing.assert_allclose(eye, np.broadcast_to(np.eye(12), eye.shape), atol=1e-12)
    np.testing.assert_allclose(C2, np.einsum("tni,ti->tn", np.linalg.pinv(prob.J), prob.b),
                               atol=1e-9)


@pytest.mark.parametrize("solver", [None, "osqp", "clarabel"])
def test_sum_of_squares_w0_is_least_norm(solver):
    prob = synthetic_problem(T=8, n=12, seed=1)
    ln = allocate(prob, "least_norm")
    fam = allocate(prob, "family", w=0.0, aggregate="sum", force_norm="sq2",
                   mutation_norm="sq2", solver=solver)
    np.testing.assert_allclose(fam.forces, ln.forces, atol=1e-6 * prob.force_scale)


def test_sum_lp_w0_is_minmax():
    prob = synthetic_problem(T=8, n=12, seed=2)
    mm = allocate(prob, "minmax")
    fam = allocate(prob, "family", w=0.0, aggregate="sum", force_norm="inf")
    np.testing.assert_allclose(fam.H_t, mm.H_t, rtol=1e-7)


def test_max_lp_family_equals_penalty_trajectory():
    prob = synthetic_problem(T=10, n=12, seed=3)
    fam = allocate(prob, "family", w=300.0, aggregate="max", force_norm="inf",
                   mutation_norm="inf")
    pen = allocate(prob, "penalty", w=300.0, horizon="trajectory")
    assert fam.objective == pytest.approx(pen.V, rel=1e-7)


def test_least_norm_is_orthogonal_to_null_space():
    """Optimality condition of min |tau|^2 s.t. J tau = b: tau in range(J^T)."""
    prob = synthetic_problem(T=5, n=12, seed=4)
    F = allocate(prob, "least_norm").forces
    np.testing.assert_allclose(np.einsum("tnm,tn->tm", prob.null_basis, F), 0, atol=1e-8)


def test_minmax_cannot_be_improved_along_null_space():
    """No random null-space direction lowers H_t (local = global for a convex problem)."""
    prob = synthetic_problem(T=4, n=12, seed=5)
    mm = allocate(prob, "minmax")
    rng = np.random.default_rng(0)
    for t in range(prob.n_samples):
        for _ in range(200):
            d = prob.null_basis[t] @ rng.normal(size=6)
            for eps in (1e-3, 1e-1, 10.0):
                assert np.abs(mm.forces[t] + eps * d).max() >= mm.H_t[t] * (1 - 1e-9)


def test_minmax_beats_least_norm_and_penalty_reduces_mutation():
    prob = synthetic_problem(T=30, n=12, seed=6)
    ln = allocate(prob, "least_norm")
    mm = allocate(prob, "minmax")
    assert mm.H <= ln.H * (1 + 1e-9)
    U = [allocate(prob, "penalty", w=w, horizon="trajectory").U for w in (0.0, 10.0, 1000.0)]
    assert U[2] <= U[1] * (1 + 1e-6) <= U[0] * (1 + 1e-6)


@pytest.mark.parametrize("horizon", ["step", "trajectory"])
def test_bounds_are_respected_and_active(horizon):
    prob0 = synthetic_problem(T=6, n=12, seed=7)
    free = allocate(prob0, "penalty", w=10.0, horizon=horizon)
    lo = free.forces.min() + 0.1 * abs(free.forces.min())  # cut the most negative force
    prob = AllocationProblem(prob0.J, prob0.b, lower=lo)
    a = allocate(prob, "penalty", w=10.0, horizon=horizon)
    assert a.forces.min() >= lo - 1e-7 * prob.force_scale
    assert a.forces.min() == pytest.approx(lo, abs=1e-6 * prob.force_scale)  # active
    if horizon == "trajectory":
        assert a.V >= free.V * (1 - 1e-9)  # a constraint cannot help the optimum
    else:  # greedy: it cannot help the first sample's LP (later ones start elsewhere)
        assert a.V_t()[0] >= free.V_t()[0] * (1 - 1e-9)
