"""The online step allocator (:class:`allocator.StepAllocator`): online equals batch, warm
starts equal cold ones, and a cycling DAQP workspace is recovered."""

from __future__ import annotations

import numpy as np
import pytest

from allocator import StepAllocator, allocate
from allocator.synthetic import synthetic_problem


def test_step_allocator_online_equals_batch():
    prob = synthetic_problem(T=30, n=18, seed=4)
    batch = allocate(prob, "penalty", w=200.0, horizon="step")
    online = StepAllocator(18, w=200.0, force_scale=prob.force_scale)
    F = np.array([online.step(prob.J[t], prob.b[t]).forces for t in range(prob.n_samples)])
    np.testing.assert_allclose(F, batch.forces, rtol=0, atol=1e-9 * prob.force_scale)


def test_step_allocator_warm_start_gives_same_answer_as_cold():
    prob = synthetic_problem(T=15, n=12, seed=5)
    warm = StepAllocator(12, w=100.0, force_scale=prob.force_scale)
    Fw = [warm.step(prob.J[t], prob.b[t]) for t in range(prob.n_samples)]
    for t in range(1, prob.n_samples):
        cold = StepAllocator(12, w=100.0, force_scale=prob.force_scale, backend="highs")
        cold.step(prob.J[t - 1], prob.b[t - 1])
        cold.set_previous(Fw[t - 1].forces)  # same previous forces
        r = cold.step(prob.J[t], prob.b[t])
        assert r.V == pytest.approx(Fw[t].V, rel=1e-8)


def test_step_allocator_recovers_when_daqp_cycles():
    """A warm DAQP failure (exit flag -2, cycling) is retried cold and gives the same forces."""
    prob = synthetic_problem(T=6, n=12, seed=8)
    ref = allocate(prob, "penalty", w=50.0, horizon="step").forces
    alloc = StepAllocator(12, w=50.0, force_scale=prob.force_scale, backend="daqp")
    alloc.step(prob.J[0], prob.b[0])

    class Cycling:
        def update(self, **_):
            return 0

        def solve(self):
            return None, None, -2, {}

    alloc._model = Cycling()
    r = alloc.step(prob.J[1], prob.b[1])
    np.testing.assert_allclose(r.forces, ref[1], atol=1e-9 * prob.force_scale)
    assert alloc.fallbacks == 0


@pytest.mark.slow
def test_highs_backend_certifies_every_sample_of_3x3_with_bounds(paper_problem):
    """HiGHS per sample (IPM to 1e-12, then crossover) certifies every sample of the 3 x 3
    paper trajectory with +-3000 N, where its default tolerances leave a sample 2.6e-5 short; its
    values equal the active set's when both start from the same previous forces."""
    problem = paper_problem("3x3", lower=-3000.0, upper=3000.0)
    res = allocate(problem, "penalty", w=500.0, horizon="step", solver="highs")
    assert res.gap <= 1e-9
    n = problem.n_forces
    ref = StepAllocator(n, w=500.0, lower=-3000.0, upper=3000.0)
    hs = StepAllocator(n, w=500.0, lower=-3000.0, upper=3000.0, backend="highs")
    for t in range(0, problem.J.shape[0], 7):
        if t:
            ref.set_previous(res.forces[t - 1])
            hs.set_previous(res.forces[t - 1])
        a, b = ref.step(problem.J[t], problem.b[t]), hs.step(problem.J[t], problem.b[t])
        assert b.V == pytest.approx(a.V, rel=1e-9), t
