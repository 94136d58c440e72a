"""The solvers on inputs that are legitimate but hard: a spike in the wrench, the largest
penalty weight, equal bounds and passive legs, and problems too large for the machine."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import linprog

from allocator import AllocationProblem, MemoryLimitError, Settings, allocate
from allocator.api import W_MAX
from allocator.errors import InfeasibleError, InvalidProblemError
from allocator.formulations.sample import BIG, SampleLP
from allocator.resources import allocation_memory
from allocator.synthetic import synthetic_problem

STEP_SOLVERS = ("daqp", "highs", "clarabel")


def _spiked(factor: float, T: int = 80, n: int = 24) -> AllocationProblem:
    p = synthetic_problem(T, n, seed=0)
    b = p.b.copy()
    b[50] *= factor
    return AllocationProblem(p.J, b)


@pytest.mark.parametrize("factor", [1e2, 1e4, 1e-4])
@pytest.mark.parametrize("solver", STEP_SOLVERS)
def test_a_spike_in_one_sample_is_certified_on_every_per_sample_path(factor, solver):
    """One sample's wrench 1e4 times (or 1e-4 of) the others': each sample's LP is scaled on
    its own, so every sample is certified at the tolerance by every per-sample backend."""
    prob = _spiked(factor)
    for method, kw in (("minmax", {}), ("penalty", {"w": 500.0, "horizon": "step"})):
        res = allocate(prob, method, solver=solver, **kw)
        assert res.certificate.gap <= Settings().gap_tol
        assert np.all(res.info["sample_gaps"] <= Settings().gap_tol)
        resid = np.abs(np.einsum("tin,tn->ti", prob.J, res.forces) - prob.b).max(axis=1)
        assert np.all(resid <= 1e-7 * np.maximum(np.abs(prob.b).max(axis=1), 1.0))


def test_a_spike_is_certified_over_the_whole_trajectory_too():
    prob = _spiked(1e2)
    res = allocate(prob, "penalty", w=500.0, horizon="trajectory")
    assert res.certificate.gap <= Settings().gap_tol


def test_an_infeasible_sample_is_named_whatever_the_scale_of_the_others():
    """The error names the sample whose bounds fail (51), not one whose scale differs."""
    p = _spiked(1e2)
    lower = np.full(p.J.shape[::2], -1e9)
    upper = np.full(p.J.shape[::2], 1e9)
    upper[50] = lower[50] = 1.0  # every leg fixed at 1 N: J_t tau = b_t fails
    prob = AllocationProblem(p.J, p.b, lower=lower, upper=upper)
    for solver in STEP_SOLVERS:
        with pytest.raises(InfeasibleError, match="sample 51") as err:
            allocate(prob, "penalty", w=500.0, solver=solver)
        assert err.value.sample == 50


@pytest.mark.parametrize("horizon", ["step", "trajectory"])
def test_the_largest_accepted_penalty_weight_is_certified(paper_problem, horizon):
    """A value accepted is a value that solves: ``w = W_MAX`` is certified on the paper's
    machine on both horizons; above it the weight is refused."""
    prob = paper_problem("1x2")
    res = allocate(prob, "penalty", w=W_MAX, horizon=horizon)
    assert res.certificate.gap <= Settings().gap_tol
    with pytest.raises(InvalidProblemError, match="w"):
        allocate(prob, "penalty", w=2 * W_MAX, horizon=horizon)


@pytest.mark.parametrize("method, kw", [
    ("minmax", {"solver": "daqp"}), ("minmax", {"solver": "highs"}),
    ("minmax", {"solver": "clarabel"}),
    ("penalty", {"w": 50.0, "solver": "daqp"}),
    ("penalty", {"w": 50.0, "horizon": "trajectory"}),
    ("penalty", {"w": 50.0, "horizon": "trajectory", "solver": "highs"}),
    ("constrained", {"max_mutation": 100.0}),
])
def test_equal_bounds_are_infeasible_on_every_backend(method, kw):
    """Every leg fixed at the same force: no backend may fail otherwise than infeasible."""
    p = synthetic_problem(20, 24, seed=0)
    prob = AllocationProblem(p.J, p.b, lower=5.0, upper=5.0)
    with pytest.raises(InfeasibleError, match="sample 1"):
        allocate(prob, method, **kw)


@pytest.mark.parametrize("solver", STEP_SOLVERS)
def test_passive_legs_given_as_equal_bounds_carry_no_force(solver):
    """Two legs with ``lower = upper = 0`` (passive) on every sample: certified, zero force."""
    p = synthetic_problem(30, 24, seed=1)
    lower = np.full(24, -1e5)
    upper = np.full(24, 1e5)
    lower[[3, 7]] = upper[[3, 7]] = 0.0
    prob = AllocationProblem(p.J, p.b, lower=lower, upper=upper)
    res = allocate(prob, "penalty", w=100.0, solver=solver)
    assert res.certificate.gap <= Settings().gap_tol
    assert np.abs(res.forces[:, [3, 7]]).max() <= 1e-6 * prob.force_scale


def test_the_per_sample_bound_is_valid_for_any_multipliers():
    """Weak duality with the stationarity residual charged: for random multipliers (not dual
    feasible) the bound never exceeds the sample's optimum (HiGHS), at any weight."""
    rng = np.random.default_rng(5)
    n = 12
    for w in (0.0, 3.0, 1e4):
        lp = SampleLP.allocate(n, w)
        J = rng.standard_normal((6, n))
        prev = rng.standard_normal(n)
        lp.set_sample(J, rng.standard_normal(6), prev, np.full(n, -3.0), np.full(n, 3.0))
        opt = _optimum(lp)
        for _ in range(30):
            lam_r = rng.standard_normal(lp.A.shape[0]) * 10.0 ** rng.uniform(-3, 1)
            lam_z = rng.standard_normal(n + 2) * 10.0 ** rng.uniform(-3, 1)
            lam_r[6:] = np.where(lp.hi[6:] >= BIG, np.minimum(lam_r[6:], 0.0), lam_r[6:])
            lam_r[6:] = np.where(lp.lo[6:] <= -BIG, np.maximum(lam_r[6:], 0.0), lam_r[6:])
            assert lp.certified_bound(lam_z, lam_r, 2.0 * opt) <= opt * (1 + 1e-12)


def _optimum(lp: SampleLP) -> float:
    """``V*`` of the sample's LP by HiGHS (``(h + w u) / (1 + w)`` times ``1 + w``)."""
    up = np.flatnonzero(lp.hi[6:] < BIG) + 6
    dn = np.flatnonzero(lp.lo[6:] > -BIG) + 6
    A_ub = np.vstack([lp.A[up], -lp.A[dn]])
    b_ub = np.concatenate([lp.hi[up], -lp.lo[dn]])
    bounds = np.column_stack([np.where(lp.zlo > -BIG, lp.zlo, -np.inf),
                              np.where(lp.zhi < BIG, lp.zhi, np.inf)])
    res = linprog(lp.c, A_ub=A_ub, b_ub=b_ub, A_eq=lp.A[:6], b_eq=lp.lo[:6], bounds=bounds,
                  method="highs")
    assert res.status == 0
    return res.fun / lp.c[lp.n]


def test_a_solve_that_does_not_fit_is_refused_before_it_starts(paper_problem):
    """The estimate is checked against Settings.memory_limit before any large array: a
    trajectory solve of 2 x 2 under a 1 MB limit is refused, naming its estimate; the
    estimate grows like T n^2 for the trajectory solve and like n^2 for one sample's LP."""
    prob = paper_problem("2x2")
    tiny = Settings(memory_limit=1e6)
    with pytest.raises(MemoryLimitError, match="GB") as err:
        allocate(prob, "penalty", w=500.0, horizon="trajectory", settings=tiny)
    assert err.value.estimate > err.value.limit == 1e6
    assert allocate(prob, "penalty", w=500.0, settings=Settings(memory_limit=1e9)).H > 0
    small, big = synthetic_problem(50, 24, seed=0), synthetic_problem(50, 96, seed=0)
    longer = synthetic_problem(100, 24, seed=0)
    traj = [allocation_memory(p, "penalty", "trajectory") for p in (small, big, longer)]
    assert 8 < traj[1] / traj[0] < 32 and traj[2] / traj[0] == pytest.approx(2, rel=0.05)
    step = [allocation_memory(p, "minmax") for p in (small, big)]
    assert step[1] / step[0] > 8
    with pytest.raises(ValueError, match="memory_limit"):
        Settings(memory_limit=0)


def test_a_layout_or_trajectory_too_large_for_the_machine_is_refused():
    from dynamics import MCPM, inverse_dynamics, paper_model, paper_trajectory
    from dynamics.errors import ConfigError

    with pytest.raises(ConfigError, match="layout.*estimated"):
        MCPM(rows=10**6, cols=10**6)
    with pytest.raises(ConfigError, match="trajectory.*estimated"):
        inverse_dynamics(paper_model("1x2"), paper_trajectory(), memory_limit=1e5)


# ----------------------------------------------------------------------------- command line
def test_every_command_refuses_an_estimate_beyond_the_memory_limit(tmp_path, capfd):
    """``mcpm model`` of a layout that cannot fit, ``mcpm allocate`` whose inverse dynamics
    or solve exceeds ``--memory-limit``: exit 2, one line with the estimate, no file."""
    from _cli import one_error_line, run

    out = tmp_path / "f.csv"
    cases = [
        (["model", "--modules", "1000000x1000000"], "layout: .* needs an estimated"),
        (["allocate", "--modules", "2x2", "--method", "minmax", "--memory-limit", "0.001",
          "--out", str(out)], "memory: the inverse dynamics .* needs an estimated"),
        (["allocate", "--modules", "6x6", "--method", "penalty", "--w", "500", "--horizon",
          "trajectory", "--memory-limit", "1", "--out", str(out)],
         r"memory: the allocation \(penalty, trajectory horizon, 628 samples, 216 legs\) "
         r"needs an estimated [\d.]+ GB, more than the --memory-limit of 1 GB"),
    ]
    import re

    for argv, pattern in cases:
        code, stdout, err = run(argv, capfd)
        assert code == 2 and stdout == "", err
        assert re.search(pattern, one_error_line(err)), err
        assert not out.exists() and list(tmp_path.iterdir()) == []
    code, _, err = run(["allocate", "--method", "minmax", "--memory-limit", "0",
                        "--out", str(out)], capfd)
    assert code == 2 and "--memory-limit" in one_error_line(err)


def test_a_large_estimate_that_fits_is_stated_before_the_work(monkeypatch, capsys,
                                                              paper_problem):
    import argparse

    from allocator import resources
    from mcpm_cli import memory

    monkeypatch.setattr(resources, "allocation_memory", lambda *a, **k: 2.5e9)
    args = argparse.Namespace(memory_limit=10.0)
    kw = {"horizon": "trajectory", "w": 500.0}
    memory.allocation_settings(args, kw)
    assert kw["settings"].memory_limit == 10e9
    memory.check_allocation(args, paper_problem("1x2"), "penalty", kw)
    assert "needs an estimated 2.5 GB of memory" in capsys.readouterr().err
