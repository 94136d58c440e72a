"""The static table of general LP backends and the compiled kernels' cache marker."""

from __future__ import annotations

import importlib.util

import numpy as np
import pytest

from allocator.backends import available_lp_backends, register_lp_backend, registry, solve_lp
from allocator.backends.banded_ipm import compiled, kernels_cached, solve_staged
from allocator.errors import InvalidProblemError
from allocator.formulations.staged import build_penalty_trajectory
from allocator.synthetic import synthetic_problem


def _lp():
    return build_penalty_trajectory(synthetic_problem(8, 8, seed=2), 10.0).to_linear_program()


def test_builtin_backends_solve_the_same_lp_to_the_same_optimum():
    lp = _lp()
    names = available_lp_backends()
    assert {"clarabel", "highs", "linprog"} <= set(names)
    objs = [solve_lp(lp, name, tol=1e-9).objective for name in ("clarabel", "highs", "linprog")]
    assert max(objs) - min(objs) <= 1e-6 * max(abs(o) for o in objs)


def test_unknown_backend_names_the_available_ones():
    with pytest.raises(InvalidProblemError, match="unknown LP backend 'cplex'.*highs"):
        solve_lp(_lp(), "cplex")


def test_a_backend_whose_package_is_missing_is_not_available(monkeypatch):
    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec",
                        lambda name, *a: None if name == "highspy" else real(name, *a))
    assert "highs" not in available_lp_backends()
    with pytest.raises(InvalidProblemError, match="needs the package 'highspy'"):
        solve_lp(_lp(), "highs")


def test_a_registered_backend_is_called_and_listed(monkeypatch):
    monkeypatch.setattr(registry, "_REGISTERED", {})
    seen = []

    def mine(lp, tol):
        seen.append(tol)
        return solve_lp(lp, "highs", tol)

    register_lp_backend("mine", mine)
    assert "mine" in available_lp_backends()
    solve_lp(_lp(), "mine", tol=1e-8)
    assert seen == [1e-8]


@pytest.mark.skipif(not compiled.AVAILABLE, reason="needs numba")
def test_the_cache_marker_is_written_by_a_compiled_solve(tmp_path, monkeypatch):
    """In a fresh cache directory the kernels count as not cached until a solve has run
    them; a solve with the numpy kernels does not vouch for them."""
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path))
    assert not kernels_cached()
    slp = build_penalty_trajectory(synthetic_problem(6, 8, seed=1), 10.0)
    from allocator.settings import Settings

    solve_staged(slp, Settings(kernels="numpy").ipm_options(slp.n_samples))
    assert not kernels_cached()
    sol = solve_staged(slp)
    assert np.isfinite(sol.objective)
    assert kernels_cached()
    assert [p.name.startswith("mcpm-kernels-") for p in tmp_path.iterdir()] == [True]
