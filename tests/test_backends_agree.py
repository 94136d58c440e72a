"""Exact methods agree across backends and with scipy.optimize.linprog (an independent LP)."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
from scipy.optimize import linprog

from allocator import allocate
from allocator.metrics import peak_force
from allocator.synthetic import synthetic_problem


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
    prob = synthetic_problem(T=8, n=12, seed=1)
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
    prob = synthetic_problem(T=10, n=12, seed=2)
    a = allocate(prob, "penalty", w=w, horizon="trajectory", solver=solver)
    ref = _linprog_trajectory_penalty(prob, w)
    assert a.V == pytest.approx(ref, rel=1e-7)
    assert a.certificate.bound <= a.V * (1 + 1e-9)
    assert a.gap <= 1e-7
    r = a.residuals(prob)
    assert r["dynamics_relative"] < 1e-9


@pytest.mark.parametrize("solver", ["ipm", "clarabel", "highs"])
def test_constrained_front_respects_K_and_matches_across_backends(solver):
    prob = synthetic_problem(T=10, n=12, seed=3)
    free = allocate(prob, "minmax")
    K = 0.3 * free.U
    a = allocate(prob, "constrained", max_mutation=K, solver=solver)
    ref = allocate(prob, "constrained", max_mutation=K, solver="linprog")
    assert a.U <= K * (1 + 1e-7)
    assert a.H == pytest.approx(ref.H, rel=1e-7)
    # the constraint costs force: H grows from the unconstrained trajectory min-max
    assert a.H >= allocate(prob, "penalty", w=0.0, horizon="trajectory").H * (1 - 1e-9)
