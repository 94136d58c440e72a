"""The settings object (:class:`allocator.Settings`): validation, derived limits, and that it
reaches the solvers (a setting changes what they do)."""

from __future__ import annotations

import dataclasses
import inspect

import pytest

from allocator import InvalidProblemError, Settings, allocate
from allocator.backends.banded_ipm import solve_staged
from allocator.errors import NotOptimalError
from allocator.formulations.staged import build_penalty_trajectory
from allocator.result import Status
from allocator.synthetic import synthetic_problem


def test_settings_are_frozen_and_documented():
    s = Settings()
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.gap_tol = 1.0
    # every field has a default and a docstring line in the class body
    body = inspect.getsource(Settings)
    for f in dataclasses.fields(Settings):
        assert f.default is not dataclasses.MISSING
        tail = body.split(f"    {f.name}:", 1)[1]
        assert tail.split("\n", 2)[1].strip().startswith('"""'), f.name


@pytest.mark.parametrize("kw, match", [
    ({"gap_tol": 0.0}, "gap_tol"),
    ({"ipm_tol": -1.0}, "ipm_tol"),
    ({"ipm_max_iter": 0}, "ipm_max_iter"),
    ({"ipm_step_fraction": 1.0}, "ipm_step_fraction"),
    ({"kernels": "fortran"}, "kernels"),
    ({"ipm_retry_deltas": ()}, "ipm_retry_deltas"),
    ({"ipm_correctors": -1}, "ipm_correctors"),
    ({"ipm_fixed_global_iter": -1}, "ipm_fixed_global_iter must be an integer >= 0"),
    ({"ipm_fixed_global_iter": 2.5}, "ipm_fixed_global_iter"),
    ({"ipm_stage2_delta": 0.0}, "ipm_stage2_delta must be a number > 0"),
    ({"ipm_fixed_global_patience": -1}, "ipm_fixed_global_patience must be an integer >= 0"),
    ({"ipm_penalty_raise_factor": 1.0}, "ipm_penalty_raise_factor must be a number > 1"),
    ({"ipm_penalty_slack_tol": 0.0}, "ipm_penalty_slack_tol must be a number > 0"),
    ({"memory_limit": -5.0}, "memory_limit must be None or a number > 0"),
    ({"ipm_stage2_refine": 0}, "ipm_stage2_refine must be None or an integer >= 1"),
    ({"ipm_stage2_refine": 2.5}, "ipm_stage2_refine must be None or an integer >= 1"),
    ({"ipm_purify_ratios": 1e-2}, "ipm_purify_ratios must hold numbers > 0"),
    ({"ipm_purify_ratios": (1e-2, 0.0)}, "ipm_purify_ratios must hold numbers > 0"),
    ({"ipm_purify_ratios": (float("inf"),)}, "ipm_purify_ratios must hold numbers > 0"),
])
def test_invalid_settings_name_the_field(kw, match):
    with pytest.raises(ValueError, match=match):
        Settings(**kw)


def test_unknown_setting_is_a_type_error():
    with pytest.raises(TypeError):
        Settings(gap_tolerance=1e-6)


def test_allocate_rejects_a_non_settings_object():
    with pytest.raises(InvalidProblemError, match="settings"):
        allocate(synthetic_problem(5, 12), "minmax", settings={"gap_tol": 1e-6})


def test_derived_limits():
    s = Settings(ipm_max_iter=10, ipm_max_iter_samples=100, stage2_penalty=2.0,
                 stage2_penalty_samples=50)
    assert s.max_iter(99) == 10 and s.max_iter(1000) == 20
    assert s.stage2_weight(10) == 2.0 and s.stage2_weight(500) == 20.0


def test_iteration_limit_reaches_the_ipm():
    """``ipm_max_iter`` is the IPM's limit: too few iterations stop it short of optimal, and
    the trajectory solve then raises instead of returning uncertified forces."""
    problem = synthetic_problem(30, 12, seed=3)
    slp = build_penalty_trajectory(problem, 50.0)
    short = Settings(ipm_max_iter=3, ipm_max_iter_samples=10**9)
    sol = solve_staged(slp, short.ipm_options(slp.n_samples))
    assert sol.status == Status.MAX_ITER and sol.iterations == 3
    assert solve_staged(slp).status == Status.OPTIMAL
    with pytest.raises(NotOptimalError):
        allocate(problem, "penalty", w=50.0, horizon="trajectory", settings=short)


def test_gap_tolerance_reaches_the_certificate_check():
    """A gap tolerance below what the solver certifies turns the same solve into an error."""
    problem = synthetic_problem(20, 12, seed=4)
    a = allocate(problem, "penalty", w=30.0, horizon="trajectory", solver="clarabel")
    assert a.gap > 0
    with pytest.raises(NotOptimalError, match="gap"):
        allocate(problem, "penalty", w=30.0, horizon="trajectory", solver="clarabel",
                 settings=Settings(gap_tol=a.gap / 10, lp_tol=1e-9))
