"""Exact methods agree across backends and with scipy.optimize.linprog (an independent LP)."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
from _random_problems import random_problem
from scipy.optimize import linprog

from allocator import StepAllocator, allocate
from allocator.metrics import mutation, peak_force


def _linprog_sample(J, b, w, prev, lo=None, hi=None):
    """min h + w u s.t. J tau = b, |tau| <= h, |tau - prev| <= u (variables tau, h, u)."""
    n = J.shape[1]
    eye = np.eye(n)
    rows = [np.hstack([eye, -np.ones((n, 1)), np.zeros((n, 1))]),
            np.hstack([-eye, -np.ones((n, 1)), np.zeros((n, 1))])]
    rhs = [np.zeros(n), np.zeros(n)]
    if prev is not None:
        rows += [np.hstack([eye, np.zeros((n, 1)), -np.ones((n, 1))]),
                 np.hstack([-eye, np.zeros((n, 1)), -np.ones((n, 1))])]
        rhs += [prev, -prev]
    c = np.r_[np.zeros(n), 1.0, w if prev is not None else 0.0]
    bounds = [(lo, hi)] * n + [(0, None), (0, None if prev is not None else 0)]
    res = linprog(c, A_ub=np.vstack(rows), b_ub=np.concatenate(rhs),
                  A_eq=np.hstack([J, np.zeros((6, 2))]), b_eq=b, bounds=bounds, method="highs")
    assert res.status == 0
    return res.fun


def _linprog_trajectory_penalty(problem, w):
    """Whole-trajectory min max_t V_t in the direct form (tau_t, h_t, u_t, S), via linprog."""
    J, b = problem.J, problem.b
    T, _, n = J.shape
    p = n + 2
    N = T * p + 1
    A_eq = sp.block_diag([np.hstack([J[t], np.zeros((6, 2))]) for t in range(T)])
    A_eq = sp.hstack([A_eq, sp.csr_matrix((6 * T, 1))])
    rows, rhs = [], []

    def row():
        return sp.lil_matrix((1, N))

    for t in range(T):
        for k in range(n):
            for sgn in (1, -1):
                r = row()
                r[0, t * p + k] = sgn
                r[0, t * p + n] = -1
                rows.append(r)
                rhs.append(0.0)
                if t > 0:
                    r = row()
                    r[0, t * p + k] = sgn
                    r[0, (t - 1) * p + k] = -sgn
                    r[0, t * p + n + 1] = -1
                    rows.append(r)
                    rhs.append(0.0)
        r = row()
        r[0, t * p + n] = 1
        r[0, t * p + n + 1] = w if t > 0 else 0.0
        r[0, N - 1] = -1
        rows.append(r)
        rhs.append(0.0)
    c = np.zeros(N)
    c[-1] = 1.0
    res = linprog(c, A_ub=sp.vstack(rows).tocsr(), b_ub=rhs, A_eq=A_eq, b_eq=b.reshape(-1),
                  bounds=[(None, None)] * N, method="highs")
    assert res.status == 0
    return res.fun


@pytest.mark.parametrize("backend", ["daqp", "highs", "clarabel"])
@pytest.mark.parametrize("w", [0.0, 30.0, 500.0])
def test_step_backend_matches_linprog_per_sample(backend, w):
    prob = random_problem(T=8, n=12, seed=1)
    a = allocate(prob, "penalty", w=w, horizon="step", solver=backend)
    F = a.forces
    for t in range(prob.n_samples):
        prev = None if t == 0 else F[t - 1]
        ref = _linprog_sample(prob.J[t], prob.b[t], w, prev)
        got = peak_force(F[t : t + 1])[0] + (0 if t == 0 else w * np.abs(F[t] - prev).max())
        assert got == pytest.approx(ref, rel=1e-7)
    assert a.gap <= 1e-7


@pytest.mark.parametrize("solver", ["ipm", "clarabel", "highs"])
@pytest.mark.parametrize("w", [0.0, 50.0, 500.0])
def test_trajectory_penalty_matches_direct_linprog(solver, w):
    prob = random_problem(T=10, n=12, seed=2)
    a = allocate(prob, "penalty", w=w, horizon="trajectory", solver=solver)
    ref = _linprog_trajectory_penalty(prob, w)
    assert a.V == pytest.approx(ref, rel=1e-7)
    assert a.certificate.bound <= a.V * (1 + 1e-9)
    assert a.gap <= 1e-7
    r = a.residuals(prob)
    assert r["dynamics_relative"] < 1e-9


@pytest.mark.parametrize("solver", ["ipm", "clarabel", "highs"])
def test_constrained_front_respects_K_and_matches_across_backends(solver):
    prob = random_problem(T=10, n=12, seed=3)
    free = allocate(prob, "minmax")
    K = 0.3 * free.U
    a = allocate(prob, "constrained", max_mutation=K, solver=solver)
    ref = allocate(prob, "constrained", max_mutation=K, solver="linprog")
    assert a.U <= K * (1 + 1e-7)
    assert a.H == pytest.approx(ref.H, rel=1e-7)
    # the constraint costs force: H grows from the unconstrained trajectory min-max
    assert a.H >= allocate(prob, "penalty", w=0.0, horizon="trajectory").H * (1 - 1e-9)


def test_step_allocator_online_equals_batch():
    prob = random_problem(T=30, n=18, seed=4)
    batch = allocate(prob, "penalty", w=200.0, horizon="step")
    online = StepAllocator(18, w=200.0, force_scale=prob.force_scale)
    F = np.array([online.step(prob.J[t], prob.b[t]).forces for t in range(prob.n_samples)])
    np.testing.assert_allclose(F, batch.forces, rtol=0, atol=1e-9 * prob.force_scale)


def test_step_allocator_warm_start_gives_same_answer_as_cold():
    prob = random_problem(T=15, n=12, seed=5)
    warm = StepAllocator(12, w=100.0, force_scale=prob.force_scale)
    Fw = [warm.step(prob.J[t], prob.b[t]) for t in range(prob.n_samples)]
    for t in range(1, prob.n_samples):
        cold = StepAllocator(12, w=100.0, force_scale=prob.force_scale, backend="highs")
        cold.step(prob.J[t - 1], prob.b[t - 1])
        cold.set_previous(Fw[t - 1].forces)  # same previous forces
        r = cold.step(prob.J[t], prob.b[t])
        assert r.V == pytest.approx(Fw[t].V, rel=1e-8)


def test_trajectory_beats_step_and_stage2_keeps_V():
    prob = random_problem(T=20, n=12, seed=6)
    w = 100.0
    step = allocate(prob, "penalty", w=w, horizon="step")
    traj = allocate(prob, "penalty", w=w, horizon="trajectory")
    assert traj.V <= step.V * (1 + 1e-9)
    assert traj.V <= traj.info["stage1"]["V"] * (1 + 2e-8)
    V_t = peak_force(traj.forces) + w * mutation(traj.forces)
    assert traj.info["stage2"]["sum_V"] == pytest.approx(V_t.sum(), rel=1e-12)


def test_step_allocator_recovers_when_daqp_cycles():
    """A warm DAQP failure (exit flag -2, cycling) is retried cold and gives the same forces."""
    prob = random_problem(T=6, n=12, seed=8)
    ref = allocate(prob, "penalty", w=50.0, horizon="step").forces
    alloc = StepAllocator(12, w=50.0, force_scale=prob.force_scale)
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


def test_stage2_penalty_is_raised_until_V_keeps_the_stage1_optimum(monkeypatch):
    """With a stage-2 weight far below the cap's multiplier, stage 2 trades the peak for the
    mean; the allocator must notice (V above the stage-1 cap) and re-solve with a larger one."""
    import allocator.exact as exact

    prob = random_problem(T=20, n=12, seed=6)
    w = 100.0
    ref = allocate(prob, "penalty", w=w, horizon="trajectory")
    monkeypatch.setattr(exact, "STAGE2_PENALTY", 1e-6)
    monkeypatch.setattr(exact, "STAGE2_PENALTY_RETRIES", (ref.info["stage2"]["penalty"] / 1e-6,))
    traj = allocate(prob, "penalty", w=w, horizon="trajectory")
    tries = traj.info["stage2"]["tries"]
    assert [M for M, _ in tries] == [1e-6, ref.info["stage2"]["penalty"]]
    V1 = traj.info["stage1"]["V"]
    assert traj.V <= V1 * (1 + exact.STAGE2_TOLERANCE)
    # the accepted stage 2 is the default one: same tie-break
    assert traj.info["stage2"]["sum_V"] == pytest.approx(ref.info["stage2"]["sum_V"], rel=1e-7)


def _push_worst_peak(prob, F, w, rel):
    """``F`` with the peak leg of its worst sample pushed out by ``rel`` of that sample's
    ``V_t``, along the null space (the dynamics still hold)."""
    V_t = peak_force(F) + w * mutation(F)
    t = int(np.argmax(V_t))
    k = int(np.argmax(np.abs(F[t])))
    C1 = prob.null_basis[t]
    d = C1 @ C1[k]
    F = F.copy()
    F[t] += rel * V_t[t] * np.sign(F[t, k]) * d / d[k]
    return F


def test_stage2_within_its_cap_is_not_resolved_for_a_residual_excess(monkeypatch):
    """Stage 2 whose LP kept S within the cap but whose forces exceed it slightly (the rows'
    primal residual, times w) is accepted without raising the penalty; the excess is reported
    and the certificate is computed from the returned forces."""
    import allocator.exact as exact

    prob = random_problem(T=20, n=12, seed=6)
    w = 100.0
    solve = exact._solve_stage

    def nudged(*args, **kwargs):
        F, dual, info = solve(*args, **kwargs)
        if args[3] == 2:
            F = _push_worst_peak(prob, F, w, 1e-10)
        return F, dual, info

    monkeypatch.setattr(exact, "_solve_stage", nudged)
    monkeypatch.setattr(exact, "PARALLEL_STAGES", False)
    a = allocate(prob, "penalty", w=w, horizon="trajectory")
    cap = a.info["stage1"]["V"] * (1 + exact.STAGE2_TOLERANCE)
    assert a.V > cap  # the nudge did break the cap ...
    assert a.info["stage2"]["global"] <= cap  # ... while the LP's S kept it
    assert len(a.info["stage2"]["tries"]) == 1
    assert a.info["stage2"]["cap_excess"] == pytest.approx((a.V - cap) / cap)
    assert a.certificate.gap <= 1e-7
    assert a.certificate.objective == pytest.approx(a.V, rel=1e-15)


@pytest.mark.parametrize("parallel", [False, True])
def test_stage2_exceeding_the_cap_by_its_residual_is_resolved_to_a_tight_primal_tolerance(
        monkeypatch, parallel):
    """Stage 2 whose LP kept S within the cap but whose forces exceed it by more than the gap
    tolerance (the primal residual of the mutation rows, times w) is solved again to a primal
    tolerance divided by w (the penalty is not raised), and that answer is returned."""
    import allocator.exact as exact

    prob = random_problem(T=20, n=12, seed=6)
    w = 100.0
    solve = exact._solve_stage
    calls = []

    def loose(*args, **kwargs):
        F, dual, info = solve(*args, **kwargs)
        if args[3] == 2:
            calls.append(info["tight_primal"])
        if args[3] == 2 and not info["tight_primal"]:  # as a loose primal residual would do
            F = _push_worst_peak(prob, F, w, 1e-6)
        return F, dual, info

    monkeypatch.setattr(exact, "_solve_stage", loose)
    monkeypatch.setattr(exact, "PARALLEL_STAGES", parallel)
    a = allocate(prob, "penalty", w=w, horizon="trajectory")
    cap = a.info["stage1"]["V"] * (1 + exact.STAGE2_TOLERANCE)
    assert calls == [False, True]
    tries = a.info["stage2"]["tries"]
    assert len(tries) == 2 and tries[0][0] == tries[1][0]  # same penalty, tighter tolerance
    assert a.info["stage2"]["tight_primal"]
    assert a.V <= cap * (1 + 1e-9) and a.certificate.gap <= 1e-7


def test_window_of_a_finely_resampled_trajectory_is_certified():
    """Regression: 3,001 samples of the paper's 2 x 2 trajectory resampled to 30,000 (a window
    of ``mcpm bench coupling``). Stage 2's forces exceeded the stage-1 cap by 1.9e-7 through the
    primal residual of the mutation rows times w, and the call raised NotOptimalError."""
    from allocator import AllocationProblem
    from dynamics import inverse_dynamics, paper_model, paper_trajectory

    dyn = inverse_dynamics(paper_model("2x2"), paper_trajectory().resample(30000))
    prob = AllocationProblem(dyn.J[6465:9466], dyn.b[6465:9466])
    a = allocate(prob, "penalty", w=500.0, horizon="trajectory", progress=False)
    assert a.certificate.gap <= 1e-7
    assert a.V <= a.info["stage1"]["V"] * (1 + 1e-8) * (1 + 1e-9)
    r = a.residuals(prob)
    assert r["dynamics_relative"] <= 1e-12
