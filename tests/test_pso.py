"""PSO allocation (:mod:`allocator.pso`): the swarm on test functions, and the per-sample
penalty allocation against the exact optimum.

The exact per-sample optimum is computed here, independently of the allocator's own LP
code, with ``scipy.optimize.linprog`` in variables ``(x, h, u)``.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from scipy.optimize import linprog

from allocator.errors import InvalidProblemError
from allocator.problem import AllocationProblem
from allocator.pso import PSOOptions, pso_minimize, pso_penalty_step
from allocator.result import Allocation, Status
from allocator.synthetic import synthetic_problem

FAST = PSOOptions(swarm_size=30, max_iterations=250)


def _problem(T: int, n: int, seed: int, **limits) -> AllocationProblem:
    """The shared synthetic problem at the scale of a small machine (1 kN weight)."""
    return synthetic_problem(T, n, seed, weight=1e3, wrench=50.0, **limits)


def exact_step(C2, C1, prev, w) -> float:
    """min over x of max|C2 + C1 x| + w max|C2 + C1 x - prev| (prev None: first term)."""
    n, d = C1.shape
    with_u = prev is not None
    nv = d + 1 + int(with_u)
    zero = np.zeros((n, nv - d))
    rows = [np.hstack([C1, zero]), np.hstack([-C1, zero])]
    for r in rows:
        r[:, d] = -1.0
    rhs = [-C2, C2]
    c = np.zeros(nv)
    c[d] = 1.0
    if with_u:
        more = [np.hstack([C1, np.zeros((n, 2))]), np.hstack([-C1, np.zeros((n, 2))])]
        for r in more:
            r[:, d + 1] = -1.0
        rows += more
        rhs += [prev - C2, C2 - prev]
        c[d + 1] = w
    res = linprog(
        c,
        A_ub=np.vstack(rows),
        b_ub=np.concatenate(rhs),
        bounds=[(None, None)] * nv,
        method="highs",
    )
    assert res.status == 0, res.message
    return float(res.fun)


def step_values(F: np.ndarray, w: float) -> np.ndarray:
    V = np.max(np.abs(F), axis=1)
    V[1:] += w * np.max(np.abs(np.diff(F, axis=0)), axis=1)
    return V


def relative_gaps(problem: AllocationProblem, F: np.ndarray, w: float) -> np.ndarray:
    """(V_t(F) - V_t*) / V_t*, V_t* exact given F's own previous sample."""
    V = step_values(F, w)
    out = np.empty(len(V))
    for t in range(len(V)):
        prev = None if t == 0 else F[t - 1]
        vstar = exact_step(problem.least_norm[t], problem.null_basis[t], prev, w)
        out[t] = (V[t] - vstar) / vstar
    return out


def test_minimize_shifted_sphere():
    c = np.array([1.0, -2.0, 3.0, 0.5, -0.25])
    res = pso_minimize(
        lambda X: np.sum((X - c) ** 2, axis=1),
        -5 * np.ones(5),
        5 * np.ones(5),
        PSOOptions(max_iterations=500, stall_iterations=0),
        np.random.default_rng(3),
    )
    assert np.max(np.abs(res.x - c)) < 1e-4
    assert res.fun < 1e-8
    assert res.iterations == 500 and res.evaluations == 40 * 501
    assert np.all(np.diff(res.history) <= 0)  # the global best never worsens


def test_minimize_rosenbrock():
    def rosen(X):
        return 100 * (X[:, 1] - X[:, 0] ** 2) ** 2 + (1 - X[:, 0]) ** 2

    res = pso_minimize(
        rosen,
        np.array([-2.0, -2.0]),
        np.array([2.0, 2.0]),
        PSOOptions(max_iterations=1000),
        np.random.default_rng(0),
    )
    assert np.allclose(res.x, [1.0, 1.0], atol=1e-2)


def test_minimize_stalls_on_flat_function():
    res = pso_minimize(
        lambda X: np.ones(len(X)),
        np.zeros(3),
        np.ones(3),
        PSOOptions(stall_iterations=7),
        np.random.default_rng(0),
    )
    assert res.stalled and res.iterations == 7


def test_minimize_confine_and_init():
    lo, hi = np.zeros(4), np.ones(4)
    seen = []

    def f(X):
        seen.append(X.copy())
        return -np.sum(X, axis=1)  # optimum at the corner hi

    init = np.full((1, 4), 0.5)
    res = pso_minimize(
        f, lo, hi, PSOOptions(confine=True, max_iterations=50), np.random.default_rng(1), init=init
    )
    assert np.array_equal(seen[0][0], init[0])
    assert all(np.all((X >= lo) & (X <= hi)) for X in seen)
    assert np.allclose(res.x, hi)


@pytest.mark.parametrize(
    "bad",
    [dict(swarm_size=1), dict(velocity_clamp=0), dict(box_center="middle"), dict(box_scale=-1)],
)
def test_options_validated(bad):
    with pytest.raises(InvalidProblemError):
        PSOOptions(**bad)


def test_inertia_schedule():
    o = PSOOptions(max_iterations=11, inertia_start=0.9, inertia_end=0.4)
    assert o.inertia(0) == pytest.approx(0.9) and o.inertia(10) == pytest.approx(0.4)
    assert o.inertia(5) == pytest.approx(0.65)


@pytest.mark.parametrize("n", [12, 18])
@pytest.mark.parametrize("w", [0.0, 3.0, 30.0])
def test_pso_never_below_exact_step_optimum(n, w):
    problem = _problem(T=8, n=n, seed=n + int(w))
    alloc = pso_penalty_step(problem, w, FAST, seed=1, progress=False)
    assert alloc.residuals(problem)["dynamics_relative"] < 1e-10
    gaps = relative_gaps(problem, alloc.forces, w)
    assert gaps.min() >= -1e-7  # never better than the optimum beyond LP tolerance
    assert gaps.max() < 0.15  # and not far from it (a heuristic on a small budget)


def test_pso_approaches_optimum_with_iterations():
    problem = _problem(T=6, n=12, seed=5)
    mean_gap = []
    for iters in (5, 40, 400):
        opts = PSOOptions(max_iterations=iters, stall_iterations=0)
        alloc = pso_penalty_step(problem, 2.0, opts, seed=0, progress=False)
        mean_gap.append(relative_gaps(problem, alloc.forces, 2.0).mean())
    assert mean_gap[0] > mean_gap[1] > mean_gap[2]
    assert mean_gap[2] < 1e-2


def test_pso_same_seed_bit_identical():
    problem = _problem(T=10, n=12, seed=2)
    a = pso_penalty_step(problem, 10.0, FAST, seed=42, progress=False)
    b = pso_penalty_step(problem, 10.0, FAST, seed=42, progress=False)
    c = pso_penalty_step(problem, 10.0, FAST, seed=43, progress=False)
    assert np.array_equal(a.forces, b.forces)
    assert np.array_equal(a.info["gbest"], b.info["gbest"])
    assert not np.array_equal(a.forces, c.forces)


def test_pso_allocation_fields():
    problem = _problem(T=5, n=12, seed=0)
    a = pso_penalty_step(problem, 4.0, FAST, seed=7, progress=False)
    assert isinstance(a, Allocation)
    assert (a.method, a.solver, a.status, a.horizon, a.w) == (
        "penalty",
        "pso",
        Status.HEURISTIC,
        "step",
        4.0,
    )
    assert a.objective == pytest.approx(a.V)
    assert a.info["seed"] == 7 and len(a.info["iterations"]) == 5
    assert a.info["evaluations"] == sum(30 * (k + 1) for k in a.info["iterations"])
    assert np.allclose(a.info["gbest"], a.V_t())  # gbest is the value of the forces returned
    assert a.solve_time > 0 and a.gap is None


def test_pso_box_at_least_norm_also_valid():
    problem = _problem(T=6, n=12, seed=9)
    opts = replace(FAST, box_center="least_norm", include_center=False, confine=True)
    alloc = pso_penalty_step(problem, 5.0, opts, seed=0, progress=False)
    assert relative_gaps(problem, alloc.forces, 5.0).min() >= -1e-7


def test_pso_respects_force_bounds_by_penalty():
    free = _problem(T=5, n=12, seed=4)
    H0 = pso_penalty_step(free, 0.0, FAST, seed=0, progress=False).H
    problem = _problem(T=5, n=12, seed=4, lower=-1.5 * H0, upper=1.5 * H0)
    a = pso_penalty_step(problem, 0.0, FAST, seed=0, progress=False)
    assert a.info["constraint_violation"] <= 1e-6 * H0


def test_pso_rejects_negative_w():
    with pytest.raises(InvalidProblemError):
        pso_penalty_step(_problem(T=2, n=12, seed=0), -1.0)


def test_pso_progress_bar_shows_every_sample_and_changes_nothing(capfd):
    problem = _problem(T=3, n=12, seed=0)
    a = pso_penalty_step(problem, 1.0, FAST, seed=0, progress=True)
    err = capfd.readouterr().err
    assert "pso w=1" in err and "/3 " in err  # the bar, with its total
    b = pso_penalty_step(problem, 1.0, FAST, seed=0, progress=False)
    assert capfd.readouterr().err == ""
    assert np.array_equal(a.forces, b.forces)  # the bar does not touch the generator
