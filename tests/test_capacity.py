"""Capacity margin (:mod:`allocator.capacity`): against the zonotope's facets, at the edge of
feasibility, with passive legs, and its certificate."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from allocator import AllocationProblem, InfeasibleError, allocate
from allocator.capacity import capacity_margin

L = 0.5
D = np.array([1.0, 1.0, 1.0, L, L, L])


def _facet_margin(J, b, lo, hi):
    """Brute force: every facet of the zonotope {J tau : lo <= tau <= hi} is orthogonal to
    five of its generators (general position); the margin of the box D [-s, s]^6 about ``b``
    is the smallest distance ``(h(c) - c^T b) / ||D c||_1`` over the facet normals ``c``."""
    n = J.shape[1]
    best = np.inf
    for cols in itertools.combinations(range(n), 5):
        c = np.linalg.svd(J[:, cols].T)[2][-1]  # orthogonal to the five columns
        for nrm in (c, -c):
            g = J.T @ nrm
            h = np.maximum(g * lo, g * hi).sum()
            best = min(best, (h - nrm @ b) / np.abs(D * nrm).sum())
    return best


@pytest.mark.parametrize("seed", range(6))
def test_margin_equals_the_facets_of_a_random_zonotope(seed):
    rng = np.random.default_rng(seed)
    n = 7 + seed % 3
    J = rng.normal(size=(6, n))
    lo = -rng.uniform(50, 150, n)
    hi = rng.uniform(50, 150, n)
    tau = rng.uniform(0.3 * lo, 0.3 * hi)  # a feasible allocation: b inside
    b = J @ tau
    cap = capacity_margin(J[None], b[None], lo, hi, moment_length=L)
    ref = _facet_margin(J, b, lo, hi)
    assert ref > 0
    assert cap.margin[0] == pytest.approx(ref, rel=1e-9)
    assert cap.margin[0] <= cap.bound[0] <= cap.margin[0] + 1e-9 * hi.max()
    # the limiting vertex: the box in that direction touches the boundary
    v = cap.direction[0]
    assert set(np.unique(v)) <= {-1.0, 1.0}


def test_margin_along_the_paper_trajectory_matches_pycapacity(paper_dynamics):
    pytest.importorskip("pycapacity")
    from pycapacity.algorithms import hyper_plane_shift_method

    dyn = paper_dynamics("1x2", None)
    cap = capacity_margin(dyn.J, dyn.b, -3000.0, 3000.0, moment_length=L)
    assert cap.fallbacks == 0 and np.all(cap.feasible)
    assert np.all(cap.gap <= 1e-9 * 3000.0)
    for t in range(0, 628, 40):
        H, d = hyper_plane_shift_method(dyn.J[t], -3000.0 * np.ones(12), 3000.0 * np.ones(12))
        H, d = np.asarray(H), np.asarray(d).ravel()
        ref = np.min((d - H @ dyn.b[t]) / np.abs(H * D).sum(axis=1))
        assert cap.margin[t] == pytest.approx(ref, rel=1e-9), t


def test_margin_is_zero_exactly_where_allocation_becomes_infeasible(paper_dynamics):
    # min-max is positively homogeneous: the wrench alpha b is feasible within +-F exactly
    # for alpha <= F / H(b)
    dyn = paper_dynamics("1x2", None)
    J, b = dyn.J[200], dyn.b[200]
    F = 3000.0
    h = allocate(AllocationProblem(J[None], b[None]), "minmax").H
    edge = F / h
    alphas = edge * np.array([0.999, 1 - 1e-7, 1 + 1e-7, 1.001])
    cap = capacity_margin(np.repeat(J[None], 4, 0), alphas[:, None] * b, -F, F, moment_length=L)
    assert list(cap.feasible) == [True, True, False, False]
    assert cap.margin[0] > 0 and cap.margin[3] < 0
    assert abs(cap.margin[1]) < 1e-3 and abs(cap.margin[2]) < 1e-3  # [N]: zero at the edge
    with pytest.raises(InfeasibleError):
        allocate(AllocationProblem(J[None], alphas[2:3, None] * b[None], lower=-F, upper=F),
                 "minmax")
    # outside, the margin is minus the box half-width that reaches the zonotope
    far = alphas[3] * b
    out = -cap.margin[3]
    inner = capacity_margin(J[None], far[None], -F, F, moment_length=L)
    assert inner.margin[0] == pytest.approx(-out)


def test_passive_legs_lower_the_margin_as_their_facets_say():
    rng = np.random.default_rng(11)
    J = rng.normal(size=(6, 9))
    lo, hi = -100.0 * np.ones(9), 100.0 * np.ones(9)
    b = J @ rng.uniform(-20, 20, 9)
    b[:] = J[:, 1:] @ np.linalg.lstsq(J[:, 1:], b, rcond=None)[0]  # reachable without leg 0
    intact = capacity_margin(J[None], b[None], lo, hi, moment_length=L)
    failed = capacity_margin(J[None], b[None], lo, hi, moment_length=L, passive=[0])
    lo0, hi0 = lo.copy(), hi.copy()
    lo0[0] = hi0[0] = 0.0
    assert failed.margin[0] == pytest.approx(_facet_margin(J, b, lo0, hi0), rel=1e-9)
    assert failed.margin[0] < intact.margin[0]
    assert not failed.binding[0, 0]  # a passive leg has no bound to relax


def test_sensitivity_is_the_gain_per_newton_of_rating(paper_dynamics):
    # raising the binding legs' ratings by dF raises the margin by sensitivity . dF (first
    # order, the same facet)
    dyn = paper_dynamics("1x2", None)
    J, b = dyn.J[:1], dyn.b[:1]
    base = capacity_margin(J, b, -3000.0, 3000.0, moment_length=L)
    k = int(np.argmax(base.sensitivity[0]))
    assert base.binding[0, k]
    up = np.full(12, 3000.0)
    lo = -up.copy()
    up[k] += 1.0
    lo[k] -= 1.0
    bumped = capacity_margin(J, b, lo, up, moment_length=L)
    assert bumped.margin[0] - base.margin[0] == pytest.approx(base.sensitivity[0, k], rel=1e-6)


def test_bad_input_is_named():
    from allocator import InvalidProblemError

    J = np.random.default_rng(0).normal(size=(2, 6, 8))
    b = np.zeros((2, 6))
    with pytest.raises(InvalidProblemError, match="finite force bounds"):
        capacity_margin(J, b, -np.inf, 100.0)
    with pytest.raises(InvalidProblemError, match="legs are 0 to 7"):
        capacity_margin(J, b, -100.0, 100.0, passive=[8])
    with pytest.raises(InvalidProblemError, match="moment_length"):
        capacity_margin(J, b, -100.0, 100.0, moment_length=0.0)
