"""The compiled active-set solver of the per-sample LPs (:mod:`allocator.backends.active_set`)
against HiGHS on random problems of every kind, warm against cold along the paper trajectory,
its certificate, its fallback to DAQP, and its errors."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import linprog

from allocator import InfeasibleError, InvalidProblemError, StepAllocator, allocate
from allocator.synthetic import synthetic_problem


def _random_sample(rng, n, scale=1000.0):
    J = rng.normal(size=(6, n))
    b = J @ rng.uniform(-scale, scale, n)
    return J, b


def _highs_V(J, b, prev, w, lo, hi, K):
    """The sample's optimal V by HiGHS on the LP written out here (an independent form):
    min h + w u s.t. J tau = b, |tau| <= h, |tau - prev| <= u, bounds, |tau - prev| <= K."""
    n = J.shape[1]
    I = np.eye(n)
    z = np.zeros((n, 1))
    one = np.ones((n, 1))
    A_ub = [np.hstack([I, -one, z]), np.hstack([-I, -one, z])]
    b_ub = [np.zeros(n), np.zeros(n)]
    lo = np.full(n, -np.inf) if lo is None else lo.copy()
    hi = np.full(n, np.inf) if hi is None else hi.copy()
    if prev is not None:
        A_ub += [np.hstack([I, z, -one]), np.hstack([-I, z, -one])]
        b_ub += [prev, -prev]
        if K is not None:
            lo, hi = np.maximum(lo, prev - K), np.minimum(hi, prev + K)
    bounds = [(a, c) for a, c in zip(lo, hi, strict=True)] + [(0, None), (0, None)]
    if prev is None:
        bounds[-1] = (0, 0)
    res = linprog(np.r_[np.zeros(n), 1.0, w], A_ub=np.vstack(A_ub), b_ub=np.concatenate(b_ub),
                  A_eq=np.hstack([J, np.zeros((6, 2))]), b_eq=b, bounds=bounds, method="highs")
    assert res.status == 0, res.message
    return res.fun


def _against_highs(n, w, steps, seed, lower=None, upper=None, K=None, passive=(),
                   modify=None):
    """Allocate ``steps`` random samples with the active set, and each one again by HiGHS
    given the same previous forces; return the active set's results and HiGHS's V."""
    rng = np.random.default_rng(seed)
    lo = None if lower is None else np.broadcast_to(lower, (n,)).astype(float).copy()
    hi = None if upper is None else np.broadcast_to(upper, (n,)).astype(float).copy()
    for j in passive:
        lo = np.full(n, -np.inf) if lo is None else lo
        hi = np.full(n, np.inf) if hi is None else hi
        lo[j] = hi[j] = 0.0
    ours = StepAllocator(n, w, lower=lo, upper=hi, max_mutation=K)
    out = []
    J, b = _random_sample(rng, n)
    for t in range(steps):
        J = J + 0.05 * rng.normal(size=J.shape)  # consecutive samples: a smooth change
        b = b + 50.0 * rng.normal(size=6)
        Jt, bt = (J, b) if modify is None else modify(t, J.copy(), b.copy())
        prev = ours.previous
        r = ours.step(Jt, bt)
        out.append((r, _highs_V(Jt, bt, prev, w, lo, hi, K)))
    return ours, out


def _check(out, n, passive=()):
    for r, V in out:
        assert r.gap <= 1e-9
        assert r.bound <= r.V * (1 + 1e-12) + 1e-9
        assert r.V == pytest.approx(V, rel=1e-8, abs=1e-9)
        assert r.bound <= V * (1 + 1e-9) + 1e-9  # the certificate is a valid bound
        assert r.residual <= 1e-9 * 1e4
        for j in passive:
            assert r.forces[j] == 0.0


@pytest.mark.parametrize("w", [0.0, 5.0, 500.0])
@pytest.mark.parametrize("n", [6, 12, 24, 54])
def test_matches_highs_without_bounds(n, w):
    alloc, out = _against_highs(n, w, 25, seed=n + int(w))
    _check(out, n)
    assert alloc.fallbacks == 0


@pytest.mark.parametrize("n", [12, 24])
def test_matches_highs_with_asymmetric_bounds_and_a_mutation_bound(n):
    rng = np.random.default_rng(3)
    lo = -rng.uniform(600, 1500, n)
    hi = rng.uniform(1500, 3000, n)
    alloc, out = _against_highs(n, 200.0, 30, seed=7, lower=lo, upper=hi, K=400.0)
    _check(out, n)
    F = np.array([r.forces for r, _ in out])
    assert np.all(F >= lo - 1e-6) and np.all(F <= hi + 1e-6)
    assert np.abs(np.diff(F, axis=0)).max() <= 400.0 + 1e-6
    assert alloc.fallbacks == 0


@pytest.mark.parametrize("w", [0.0, 100.0])
def test_passive_legs_carry_no_force_and_the_rest_is_optimal(w):
    _, out = _against_highs(18, w, 20, seed=11, lower=-5000.0, upper=5000.0, passive=(0, 7))
    assert all(r.forces[[0, 7]].tolist() == [0.0, 0.0] for r, _ in out)
    _check(out, 18, passive=(0, 7))


def test_a_leg_failing_midway_is_taken_up_by_the_others():
    """The leg's previous force counts in the mutation (u >= |0 - p_j|), as in the LP."""
    n = 12
    rng = np.random.default_rng(2)
    J, b = _random_sample(rng, n)
    ours = StepAllocator(n, 100.0)
    ref = StepAllocator(n, 100.0, backend="highs")
    ours.step(J, b)
    lo, hi = np.full(n, -np.inf), np.full(n, np.inf)
    lo[3] = hi[3] = 0.0
    ref.set_previous(ours.previous)
    r = ours.step(J, b, lower=lo, upper=hi)
    s = ref.step(J, b, lower=lo, upper=hi)
    assert r.forces[3] == 0.0
    assert r.V == pytest.approx(s.V, rel=1e-8)
    assert r.gap <= 1e-9


@pytest.mark.parametrize("bounded", [False, True])
def test_a_reversal_restarts_from_the_crash_and_stays_optimal(bounded):
    """Every third sample the wrench changes sign: the previous forces violate the new
    sample's mutation rows at most legs, so the warm start gives way to the crash."""
    n = 54

    def reverse(t, J, b):
        return J, (-b if t % 3 == 2 else b)

    lim = 4000.0 if bounded else None
    alloc, out = _against_highs(n, 500.0, 12, seed=5, lower=None if lim is None else -lim,
                                upper=lim, modify=reverse)
    _check(out, n)
    assert alloc.fallbacks == 0


def test_degenerate_samples_tied_columns_and_a_zero_column():
    def modify(t, J, b):
        J[:, 1] = J[:, 0]  # two legs with the same column: ties at every vertex
        J[:, 5] = 0.0  # a leg that cannot act
        if t % 3 == 0:
            J[:, 2] = -J[:, 3]  # opposite columns
        return J, b

    alloc, out = _against_highs(12, 50.0, 20, seed=5, modify=modify)
    _check(out, 12)


def test_nearly_singular_sample_is_certified_or_left_to_daqp():
    """J_t of rank 5 (and a consistent b_t): the crash finds no six independent columns; the
    sample is solved by DAQP and counted, and the result is still certified."""
    rng = np.random.default_rng(9)
    n = 12
    J = rng.normal(size=(6, n))
    J[5] = J[4]  # two equal rows: rank 5
    b = J @ rng.uniform(-500, 500, n)
    alloc = StepAllocator(n, 0.0)
    r = alloc.step(J, b)
    ref = StepAllocator(n, 0.0, backend="highs").step(J, b)
    assert r.V == pytest.approx(ref.V, rel=1e-7)
    assert alloc.fallbacks == 1


def test_infeasible_bounds_name_the_sample_with_the_least_violation():
    prob = synthetic_problem(T=12, n=12, seed=1, lower=-1e4, upper=1e4)
    prob.b[7] *= 50.0  # no force within +-10 kN meets this wrench
    with pytest.raises(InfeasibleError, match="sample 8") as err:
        allocate(prob, "minmax")
    assert err.value.sample == 7
    assert err.value.violation is not None and err.value.violation > 0


def test_a_spike_sample_is_certified_on_its_own_scale():
    prob = synthetic_problem(T=100, n=24, seed=0)
    prob.b[50] *= 100.0
    res = allocate(prob, "penalty", w=500.0)
    gaps = res.info["sample_gaps"]
    assert gaps.max() <= 1e-7
    assert res.info["fallbacks"] == 0
    ref = allocate(prob, "penalty", w=500.0, solver="highs")
    assert res.objective == pytest.approx(ref.objective, rel=1e-7)


@pytest.mark.parametrize("layout", ["1x2", "2x2", "3x3", "4x4"])
@pytest.mark.parametrize("w", [0.0, 500.0])
def test_paper_trajectory_warm_equals_cold(paper_problem, layout, w):
    """Along the paper trajectory: the warm-started batch, sample by sample cold from the same
    previous forces, and both certified; no sample left to DAQP."""
    prob = paper_problem(layout, lower=-3000.0, upper=3000.0)
    T, _, n = prob.J.shape
    alloc = StepAllocator(n, w, lower=-3000.0, upper=3000.0)
    batch = alloc.allocate_batch(prob.J, prob.b)
    assert batch.fallbacks == 0
    assert batch.gap.max() <= 1e-9
    idx = np.linspace(0, T - 1, 40).astype(int)
    for t in idx:
        cold = StepAllocator(n, w, lower=-3000.0, upper=3000.0)  # a fresh one starts cold
        if t > 0:
            cold.set_previous(batch.forces[t - 1])
        r = cold.step(prob.J[t], prob.b[t])
        assert r.V == pytest.approx(batch.V[t], rel=1e-10, abs=1e-9)
    # the step() path is the batch's, call by call
    online = StepAllocator(n, w, lower=-3000.0, upper=3000.0)
    buf = np.empty(n)
    for t in range(5):
        r = online.step(prob.J[t], prob.b[t], out=buf)
        assert r.forces is buf
        np.testing.assert_array_equal(buf, batch.forces[t])


def test_fallbacks_are_counted_and_the_answer_still_certified():
    prob = synthetic_problem(T=20, n=24, seed=3)
    alloc = StepAllocator(24, 500.0, force_scale=prob.force_scale)
    alloc._ws.max_iter = 0  # no pivot allowed: every sample that needs one goes to DAQP
    batch = alloc.allocate_batch(prob.J, prob.b)
    assert batch.fallbacks > 0 and batch.fallbacks == alloc.fallbacks
    ref = StepAllocator(24, 500.0, force_scale=prob.force_scale, backend="highs")
    for t in range(20):
        if t:
            ref.set_previous(batch.forces[t - 1])
        assert batch.V[t] == pytest.approx(ref.step(prob.J[t], prob.b[t]).V, rel=1e-7)
    assert batch.gap.max() <= 1e-7


def test_bad_samples_are_rejected_with_the_place():
    alloc = StepAllocator(12, 10.0)
    J = np.ones((6, 12))
    with pytest.raises(InvalidProblemError, match="J_t"):
        alloc.step(J[:, :5], np.zeros(6))
    J[2, 3] = np.nan
    with pytest.raises(InvalidProblemError, match="NaN or inf in sample 1"):
        alloc.step(J, np.zeros(6))


@pytest.mark.parametrize("backend", ["active_set", "daqp"])
def test_bad_bounds_and_batches_are_rejected_with_the_place(backend):
    prob = synthetic_problem(T=4, n=12, seed=2)
    alloc = StepAllocator(12, 10.0, backend=backend)
    if backend == "active_set":
        with pytest.raises(InvalidProblemError, match=r"lower: expected \(12,\), got \(5,\)"):
            alloc.step(prob.J[0], prob.b[0], lower=np.zeros(5))
        bad = np.full(12, -1e4)
        bad[4] = np.nan
        with pytest.raises(InvalidProblemError, match="upper: NaN bound"):
            alloc.step(prob.J[0], prob.b[0], upper=bad)
        with pytest.raises(InvalidProblemError, match=r"lower: expected \(4, 12\)"):
            alloc.allocate_batch(prob.J, prob.b, lower=np.zeros((3, 12)))
    with pytest.raises(InvalidProblemError, match=r"J: expected \(T, 6, 12\)"):
        alloc.allocate_batch(prob.J[:, :, :5], prob.b)


def test_a_batch_names_the_infeasible_sample_with_every_backend():
    prob = synthetic_problem(T=10, n=12, seed=1, lower=-1e4, upper=1e4)
    prob.b[6] *= 50.0
    for backend in ("active_set", "highs"):
        with pytest.raises(InfeasibleError, match="sample 7") as err:
            allocate(prob, "minmax", solver=backend)
        assert err.value.sample == 6
