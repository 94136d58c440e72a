"""Shared fixtures: the paper's machines and trajectory, computed once per test session."""

from __future__ import annotations

import functools

import pytest

from allocator import AllocationProblem


@functools.cache
def _paper_dynamics(layout: str, samples: int | None):
    from dynamics import inverse_dynamics, paper_model, paper_trajectory

    traj = paper_trajectory()
    if samples is not None:
        traj = traj.resample(samples)
    return inverse_dynamics(paper_model(layout), traj)


@pytest.fixture(scope="session")
def paper_dynamics():
    """``paper_dynamics(layout, samples=None)``: inverse dynamics of the paper's machine on
    Eq. (27) (628 samples, or resampled), cached for the session. Read only."""
    return _paper_dynamics


@pytest.fixture(scope="session")
def paper_problem(paper_dynamics):
    """``paper_problem(layout, samples=None, **limits)``: the :class:`AllocationProblem` of
    :func:`paper_dynamics`."""

    def make(layout: str, samples: int | None = None, **limits) -> AllocationProblem:
        dyn = paper_dynamics(layout, samples)
        return AllocationProblem(dyn.J, dyn.b, **limits)

    return make
