"""The paper's penalty-coefficient search (:mod:`allocator.search`, Steps 1-4) against a brute
force scan, with the exact and the PSO allocator, and the exact constrained alternative."""

from __future__ import annotations

import numpy as np
import pytest

from allocator import allocate
from allocator.errors import AllocationError, InvalidProblemError
from allocator.pso import PSOOptions, pso_penalty_step
from allocator.result import Allocation, Status
from allocator.search import WeightSearchError, search_penalty_weight
from allocator.synthetic import synthetic_problem

FAST = PSOOptions(swarm_size=30, max_iterations=250)


def _fake(U_of_w: dict[float, float], H_of_w=lambda w: 100.0 + w):
    """A solver returning, for each w, forces whose trajectory H, U are prescribed."""
    calls = []

    def solve(problem, w):
        calls.append(w)
        h, u = H_of_w(w), U_of_w[w]
        F = np.array([[h], [h - u]])
        return Allocation(F, method="penalty", solver="fake", status=Status.OPTIMAL, w=w)

    return solve, calls


def brute_force(grid, U_of_w, K):
    for w in grid:
        if U_of_w[w] <= K:
            return w
    return None


@pytest.mark.parametrize("K", [0.5, 2.0, 3.5, 9.0])
def test_search_matches_brute_force_scan(K):
    rng = np.random.default_rng(0)
    grid = [k * 0.5 for k in range(21)]
    U = {w: float(u) for w, u in zip(grid, 10 * rng.random(21) + 0.6, strict=True)}  # not monotone
    solve, calls = _fake(U)
    expected = brute_force(grid, U, K)
    if expected is None:
        with pytest.raises(WeightSearchError) as err:
            search_penalty_weight(None, K, dw=0.5, w_max=10.0, optimizer=solve, compare=False)
        assert isinstance(err.value, AllocationError)
        assert err.value.best_U == pytest.approx(min(U.values()))
        assert len(calls) == 21
        return
    res = search_penalty_weight(None, K, dw=0.5, w_max=10.0, optimizer=solve, compare=False)
    assert res.w == expected
    assert res.U == pytest.approx(U[expected]) and res.H == pytest.approx(100 + expected)
    assert res.n_optimizations == grid.index(expected) + 1 == len(calls)
    assert [h[0] for h in res.history] == grid[: res.n_optimizations]
    assert res.optimizer == "custom" and res.H_constrained is None


def test_search_grid_has_no_drift():
    U = {k * 0.1: 1.0 for k in range(31)}
    U[30 * 0.1] = 0.0
    solve, calls = _fake(U)
    res = search_penalty_weight(None, 0.5, dw=0.1, w_max=3.0, optimizer=solve, compare=False)
    assert res.n_optimizations == 31 and res.w == pytest.approx(3.0)


@pytest.mark.parametrize(
    "kw",
    [
        dict(max_mutation=0),
        dict(max_mutation=1, dw=0),
        dict(max_mutation=1, w_max=-1),
        dict(max_mutation=1, optimizer="simplex"),
    ],
)
def test_search_rejects_bad_arguments(kw):
    with pytest.raises(InvalidProblemError):
        search_penalty_weight(None, compare=False, **kw)


def test_search_with_pso_matches_brute_force_loop():
    problem = synthetic_problem(T=8, n=12, seed=11)
    grid = [0.0, 2.0, 4.0, 6.0, 8.0]
    U = [pso_penalty_step(problem, w, FAST, seed=3, progress=False).U for w in grid]
    K = 0.5 * (U[0] + min(U))
    expected = next(w for w, u in zip(grid, U, strict=True) if u <= K)
    res = search_penalty_weight(
        problem, K, dw=2.0, w_max=8.0, optimizer="pso", pso_options=FAST, seed=3, compare=False
    )
    assert res.w == expected and res.U <= K
    assert res.allocation.solver == "pso"


def test_search_exact_and_constrained_comparison():
    problem = synthetic_problem(T=10, n=12, seed=12)
    grid = [k * 1.0 for k in range(11)]
    U = [allocate(problem, method="penalty", w=w, horizon="step").U for w in grid]
    K = 0.5 * (U[0] + min(U))
    expected = next(w for w, u in zip(grid, U, strict=True) if u <= K)
    res = search_penalty_weight(problem, K, dw=1.0, w_max=10.0, optimizer="exact")
    assert res.w == expected
    assert res.U_constrained <= K * (1 + 1e-6)
    assert res.H_constrained <= res.H * (1 + 1e-6)  # one solve beats the scan's H
    assert res.H_excess >= -1e-6 * res.H


def test_search_unreachable_K_fails_fast():
    problem = synthetic_problem(T=6, n=12, seed=13)
    with pytest.raises(WeightSearchError):
        search_penalty_weight(problem, 1e-9, dw=1.0, w_max=5.0, optimizer="exact")
