"""Banded interior-point solver vs Clarabel and HiGHS on small whole-trajectory LPs."""

from __future__ import annotations

import dataclasses

import clarabel
import numpy as np
import pytest
import scipy.sparse as sp
from scipy.optimize import linprog

from allocator.backends.banded_ipm import (
    block_cholesky,
    compiled,
    directions,
    elementwise,
    endgame,
    operators,
    solve_staged,
)
from allocator.errors import NumericalError
from allocator.formulations.staged import (
    StagedLP,
    build_constrained_trajectory,
    build_penalty_trajectory,
    staged_forces,
)
from allocator.metrics import mutation, peak_force, penalty_values
from allocator.problem import AllocationProblem
from allocator.result import Status
from allocator.settings import Settings
from allocator.synthetic import synthetic_problem as make_problem

REL = 1e-7


def opts(slp: StagedLP, settings: Settings | None = None, **changes):
    """The IPM options of ``settings`` (default ``Settings()``) for ``slp``, with ``changes``."""
    settings = Settings() if settings is None else settings
    return settings.ipm_options(slp.n_samples).replace(**changes)


def make_op(slp: StagedLP, settings: Settings | None = None):
    """The operator a solve of ``slp`` under ``settings`` uses."""
    return operators.make_operator(slp, opts(slp, settings))


def clarabel_objective(slp: StagedLP) -> float:
    lp = slp.to_linear_program()
    A = lp.A_ub
    P = sp.csc_matrix((lp.n_variables, lp.n_variables))
    st = clarabel.DefaultSettings()
    st.verbose = False
    st.tol_gap_abs = st.tol_gap_rel = st.tol_feas = 1e-10
    st.max_iter = 400
    sol = clarabel.DefaultSolver(
        P, lp.c, A, lp.b_ub, [clarabel.NonnegativeConeT(A.shape[0])], st
    ).solve()
    assert str(sol.status) in ("Solved", "AlmostSolved"), sol.status
    return sol.obj_val * lp.objective_scale


def highs_objective(slp: StagedLP) -> float:
    lp = slp.to_linear_program()
    res = linprog(lp.c, A_ub=lp.A_ub, b_ub=lp.b_ub, bounds=(None, None), method="highs")
    assert res.status == 0, res.message
    return res.fun * lp.objective_scale


def rel(a: float, b: float) -> float:
    return abs(a - b) / max(abs(a), abs(b))


def check_solution(problem: AllocationProblem, slp: StagedLP, sol) -> np.ndarray:
    assert sol.status == Status.OPTIMAL, sol
    assert sol.dual_objective <= sol.objective + 1e-9 * abs(sol.objective)
    F = staged_forces(problem, slp, sol.y)
    res = problem.dynamics_residual(F)
    assert res.max() <= 1e-9 * np.abs(problem.b).max()
    fs = problem.force_scale
    assert problem.bound_violation(F) <= 1e-7 * fs
    assert problem.mutation_violation(F) <= 1e-7 * fs
    return F


def solve_and_compare(problem: AllocationProblem, slp: StagedLP):
    sol = solve_staged(slp)
    F = check_solution(problem, slp, sol)
    assert rel(sol.objective, highs_objective(slp)) <= REL
    assert rel(sol.objective, clarabel_objective(slp)) <= REL
    return sol, F


@pytest.mark.parametrize("limits", [False, True])
@pytest.mark.parametrize("w", [500.0, 20.0, 0.0])
def test_penalty_two_stages(w: float, limits: bool):
    problem = make_problem(40, 12, seed=1, limits=limits)
    slp1 = build_penalty_trajectory(problem, w)
    sol1, F1 = solve_and_compare(problem, slp1)
    V1 = penalty_values(F1, w).max()
    assert rel(V1, sol1.objective) <= REL
    cap = V1 * (1 + 1e-8)
    slp2 = build_penalty_trajectory(problem, w, stage=2, cap=cap)  # weighted exact penalty
    sol2, F2 = solve_and_compare(problem, slp2)
    V2 = penalty_values(F2, w)
    assert V2.max() <= cap * (1 + 1e-7)
    # the tie-break is optimal at the V it holds: HiGHS (simplex-exact) on the hard-cap stage 2
    # at cap = V2.max() (which F2 satisfies) cannot find a smaller sum. (Compared at the
    # stage-1 cap instead, sums differ by multiplier x 1e-8 ~ 1e-6: the cap is sensitive.)
    hard = build_penalty_trajectory(problem, w, stage=2, cap=V2.max(), cap_penalty=None)
    assert V2.sum() <= highs_objective(hard) * (1 + 1e-7)
    # stage 2 keeps the stage-1 optimum and cannot do worse on the sum than stage 1 did
    assert V2.sum() <= penalty_values(F1, w).sum() * (1 + 1e-9)


@pytest.mark.parametrize("limits", [False, True])
def test_constrained_two_stages(limits: bool):
    problem = make_problem(50, 18, seed=2, limits=limits)
    K = 0.6 * np.abs(np.diff(problem.least_norm, axis=0)).max()
    slp1 = build_constrained_trajectory(problem, K)
    sol1, F1 = solve_and_compare(problem, slp1)
    assert mutation(F1).max() <= K * (1 + 1e-7)
    H1 = peak_force(F1).max()
    assert rel(H1, sol1.objective) <= REL
    cap = H1 * (1 + 1e-8)
    slp2 = build_constrained_trajectory(problem, K, stage=2, cap=cap)
    sol2, F2 = solve_and_compare(problem, slp2)
    assert mutation(F2).max() <= K * (1 + 1e-7)
    H2 = peak_force(F2)
    assert H2.max() <= cap * (1 + 1e-7)
    hard = build_constrained_trajectory(problem, K, stage=2, cap=H2.max(), cap_penalty=None)
    assert H2.sum() <= highs_objective(hard) * (1 + 1e-7)


def per_sample_minmax(problem: AllocationProblem, t: int) -> float:
    """min_x max_k |tau_k| for one sample, by linprog in (tau, h) with J tau = b."""
    J, b = problem.J[t], problem.b[t]
    n = J.shape[1]
    c = np.zeros(n + 1)
    c[-1] = 1.0
    eye = np.eye(n)
    A_ub = np.block([[eye, -np.ones((n, 1))], [-eye, -np.ones((n, 1))]])
    A_eq = np.hstack([J, np.zeros((6, 1))])
    res = linprog(
        c, A_ub=A_ub, b_ub=np.zeros(2 * n), A_eq=A_eq, b_eq=b, bounds=(None, None), method="highs"
    )
    assert res.status == 0
    return res.fun


def test_w_zero_is_worst_per_sample_minmax():
    problem = make_problem(30, 12, seed=3)
    sol = solve_staged(build_penalty_trajectory(problem, 0.0))
    assert sol.status == Status.OPTIMAL
    ref = max(per_sample_minmax(problem, t) for t in range(problem.n_samples))
    assert rel(sol.objective, ref) <= REL
    # stage 2 with w = 0 decouples: every sample reaches its own min-max
    cap = ref * (1 + 1e-8)
    slp2 = build_penalty_trajectory(problem, 0.0, stage=2, cap=cap)
    sol2 = solve_staged(slp2)
    H = peak_force(staged_forces(problem, slp2, sol2.y))
    each = np.array([per_sample_minmax(problem, t) for t in range(problem.n_samples)])
    np.testing.assert_allclose(H, each, rtol=1e-6)


def test_dense_operator_matches_structured():
    problem = make_problem(20, 12, seed=4, limits=True)
    slp = build_penalty_trajectory(problem, 100.0)
    rng = np.random.default_rng(0)
    # extra couplings of the non-null-space columns to the previous sample (Fq != 0)
    m = slp.n_null
    Fq = slp.Fq.copy()
    Fq[1:, :5] = 0.1 * rng.standard_normal((slp.n_samples - 1, 5, slp.n_vars - m))
    slp_fq = dataclasses.replace(slp, Fq=Fq)
    for lp in (slp, slp_fq):
        dense, legs = operators.DenseOperator(lp), operators.LegOperator(lp)
        y = rng.standard_normal((lp.n_samples, lp.n_vars))
        lam = rng.random(lp.e.shape)
        np.testing.assert_allclose(dense.apply(y, 0.7), legs.apply(y, 0.7), atol=1e-12)
        for u, v in zip(dense.apply_t(lam), legs.apply_t(lam), strict=True):
            np.testing.assert_allclose(u, v, atol=1e-12)
        for u, v in zip(dense.normal(lam), legs.normal(lam), strict=True):
            np.testing.assert_allclose(u, v, atol=1e-11)
    # the dense path (no structure hint) solves to the same optimum
    plain = slp.dense()
    a, b = solve_staged(slp), solve_staged(plain)
    assert a.status == b.status == Status.OPTIMAL
    assert rel(a.objective, b.objective) <= REL


def test_compact_blocks_are_the_force_and_mutation_rows():
    """The full blocks rebuilt from the compact storage (leg structure + stored columns) read,
    row by row, the forces and their differences: rows ``tau_t - h_t`` and
    ``tau_t - tau_(t-1) - u_t`` evaluated from ``staged_forces`` (independent of the blocks)."""
    problem = make_problem(12, 12, seed=21, limits=True)
    slp = build_penalty_trajectory(problem, 40.0)
    n, fs, m = problem.n_forces, slp.force_scale, slp.n_null
    assert slp.Gq.shape == (slp.n_samples, slp.n_rows, slp.n_vars - m)
    G, F = slp.G, slp.F
    assert G.shape == F.shape == (slp.n_samples, slp.n_rows, slp.n_vars)
    rng = np.random.default_rng(3)
    y = rng.standard_normal((slp.n_samples, slp.n_vars))
    Ay = np.einsum("trp,tp->tr", G, y)
    Ay[1:] += np.einsum("trp,tp->tr", F[1:], y[:-1])
    tau = (staged_forces(problem, slp, y) - problem.least_norm) / fs  # C1 x
    h, u = y[:, slp.form.h_col], y[:, slp.form.u_col]
    np.testing.assert_allclose(Ay[:, :n], tau - h[:, None], atol=1e-12)
    np.testing.assert_allclose(Ay[:, n : 2 * n], -tau - h[:, None], atol=1e-12)
    np.testing.assert_allclose(Ay[1:, 2 * n : 3 * n], tau[1:] - tau[:-1] - u[1:, None], atol=1e-12)
    np.testing.assert_allclose(Ay[0, 2 * n : 4 * n], 0.0)  # no difference at the first sample
    # and the dense copy solves to the same optimum as the compact one
    a, b = solve_staged(slp), solve_staged(slp.dense())
    assert rel(a.objective, b.objective) <= REL


def test_linear_program_matches_blocks():
    problem = make_problem(15, 12, seed=5, limits=True)
    slp = build_penalty_trajectory(problem, 50.0)
    lp = slp.to_linear_program()
    rng = np.random.default_rng(1)
    y = rng.standard_normal((slp.n_samples, slp.n_vars))
    z = np.concatenate([y.ravel(), [0.3]])
    op = operators.DenseOperator(slp)
    Az = op.apply(y, 0.3).ravel()
    keep = np.flatnonzero(
        np.any(slp.G != 0, axis=2).ravel()
        | np.any(slp.F != 0, axis=2).ravel()
        | (slp.g != 0).ravel()
    )
    np.testing.assert_allclose(lp.A_ub @ z, Az[keep], atol=1e-12)
    np.testing.assert_allclose(lp.b_ub, slp.e.ravel()[keep])


def test_infeasible_mutation_bound_is_reported():
    problem = make_problem(20, 12, seed=6, limits=True)
    slp = build_constrained_trajectory(problem, 1e-6)  # bounds + tiny K: no solution
    assert highs_status(slp) == 2
    sol = solve_staged(slp)
    assert sol.status != "optimal"


def highs_status(slp: StagedLP) -> int:
    lp = slp.to_linear_program()
    return linprog(lp.c, A_ub=lp.A_ub, b_ub=lp.b_ub, bounds=(None, None), method="highs").status




def test_compiled_kernels_match_dense_operator():
    """numba products, normal blocks and block-Cholesky solves against the dense operator."""
    problem = make_problem(25, 12, seed=14, limits=True)
    rng = np.random.default_rng(2)
    slp = build_penalty_trajectory(problem, 80.0)
    m = slp.n_null
    Fq = slp.Fq.copy()
    Fq[1:, :5] = 0.1 * rng.standard_normal((slp.n_samples - 1, 5, slp.n_vars - m))
    cons = build_constrained_trajectory(problem, 30.0, stage=2, cap=1e4)
    for lp in (slp, dataclasses.replace(slp, Fq=Fq), cons):
        dense = operators.DenseOperator(lp)
        fast = make_op(lp, Settings(kernels="numba"))
        assert fast.kind == "numba"
        y = rng.standard_normal((lp.n_samples, lp.n_vars))
        lam = rng.random(lp.e.shape)
        np.testing.assert_allclose(fast.apply(y, 0.7), dense.apply(y, 0.7), atol=1e-12)
        for u, v in zip(fast.apply_t(lam), dense.apply_t(lam), strict=True):
            np.testing.assert_allclose(u, v, atol=1e-12)
        Md, Mo, k, kappa = dense.normal(lam)
        fMd, fMo, fk, fkappa = fast.normal(lam)
        low = np.tril(np.ones(Md.shape[1:], dtype=bool))
        np.testing.assert_allclose(fMd[:, low], Md[:, low], atol=1e-11)
        np.testing.assert_allclose(fMo[1:], Mo[1:], atol=1e-11)
        np.testing.assert_allclose(fk, k, atol=1e-11)
        assert fkappa == pytest.approx(kappa, abs=1e-11)
        # the factor solves A^T D A dz = r: check the residual through the products
        fac = fast.factor(lam)
        ry = rng.standard_normal(y.shape)
        dy, ds = fac.solve(ry, 0.3)
        My, Ms = dense.apply_t(lam * dense.apply(dy, ds))
        scale = np.abs(ry).max()
        assert np.abs(My - ry).max() <= 1e-8 * scale
        if lp.has_global:
            assert abs(Ms - 0.3) <= 1e-8 * max(scale, 1.0)


@pytest.mark.parametrize("kind", ["penalty", "constrained"])
def test_compiled_and_numpy_kernels_reach_the_same_optimum(kind):
    problem = make_problem(40, 12, seed=15, limits=True)
    if kind == "penalty":
        slp = build_penalty_trajectory(problem, 200.0)
    else:
        slp = build_constrained_trajectory(problem, 400.0)
    a = solve_staged(slp, opts(slp, Settings(kernels="numba")))
    b = solve_staged(slp, opts(slp, Settings(kernels="numpy")))
    assert a.status == b.status == Status.OPTIMAL
    assert rel(a.objective, b.objective) <= REL
    assert rel(a.objective, highs_objective(slp)) <= REL


def test_unknown_kernels_rejected():
    with pytest.raises(ValueError, match="kernels"):
        Settings(kernels="fortran")


def test_compiled_elementwise_helpers_match_numpy_twins():
    """Each fused IPM helper against the numpy formula used when numba is missing."""
    rng = np.random.default_rng(7)
    shape = (13, 9)
    w, lam, D, rc, rp, Adz = (rng.random(shape) + 0.1 for _ in range(6))
    dw, dl, q = (rng.standard_normal(shape) for _ in range(3))
    B = elementwise
    pairs = [
        (B.step_lengths(w, dw, lam, dl), B.numpy_step_lengths(w, dw, lam, dl)),
        (B.direction_rhs(D, rc, lam, rp), B.numpy_direction_rhs(D, rc, lam, rp)),
        (B.direction_duals(D, Adz, q, rc, w, lam), B.numpy_direction_duals(D, Adz, q, rc, w, lam)),
        (B.residual_stats(Adz, w, rp, lam), B.numpy_residual_stats(Adz, w, rp, lam)),
        (B.affine_mu(w, dw, lam, dl, 0.3, 0.7), B.numpy_affine_mu(w, dw, lam, dl, 0.3, 0.7)),
        (B.combined_target(w, lam, dw, dl, 0.2), B.numpy_combined_target(w, lam, dw, dl, 0.2)),
        (
            B.corrector_target(w, dw, lam, dl, 0.5, 0.3, rc),
            B.numpy_corrector_target(w, dw, lam, dl, 0.5, 0.3, rc),
        ),
        (B.advance(w, dw, 0.4), B.numpy_advance(w, dw, 0.4)),
    ]
    for fast, ref in pairs:
        fast, ref = (x if isinstance(x, tuple) else (x,) for x in (fast, ref))
        for u, v in zip(fast, ref, strict=True):
            np.testing.assert_allclose(u, v, rtol=1e-13, atol=1e-15)
    bad = dw.copy()
    bad[0, 0] = np.nan
    assert B.advance(w, bad, 0.4) is None and B.numpy_advance(w, bad, 0.4) is None


def test_kernel_choice_errors(monkeypatch):
    """Asking for numba where it is missing is an error; "auto" then falls back to numpy."""
    slp = build_penalty_trajectory(make_problem(5, 8, seed=1), 10.0)
    assert make_op(slp, Settings()).kind == "numba"
    assert make_op(slp, Settings(kernels="numpy")).kind == "numpy"
    monkeypatch.setattr(compiled, "AVAILABLE", False)  # as without numba installed
    with pytest.raises(ImportError, match="numba"):
        make_op(slp, Settings(kernels="numba"))
    assert make_op(slp, Settings()).kind == "numpy"


def test_block_factor_rejects_non_finite_normal_matrix():
    slp = build_penalty_trajectory(make_problem(6, 8, seed=2), 10.0)
    op = make_op(slp, Settings(kernels="numba"))
    D = np.ones(slp.e.shape)
    D[3, 4] = np.nan
    with pytest.raises(NumericalError, match="not finite"):
        op.factor(D)


def _block_tridiagonal(T: int, p: int, seed: int):
    """Random symmetric positive definite block-tridiagonal blocks ``(Md, Mo)``, Jacobi scales."""
    rng = np.random.default_rng(seed)
    X = rng.standard_normal((T, p, p))
    Md = X @ X.transpose(0, 2, 1) + 2.0 * p * np.eye(p)
    Mo = np.zeros((T, p, p))
    Mo[1:] = rng.standard_normal((T - 1, p, p))
    sc = 1.0 / np.sqrt(np.diagonal(Md, axis1=1, axis2=2)).copy()
    return Md, Mo, sc


def test_blas_block_cholesky_matches_compiled_one_and_solves():
    """The LAPACK/BLAS block Cholesky (large blocks) against the compiled loops and against a
    dense solve of the assembled matrix; both report a failed pivot at the same place."""
    K = block_cholesky

    T, p = 5, Settings().blas_min_block + 2
    Md, Mo, sc = _block_tridiagonal(T, p, seed=31)
    out = {}
    for name, chol in (("loops", K.btchol), ("blas", K.btchol_blas)):
        L, WT = np.full((T, p, p), np.nan), np.zeros((T, p, p))
        assert chol(Md, Mo, sc, 1e-17, L, WT) == 0
        out[name] = (L, WT)
    low = np.tril(np.ones((p, p), dtype=bool))
    np.testing.assert_allclose(out["blas"][0][:, low], out["loops"][0][:, low], atol=1e-13)
    np.testing.assert_allclose(out["blas"][1][1:], out["loops"][1][1:], atol=1e-13)
    # solve M x = r through the BLAS factor, check against the assembled dense matrix
    M = np.zeros((T * p, T * p))
    for t in range(T):
        M[t * p : (t + 1) * p, t * p : (t + 1) * p] = Md[t]
        if t:
            M[t * p : (t + 1) * p, (t - 1) * p : t * p] = Mo[t]
            M[(t - 1) * p : t * p, t * p : (t + 1) * p] = Mo[t].T
    r = np.random.default_rng(1).standard_normal((T, p))
    x = np.empty((T, p))
    K.btsolve(*out["blas"], sc, r, x)
    np.testing.assert_allclose(M @ x.ravel(), r.ravel(), atol=1e-10)
    # an indefinite block: both report the same first failing pivot (1-based, global index)
    Md_bad = Md.copy()
    Md_bad[3, 7, 7] = -1.0
    fails = [
        chol(Md_bad, Mo, sc, 1e-17, np.empty((T, p, p)), np.zeros((T, p, p)))
        for chol in (K.btchol, K.btchol_blas)
    ]
    assert fails[0] == fails[1] > 3 * p
    Md_nan = Md.copy()
    Md_nan[2, 5, 1] = np.nan
    assert K.btchol_blas(Md_nan, Mo, sc, 1e-17, np.empty((T, p, p)), np.zeros((T, p, p))) == -1


def test_large_blocks_solve_to_the_linprog_optimum(monkeypatch):
    """Blocks of ``Settings.blas_min_block`` or more variables (here 48; 54 legs: p = 50) go
    through the LAPACK/BLAS factor, and the IPM reaches HiGHS's optimum of the same LP."""
    K = block_cholesky

    settings = Settings(blas_min_block=48)
    problem = make_problem(6, 54, seed=33)
    slp = build_penalty_trajectory(problem, 60.0)
    assert slp.n_vars >= settings.blas_min_block
    used = []
    blas = K.btchol_blas

    def recording(*args):
        used.append(1)
        return blas(*args)

    monkeypatch.setattr(K, "btchol_blas", recording)
    sol = solve_staged(slp, opts(slp, settings))
    assert used  # the factor went through LAPACK/BLAS
    assert sol.status == Status.OPTIMAL
    lp = slp.to_linear_program()
    ref = linprog(lp.c, A_ub=lp.A_ub, b_ub=lp.b_ub, bounds=(None, None), method="highs")
    assert ref.status == 0
    assert rel(sol.objective, ref.fun * lp.objective_scale) <= REL


def test_staged_lp_rejects_an_inconsistent_leg_structure():
    slp = build_penalty_trajectory(make_problem(6, 12, seed=2), 10.0)
    legs = slp.legs
    with pytest.raises(ValueError, match="leg structure does not match"):
        dataclasses.replace(slp, legs=dataclasses.replace(legs, leg=legs.leg[:-1]))
    with pytest.raises(ValueError, match="legs.a and legs.b"):
        dataclasses.replace(slp, legs=dataclasses.replace(legs, a=legs.a[:, :-1]))
    b = legs.b.copy()
    b[0, np.flatnonzero(legs.leg >= 0)[0]] = 1.0
    with pytest.raises(ValueError, match=r"legs.b\[0\] must be zero"):
        dataclasses.replace(slp, legs=dataclasses.replace(legs, b=b))
    with pytest.raises(ValueError, match="Fq must have shape"):
        dataclasses.replace(slp, Fq=slp.Fq[:, :-1])


def test_kkt_refinement_solves_the_unreduced_system_and_stops_at_its_floor():
    """Refined Newton directions satisfy the unreduced KKT equations; refinement stops (no
    further solve) as soon as they hold to the absolute floor."""
    B = directions
    problem = make_problem(30, 12, seed=21, limits=True)
    slp = build_penalty_trajectory(problem, 80.0)
    settings = Settings()
    op = make_op(slp, settings)
    e, c, cg = slp.e, slp.c, float(slp.c_glob)
    y, s, w, lam = B.initial_point(op, e, c, cg)
    delta = settings.ipm_delta
    D = lam / (w + delta * lam)
    fac = op.factor(D, reg=settings.ipm_factor_reg)
    zero_p, zero_y = np.zeros_like(w), np.zeros_like(y)
    rc = w * lam - 0.1 * float(np.mean(w * lam))  # a centring step from a feasible iterate

    def errors(d):
        dy, ds, dw, dl = d
        e1 = op.apply(dy, ds) + dw - delta * dl
        ty, ts = op.apply_t(dl)
        e3 = rc + w * dl + lam * dw
        return np.abs(e1).max(), max(np.abs(ty).max(), abs(ts)), np.abs(e3).max()

    d0 = B.newton_direction(op, D, fac, w, lam, zero_p, zero_y, 0.0, rc)
    p0, d0err, _ = errors(d0)
    calls = []
    solve = fac.solve

    def counted(*args):
        calls.append(1)
        return solve(*args)

    fac.solve = counted
    refined = B.kkt_refine(op, D, fac, w, lam, zero_p, zero_y, 0.0, rc, delta, d0, 3)
    assert len(calls) == 3  # a zero floor is never met: every step is taken
    p3, d3err, c3 = errors(refined)
    scale = np.abs(rc).max()
    assert p3 <= max(p0, 1e-13 * scale) and d3err <= max(d0err, 1e-13 * scale)
    assert c3 <= 1e-12 * scale
    calls.clear()
    B.kkt_refine(
        op, D, fac, w, lam, zero_p, zero_y, 0.0, rc, delta, d0, 3, floors=(2.0 * p0, 2.0 * d0err)
    )
    assert not calls  # the direction already holds to the floor


def test_callback_sees_every_iteration_and_changes_nothing():
    """The progress callback is told of every iterate (0 .. iterations), the last one at the
    reported gap, and the solve is the same with it as without."""
    slp = build_penalty_trajectory(make_problem(25, 12, seed=18), 60.0)
    calls = []
    a = solve_staged(slp, callback=lambda *args: calls.append(args))
    b = solve_staged(slp)
    assert a.status == b.status == Status.OPTIMAL
    assert [c[0] for c in calls] == list(range(a.iterations + 1))
    assert calls[-1][1] == pytest.approx(a.gap, rel=1e-12)
    assert all(np.isfinite(c[1:]).all() for c in calls)
    np.testing.assert_array_equal(a.y, b.y)


@pytest.fixture(scope="module")
def stage2_weighted(paper_dynamics):
    """Stage 2 of 2 x 2 (paper trajectory, w = 500) in its weighted form, and its problem."""
    from allocator.stage import TrajectoryObjective

    dyn = paper_dynamics("2x2", 628)
    prob = AllocationProblem(dyn.J, dyn.b)
    slp = build_penalty_trajectory(prob, 500.0, stage=2, cap=None, cap_penalty=1000.0,
                                   stage2="weighted")
    return prob, TrajectoryObjective("penalty", w=500.0), slp


def test_projected_multipliers_are_dual_feasible_to_rounding(stage2_weighted):
    """Multipliers carrying a dual residual (the IPM's, perturbed by 1e-6 relative) projected
    with weights lam satisfy A^T lam + c = 0 a thousand times better, and their certified
    stage-2 gap is tighter than the perturbed multipliers'."""
    from allocator.stage import certified_gap

    prob, obj, slp = stage2_weighted
    sol = solve_staged(slp, opts(slp, tol=1e-9, certify=False))
    op = make_op(slp)
    c, cg = np.asarray(slp.c, float), float(slp.c_glob)
    lam = sol.lam * (1 + 1e-6 * np.random.default_rng(0).standard_normal(sol.lam.shape))

    def residual(l):
        ry, rs = op.apply_t(l)
        return max(np.abs(ry + c).max(), abs(rs + cg))

    proj = endgame.projected(op, lam, c, cg)
    assert residual(proj) <= 1e-3 * residual(lam)
    raw = certified_gap(prob, obj, slp, 2, sol.y, lam, 1e-7)
    assert certified_gap(prob, obj, slp, 2, sol.y, proj, 1e-7) < 0.1 * raw


def test_stage2_returns_its_best_certified_iterate_among_the_converged(stage2_weighted):
    """With a certificate it cannot meet, the IPM runs its extra iterations and returns the
    converged iterate (own test at tol) whose certificate, raw or projected, was smallest."""
    from allocator.stage import certified_gap

    prob, obj, slp = stage2_weighted
    seen = []

    def check(y, s, lam):
        g = certified_gap(prob, obj, slp, 2, y, lam, 1e-7)
        seen.append(g)
        return g

    sol = solve_staged(slp, opts(slp, tol=1e-9, certify=False, certificate_tol=1e-16,
                                 certificate_alone=False, certificate_projected=True),
                       certificate=check)
    assert sol.status == Status.OPTIMAL and sol.gap <= 1e-9
    returned = certified_gap(prob, obj, slp, 2, sol.y, sol.lam, 1e-7)
    assert returned == min(seen)


@pytest.mark.parametrize("ratios", [(), (1e-2,), (1e-2, 1e-4)])
def test_stage2_tries_each_purification_ratio_once_when_its_certificate_is_unmet(
        stage2_weighted, monkeypatch, ratios):
    """Settings.ipm_purify_ratios reaches the end of a projected-certificate solve: each ratio
    is tried once on the best-certified iterate while the certificate misses its tolerance, and
    the multipliers returned are those of the smallest certificate seen."""
    from allocator.stage import certified_gap

    prob, obj, slp = stage2_weighted
    calls = []
    real = endgame.purified

    def spy(op, lam, w, c, cg, ratio, **kw):
        calls.append(ratio)
        return real(op, lam, w, c, cg, ratio, **kw)

    monkeypatch.setattr(endgame, "purified", spy)
    seen = []

    def check(y, s, lam):
        seen.append(certified_gap(prob, obj, slp, 2, y, lam, 1e-7))
        return seen[-1]

    sol = solve_staged(slp, opts(slp, Settings(ipm_purify_ratios=ratios), tol=1e-9,
                                 certify=False, certificate_tol=1e-16, certificate_alone=False,
                                 certificate_projected=True),
                       certificate=check)
    assert tuple(calls) == ratios
    assert certified_gap(prob, obj, slp, 2, sol.y, sol.lam, 1e-7) == min(seen)


def test_a_certificate_alone_returns_its_best_certified_iterate_short_of_the_own_test(
        stage2_weighted):
    """With ``certificate_alone`` the certificate is the whole test: an IPM stopped by its
    iteration limit before its own test holds returns the iterate whose certificate was the
    smallest, even where its own merit prefers a later one (here the certificate, which the
    caller defines, rates its first iterate best and every later one worse)."""
    prob, obj, slp = stage2_weighted
    asked = []

    def check(y, s, lam):
        asked.append(y)
        return 1e-3 if len(asked) == 1 else 1e-2

    sol = solve_staged(slp, opts(slp, Settings(ipm_purify_ratios=()), tol=1e-12, max_iter=24,
                                 certify=False, certificate_tol=1e-16),
                       certificate=check)
    assert sol.status == Status.MAX_ITER and len(asked) >= 3
    np.testing.assert_array_equal(sol.y, asked[0])
