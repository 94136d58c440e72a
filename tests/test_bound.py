"""The trajectory dual bound from any multipliers (allocator.bound): never above the optimum
(against HiGHS on the same LP), tight at the interior-point method's own multipliers, and the
certificate the trajectory stages stop on."""

from __future__ import annotations

import numpy as np
import pytest

from allocator import AllocationProblem, Settings, allocate
from allocator.backends import solve_lp
from allocator.backends.banded_ipm import solve_staged
from allocator.bound import Multipliers, trajectory_bound
from allocator.formulations.staged import (
    build_constrained_trajectory,
    build_penalty_trajectory,
    staged_multipliers,
)
from allocator.metrics import penalty_values
from allocator.synthetic import synthetic_problem

W = 20.0


def _problems():
    """Free, with force and mutation bounds that are active, and with bounds tightened until
    the force bounds alone set the optimum's peak on some legs."""
    free = synthetic_problem(T=14, n=10, seed=3)
    limited = synthetic_problem(T=14, n=10, seed=4, limits=True)
    # bounds at 0.8 of the free min-max peak, which the optimum must respect on every leg
    H = allocate(free, "minmax").H
    tight = AllocationProblem(free.J, free.b, lower=-0.8 * H * np.ones(10),
                              upper=np.r_[0.8 * H, np.full(9, np.inf)])
    return {"free": free, "limited": limited, "tight": tight}


def _build(problem, kind, stage=1, cap=None):
    if kind == "penalty":
        return build_penalty_trajectory(problem, W, stage=stage, cap=cap, cap_penalty=None)
    return build_constrained_trajectory(problem, _K[id(problem)], stage=stage, cap=cap,
                                        cap_penalty=None)


_K: dict[int, float] = {}


def _optimum(problem, kind, stage=1, cap=None) -> float:
    """The LP optimum [N] by HiGHS on the sparse form of the same staged LP."""
    slp = _build(problem, kind, stage, cap)
    raw = solve_lp(slp.to_linear_program(), "highs", tol=1e-10)
    return raw.objective * slp.objective_scale


def _options(slp, **changes):
    """``Settings()``'s IPM options for ``slp``, with ``changes``."""
    return Settings().ipm_options(slp.n_samples).replace(**changes)


def _bound(problem, kind, mult, cap=None, price=None):
    return trajectory_bound(problem, kind, mult, w=W if kind == "penalty" else 0.0,
                            max_mutation=_K.get(id(problem)) if kind == "constrained" else None,
                            cap=cap, price=price)


@pytest.fixture(scope="module")
def problems():
    probs = _problems()
    for p in probs.values():
        # a K that binds: 0.6 of the min-max allocation's largest change
        _K[id(p)] = 0.6 * allocate(p, "minmax").U
    return probs


@pytest.mark.parametrize("name", ["free", "limited", "tight"])
@pytest.mark.parametrize("kind", ["penalty", "constrained"])
def test_bound_from_random_multipliers_is_never_above_the_optimum(problems, name, kind):
    prob = problems[name]
    opt = _optimum(prob, kind)
    rng = np.random.default_rng(7)
    T, n = prob.n_samples, prob.n_forces
    for trial in range(40):
        scale = 10.0 ** rng.uniform(-3, 3, size=5)
        parts = [rng.standard_normal((T, n)) * s for s in scale[:4]]
        y = rng.standard_normal((T, 6)) * scale[4] if trial % 2 else None
        mult = Multipliers(*parts, dynamics=y)
        assert _bound(prob, kind, mult) <= opt * (1 + 1e-12)


@pytest.mark.parametrize("name", ["free", "limited", "tight"])
@pytest.mark.parametrize("kind", ["penalty", "constrained"])
def test_bound_is_tight_at_the_interior_point_multipliers(problems, name, kind):
    prob = problems[name]
    opt = _optimum(prob, kind)
    slp = _build(prob, kind)
    sol = solve_staged(slp, _options(slp, tol=1e-11, certify=False))
    mult = staged_multipliers(prob, slp, sol.lam)
    lb = _bound(prob, kind, mult)
    assert lb <= opt * (1 + 1e-12)
    assert (opt - lb) / opt <= 1e-8
    # perturbed multipliers (not dual feasible any more) still give a valid bound
    rng = np.random.default_rng(1)
    noisy = Multipliers(mult.force * (1 + 1e-3 * rng.standard_normal(mult.force.shape)),
                        mult.mutation, mult.limit, mult.mutation_limit)
    assert _bound(prob, kind, noisy) <= opt * (1 + 1e-12)


def test_force_bounds_are_what_makes_the_bound_tight_when_they_are_active(problems):
    """On the tight problem the optimum leans on the force bounds: charged at them the bound
    is tight; charging the same weights at the peak force instead leaves a clear gap."""
    prob = problems["tight"]
    opt = _optimum(prob, "penalty")
    slp = _build(prob, "penalty")
    sol = solve_staged(slp, _options(slp, tol=1e-11, certify=False))
    mult = staged_multipliers(prob, slp, sol.lam)
    assert mult.limit is not None and np.abs(mult.limit).max() > 1e-6  # active bound rows
    loose = Multipliers(mult.force + mult.limit, mult.mutation, None, mult.mutation_limit)
    assert (opt - _bound(prob, "penalty", mult)) / opt <= 1e-8
    assert (opt - _bound(prob, "penalty", loose)) / opt > 1e-4


@pytest.mark.parametrize("name", ["free", "limited"])
@pytest.mark.parametrize("kind", ["penalty", "constrained"])
def test_stage2_bound_is_below_the_capped_optimum(problems, name, kind):
    """Stage 2: the least sum of V_t with every V_t under a cap, bounded from any multipliers
    and tight at the IPM's multipliers of the capped LP."""
    prob = problems[name]
    V1 = _optimum(prob, kind)
    cap = V1 * 1.01
    opt = _optimum(prob, kind, stage=2, cap=cap)
    slp = _build(prob, kind, stage=2, cap=cap)
    sol = solve_staged(slp, _options(slp, tol=1e-11, certify=False))
    mult = staged_multipliers(prob, slp, sol.lam)
    lb = _bound(prob, kind, mult, cap=cap)
    assert lb <= opt * (1 + 1e-12)
    assert (opt - lb) / opt <= 1e-8
    rng = np.random.default_rng(2)
    T, n = prob.n_samples, prob.n_forces
    for _ in range(20):
        parts = [rng.standard_normal((T, n)) * 10.0 ** rng.uniform(-2, 2) for _ in range(4)]
        assert _bound(prob, kind, Multipliers(*parts), cap=cap) <= opt * (1 + 1e-12)


@pytest.mark.parametrize("tol", [1e-4, 1e-11])
def test_the_price_only_chooses_where_weights_are_charged(problems, tol):
    """With or without a price the bound is valid, on an early iterate and on a converged one;
    at the converged one both are tight."""
    from allocator.formulations.staged import staged_forces

    prob = problems["limited"]
    opt = _optimum(prob, "penalty")
    slp = _build(prob, "penalty")
    sol = solve_staged(slp, _options(slp, tol=tol, certify=False))
    mult = staged_multipliers(prob, slp, sol.lam)
    V = float(penalty_values(staged_forces(prob, slp, sol.y), W).max())
    priced = _bound(prob, "penalty", mult, price=V)
    plain = _bound(prob, "penalty", mult)
    assert max(priced, plain) <= opt * (1 + 1e-12)
    if tol < 1e-8:
        assert (opt - min(priced, plain)) / opt <= 1e-8


@pytest.mark.parametrize("kind", ["penalty", "constrained"])
def test_trajectory_stages_stop_on_their_certified_gap(problems, kind):
    """With the certified stop, each stage ends as soon as its certificate holds: stage 1 within
    gap_tol of the HiGHS optimum, no later than the IPM's own stopping test, and stage 2
    certified too."""
    prob = problems["limited"]
    K = _K[id(prob)]
    kw = dict(w=W, horizon="trajectory") if kind == "penalty" else dict(max_mutation=K)
    method = "penalty" if kind == "penalty" else "constrained"
    seq = Settings(parallel_stages=False)
    fast = allocate(prob, method, settings=seq, **kw)
    slow = allocate(prob, method, settings=Settings(parallel_stages=False,
                                                    ipm_certified_stop=False), **kw)
    opt = _optimum(prob, kind)
    assert fast.certificate.gap <= seq.gap_tol
    assert fast.certificate.bound <= opt * (1 + 1e-12) <= fast.V * (1 + 1e-12)
    assert (fast.V - opt) / opt <= seq.gap_tol
    assert fast.trajectory.stage1.iterations <= slow.trajectory.stage1.iterations
    assert fast.trajectory.stage2.gap <= seq.gap_tol
    # the stage-2 bound is below the least sum of V_t under the returned forces' own V
    V = float(penalty_values(fast.forces, fast.w).max())
    assert fast.trajectory.stage2.bound <= _optimum(prob, kind, stage=2, cap=V) * (1 + 1e-12)


@pytest.mark.parametrize("name", ["free", "limited"])
def test_purified_stage2_multipliers_are_valid_and_drop_the_inactive_complementarity(problems,
                                                                                    name):
    """Stage 2's multipliers kept on the rows an iterate calls active and projected there to
    dual feasibility: zero elsewhere, dual feasible to rounding, a bound below the HiGHS
    optimum of the capped stage 2, and, at the centred iterates of the IPM's last stretch
    (certificates 1e-10 to 1e-3), at most half the certified gap of the plain projection,
    because the inactive rows' share of the complementarity is gone."""
    from allocator.backends.banded_ipm import endgame, operators
    from allocator.formulations.staged import staged_forces, trajectory_dual_bound
    from allocator.stage import TrajectoryObjective, certified_gap

    prob = problems[name]
    obj = TrajectoryObjective("penalty", w=W)
    slp = build_penalty_trajectory(prob, W, stage=2, cap=None, cap_penalty=1000.0,
                                   stage2="weighted")
    options = _options(slp, tol=1e-9, certify=False, certificate_alone=False)
    op = operators.make_operator(slp, options)
    c, cg, e = np.asarray(slp.c, float), float(slp.c_glob), np.asarray(slp.e, float)
    iterates = []

    def record(y, s, lam):
        iterates.append((y, s, lam))
        return np.inf

    solve_staged(slp, options, certificate=record)
    compared = 0
    for y, s, lam in iterates:
        w = e - op.apply(y, s)
        pure = endgame.purified(op, lam, w, c, cg, 1e-2)
        assert pure.min() >= 0 and np.all(pure[lam <= 1e-2 * w] == 0)
        ry, rs = op.apply_t(pure)
        assert max(np.abs(ry + c).max(), abs(rs + cg)) <= 1e-9 * (1 + abs(cg))
        V_t = penalty_values(staged_forces(prob, slp, y), W)
        cap = float(V_t.max())
        lb = trajectory_dual_bound(prob, slp, pure, cap=cap, price=cap)
        assert lb <= _optimum(prob, "penalty", stage=2, cap=cap) * (1 + 1e-12)
        plain = certified_gap(prob, obj, slp, 2, y, endgame.projected(op, lam, c, cg), 1)
        if 1e-10 < plain <= 1e-3:
            compared += 1
            assert certified_gap(prob, obj, slp, 2, y, pure, 1) <= 0.5 * plain
    assert compared >= 3
