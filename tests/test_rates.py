"""Per-sample values and rates (docs/conventions.md): ``w_rate`` and ``max_rate`` convert with
the problem's sample period, the result states both, and a resampled trajectory with the same
rates gives the same machine behaviour in N/s."""

from __future__ import annotations

import json

import numpy as np
import pytest
from _cli import one_error_line, run

from allocator import AllocationProblem, InvalidProblemError, allocate
from allocator.api import W_MAX
from allocator.problem import PERIOD_RTOL, uniform_sample_period
from dynamics import paper_trajectory

OMEGA = 0.1
"""Angular frequency of the paper's trajectory, Eq. (27) [rad/s]."""


@pytest.fixture(scope="module")
def rated(paper_dynamics):
    """``rated(layout, samples=None)``: the paper's problem with its times and sample
    period."""

    def make(layout: str, samples: int | None = None) -> AllocationProblem:
        dyn = paper_dynamics(layout, samples)
        return AllocationProblem(dyn.J, dyn.b, t=dyn.t,
                                 sample_period=uniform_sample_period(dyn.t))

    return make


def _head(problem: AllocationProblem, T: int = 120) -> AllocationProblem:
    """The first ``T`` samples (a short problem for exact comparisons)."""
    return AllocationProblem(problem.J[:T], problem.b[:T], t=problem.t[:T],
                             sample_period=problem.sample_period)


# ----------------------------------------------------------------------------- the period
def test_the_paper_trajectory_has_its_sample_period():
    assert uniform_sample_period(paper_trajectory().t) == pytest.approx(0.1, rel=1e-12)
    assert uniform_sample_period(paper_trajectory().resample(1256).t) == \
        pytest.approx(62.7 / 1255, rel=1e-12)


def test_non_uniform_times_have_no_sample_period():
    t = np.array([0.1, 0.2, 0.3, 0.45, 0.5, 0.6])
    with pytest.raises(InvalidProblemError, match="not uniformly sampled") as err:
        uniform_sample_period(t)
    assert err.value.argument == "t" and "sample 4" in str(err.value)
    with pytest.raises(InvalidProblemError, match="at least 2 samples"):
        uniform_sample_period([0.1])
    # a spacing within PERIOD_RTOL of the period is uniform (times read from a file)
    k = np.arange(1, 11)
    t = 0.1 * k + 0.1 * (0.2 * PERIOD_RTOL) * np.sin(k)  # spacings within 0.4 PERIOD_RTOL
    assert uniform_sample_period(t) == pytest.approx(0.1, rel=PERIOD_RTOL)


@pytest.mark.parametrize("value, message", [
    (0.0, "> 0"), (-0.1, "> 0"), (float("nan"), "> 0"), (float("inf"), "> 0"),
    ("0.1", "a number"), (True, "a number"), (np.array([0.1, 0.1]), "a number"),
])
def test_an_invalid_sample_period_is_refused(rated, value, message):
    p = rated("1x2")
    with pytest.raises(InvalidProblemError, match=message) as err:
        AllocationProblem(p.J[:5], p.b[:5], sample_period=value)
    assert err.value.argument == "sample_period"


def test_a_sample_period_that_disagrees_with_the_times_is_refused(rated):
    p = rated("1x2")
    with pytest.raises(InvalidProblemError, match="disagrees with the times") as err:
        AllocationProblem(p.J[:5], p.b[:5], t=p.t[:5], sample_period=0.05)
    assert err.value.argument == "sample_period"
    # without times the period is taken as given
    assert AllocationProblem(p.J[:5], p.b[:5], sample_period=0.05).sample_period == 0.05


# ----------------------------------------------------------------------------- conversion
def test_w_rate_is_w_per_second_exactly(rated):
    p = _head(rated("1x2"))
    dt = p.sample_period
    by_rate = allocate(p, "penalty", w_rate=50.0)
    by_w = allocate(p, "penalty", w=50.0 / dt)
    np.testing.assert_array_equal(by_rate.forces, by_w.forces)
    assert by_rate.w == 50.0 / dt and by_rate.w_rate == 50.0 and by_rate.sample_period == dt
    assert by_w.w_rate == pytest.approx(50.0, rel=1e-15)  # w * dt, stated for a given w too
    assert by_rate.mutation_rate == by_rate.U / dt


def test_max_rate_is_max_mutation_per_second_exactly(rated):
    p = _head(rated("1x2"), 60)
    dt = p.sample_period
    by_rate = allocate(p, "constrained", max_rate=60.0, progress=False)
    by_K = allocate(p, "constrained", max_mutation=60.0 * dt, progress=False)
    np.testing.assert_array_equal(by_rate.forces, by_K.forces)
    assert by_rate.max_mutation == 60.0 * dt and by_rate.max_rate == 60.0
    assert by_K.max_rate == pytest.approx(60.0, rel=1e-15)
    assert by_rate.trajectory.max_mutation == by_rate.max_mutation
    text = by_rate.summary()
    assert "max_rate 60 N/s" in text and "N per sample" in text and "N/s" in text


def test_without_a_sample_period_results_state_no_rate(rated):
    p = _head(rated("1x2"))
    bare = AllocationProblem(p.J, p.b)
    res = allocate(bare, "penalty", w=500.0)
    assert res.sample_period is None and res.w_rate is None and res.mutation_rate is None
    assert "N/s" not in res.summary()
    res = allocate(p, "minmax")
    assert res.w_rate is None and res.max_rate is None
    assert res.mutation_rate == pytest.approx(res.U / p.sample_period, rel=1e-15)


@pytest.mark.parametrize("method, kwargs, argument, message", [
    ("penalty", dict(w=500.0, w_rate=50.0), "w_rate", "not both"),
    ("penalty", dict(w=0.0, w_rate=50.0), "w_rate", "not both"),
    ("constrained", dict(max_mutation=3.0, max_rate=30.0), "max_rate", "not both"),
    ("minmax", dict(w_rate=50.0), "w_rate", "applies to method='penalty'"),
    ("penalty", dict(max_rate=30.0), "max_rate", "applies to method='constrained'"),
    ("penalty", dict(w_rate=-1.0), "w_rate", ">= 0"),
    ("penalty", dict(w_rate=float("nan")), "w_rate", ">= 0"),
    ("penalty", dict(w_rate=[50.0]), "w_rate", "a number"),
    ("penalty", dict(w_rate=W_MAX), "w_rate", "per sample, above"),
    ("constrained", dict(max_rate=0.0), "max_rate", "> 0"),
    ("constrained", dict(max_rate=float("inf")), "max_rate", "> 0"),
    ("constrained", dict(max_rate=1e300), "max_rate", "exceeds"),
    ("constrained", dict(), "max_mutation", "max_rate per second"),
])
def test_rate_errors_name_the_argument(rated, method, kwargs, argument, message):
    p = _head(rated("1x2"), 20)
    with pytest.raises(InvalidProblemError, match=message) as err:
        allocate(p, method, **kwargs)
    assert err.value.argument == argument


@pytest.mark.parametrize("method, kwargs, argument", [
    ("penalty", dict(w_rate=50.0), "w_rate"),
    ("constrained", dict(max_rate=30.0), "max_rate"),
])
def test_a_rate_needs_a_sample_period(rated, method, kwargs, argument):
    p = _head(rated("1x2"), 20)
    with pytest.raises(InvalidProblemError, match="sample_period") as err:
        allocate(AllocationProblem(p.J, p.b, t=p.t), method, **kwargs)
    assert err.value.argument == argument


# ----------------------------------------------------------------------------- resampling
# The allocation is a discretisation of a continuous-time problem: U_t / dt is the forward
# difference of the force history, the limit in max_t is taken on the grid, and the resampled
# dynamics come from cubic splines (error O(dt^4), negligible). A forward difference of a
# motion at angular frequency OMEGA differs from the derivative by a relative O(OMEGA dt / 2),
# so figures at the coarser grid (dt = 0.1 s) and a finer one agree to RTOL = OMEGA * 0.1 / 2
# = 5e-3. The same per-sample w at another rate is another trade-off: its U [N] halves with dt
# while its U / dt does not follow a fixed rule (docs/conventions.md).
RTOL = OMEGA * 0.1 / 2
SAMPLES = (628, 1256)


@pytest.fixture(scope="module")
def penalty_by_rate(rated):
    """2 x 2, trajectory horizon, ``w_rate = 50`` N per N/s (``w = 500`` at 628 samples,
    the issue's case), at each of :data:`SAMPLES`."""
    return {T: allocate(rated("2x2", None if T == 628 else T), "penalty", w_rate=50.0,
                        horizon="trajectory", progress=False) for T in SAMPLES}


def test_a_resampled_trajectory_with_the_same_w_rate_has_the_same_force_rate(penalty_by_rate):
    coarse, fine = (penalty_by_rate[T] for T in SAMPLES)
    assert coarse.w == pytest.approx(500.0, rel=1e-12)
    assert fine.w == pytest.approx(50.0 * 1255 / 62.7, rel=1e-12)
    # measured: 27.9007 N/s at 628 samples, 27.9130 N/s at 1256 samples
    assert fine.mutation_rate == pytest.approx(coarse.mutation_rate, rel=RTOL)
    assert fine.H == pytest.approx(coarse.H, rel=RTOL)
    # in N per sample the same behaviour is twice smaller on the twice finer grid
    assert fine.U == pytest.approx(coarse.U * fine.sample_period / coarse.sample_period,
                                   rel=RTOL)


def test_a_resampled_trajectory_with_the_same_max_rate_has_the_same_optimum(rated):
    res = {T: allocate(rated("2x2", None if T == 628 else T), "constrained", max_rate=60.0,
                       progress=False) for T in SAMPLES}
    coarse, fine = (res[T] for T in SAMPLES)
    for r in (coarse, fine):  # the bound binds: U / dt is max_rate
        assert r.max_mutation == pytest.approx(60.0 * r.sample_period, rel=1e-15)
        assert r.mutation_rate == pytest.approx(60.0, rel=1e-7)
    # measured: H = 786.9819 N at 628 samples, 786.9815 N at 1256 samples
    assert fine.H == pytest.approx(coarse.H, rel=RTOL)


# ----------------------------------------------------------------------------- command line
def test_cli_w_rate_is_w_per_second(tmp_path, capfd):
    dt = uniform_sample_period(paper_trajectory().t)
    a, b = tmp_path / "rate.csv", tmp_path / "w.csv"
    code, out, _ = run(["allocate", "--method", "penalty", "--w-rate", "50", "--out", str(a)],
                       capfd)
    assert code == 0
    assert "w_rate 50 N per N/s" in out and f"sample period {dt:.6g} s" in out
    assert "N per sample = " in out and " N/s" in out
    assert run(["allocate", "--method", "penalty", "--w", repr(50.0 / dt), "--quiet", "--out",
                str(b)], capfd)[0] == 0
    assert a.read_bytes() == b.read_bytes()


def test_cli_max_rate_states_both_values(tmp_path, capfd):
    code, out, _ = run(["allocate", "--method", "constrained", "--max-rate", "80",
                        "--out", str(tmp_path / "f.csv")], capfd)
    assert code == 0
    assert "K        8 N per sample = max_rate 80 N/s (sample period 0.1 s)" in out


def test_cli_search_w_with_max_rate_reports_rates(capfd):
    code, out, _ = run(["search-w", "--max-rate", "80", "--dw", "10", "--no-compare",
                        "--json"], capfd)
    assert code == 0
    d = json.loads(out)
    assert d["sample_period"] == pytest.approx(0.1, rel=1e-12)
    assert d["max_rate"] == 80.0 and d["max_mutation"] == pytest.approx(8.0, rel=1e-12)
    assert d["w_rate"] == pytest.approx(d["w"] * 0.1, rel=1e-12)
    assert d["U_rate"] == pytest.approx(d["U"] / 0.1, rel=1e-12) and d["U_rate"] <= 80.0
    assert d["U_constrained_rate"] is None


def _non_uniform(tmp_path):
    path = tmp_path / "t.csv"
    times = [0.1, 0.2, 0.3, 0.45, 0.5, 0.6, 0.7, 0.8]
    path.write_text("t,x,y,z,phi_x,phi_y,phi_z\n"
                    + "".join(f"{t},0,0,0.7776,0,0,0\n" for t in times))
    return path


@pytest.mark.parametrize("argv, option", [
    (["allocate", "--method", "penalty", "--w", "5", "--w-rate", "5"], "--w-rate"),
    (["allocate", "--method", "constrained", "--max-mutation", "3", "--max-rate", "30"],
     "--max-rate"),
    (["allocate", "--method", "minmax", "--w-rate", "5"], "--w-rate"),
    (["allocate", "--method", "mp", "--max-rate", "30"], "--max-rate"),
    (["allocate", "--method", "penalty", "--max-rate", "30"], "--max-rate"),
    (["allocate", "--method", "constrained", "--w-rate", "5"], "--w-rate"),
    (["allocate", "--method", "constrained"], "--max-rate"),
    (["allocate", "--method", "penalty", "--w-rate", "-5"], "--w-rate"),
    (["allocate", "--method", "penalty", "--w-rate", "nan"], "--w-rate"),
    (["allocate", "--method", "penalty", "--w-rate", "1e12"], "--w-rate"),
    (["allocate", "--method", "constrained", "--max-rate", "0"], "--max-rate"),
    (["allocate", "--method", "constrained", "--max-rate", "1e300"], "--max-rate"),
    (["allocate", "--method", "penalty", "--w-rate", "5", "--trajectory", "{nonuniform}"],
     "uniformly sampled"),
    (["allocate", "--method", "constrained", "--max-rate", "5", "--trajectory",
      "{nonuniform}"], "sample 4"),
    (["search-w", "--max-rate", "30", "--max-mutation", "3"], "--max-rate"),
    (["search-w", "--max-rate", "-30"], "--max-rate"),
    (["search-w"], "--max-rate"),
    (["search-w", "--max-rate", "30", "--trajectory", "{nonuniform}"], "uniformly sampled"),
])
def test_cli_bad_rates_are_bad_input(tmp_path, capfd, argv, option):
    argv = [a.format(nonuniform=_non_uniform(tmp_path)) for a in argv]
    out = tmp_path / "f.csv"
    extra = ["--out", str(out)] if argv[0] == "allocate" else []
    code, text, err = run([*argv, *extra], capfd)
    assert code == 2 and option in one_error_line(err) and text == ""
    assert not out.exists()


def test_cli_non_uniform_times_without_a_rate_still_allocate(tmp_path, capfd):
    code, out, _ = run(["allocate", "--method", "penalty", "--w", "5", "--trajectory",
                        str(_non_uniform(tmp_path)), "--out", str(tmp_path / "f.csv")], capfd)
    assert code == 0 and "N/s" not in out
