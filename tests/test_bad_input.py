"""Every bad input gets one clear error naming the problem and the place."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from allocator import (
    AllocationProblem,
    InfeasibleError,
    InvalidProblemError,
    StepAllocator,
    allocate,
)
from allocator.synthetic import synthetic_problem
from dynamics import (
    ConfigError,
    PoseError,
    SingularityError,
    TrajectoryError,
    inverse_dynamics,
    model_from_dict,
    paper_model,
    paper_trajectory,
    read_trajectory_csv,
    sinusoidal_trajectory,
)


def test_nan_in_J_names_argument_and_index():
    prob = synthetic_problem(T=4, n=12)
    J = prob.J.copy()
    J[2, 3, 1] = np.nan
    with pytest.raises(InvalidProblemError,
                       match=r"J: NaN or inf at sample 3 \(index \(2, 3, 1\)\)"):
        AllocationProblem(J, prob.b)


@pytest.mark.parametrize("shape", [(4, 5, 12), (4, 6, 4)])
def test_wrong_J_shape(shape):
    with pytest.raises(InvalidProblemError, match="J: expected shape"):
        AllocationProblem(np.ones(shape), np.ones((4, 6)))


def test_wrong_b_shape():
    prob = synthetic_problem(T=4, n=12)
    with pytest.raises(InvalidProblemError, match=r"b: expected shape \(4, 6\)"):
        AllocationProblem(prob.J, prob.b[:3])


def test_negative_w_and_nonpositive_K():
    prob = synthetic_problem(T=4, n=12)
    with pytest.raises(InvalidProblemError, match="w: must be finite and >= 0"):
        allocate(prob, "penalty", w=-1.0)
    for K in (0.0, -3.0):
        with pytest.raises(InvalidProblemError, match="max_mutation: K must be > 0"):
            allocate(prob, "constrained", max_mutation=K)
    with pytest.raises(InvalidProblemError, match="w: must be finite"):
        StepAllocator(12, w=float("nan"))


def test_lower_above_upper_names_sample_and_leg():
    prob = synthetic_problem(T=4, n=12)
    lo = np.zeros((4, 12))
    lo[2, 5] = 10.0
    with pytest.raises(InvalidProblemError, match="sample 3, leg 6"):
        AllocationProblem(prob.J, prob.b, lower=lo, upper=5.0)


@pytest.mark.parametrize("horizon", ["step", "trajectory"])
def test_infeasible_bounds_name_first_sample_and_violation(horizon):
    prob0 = synthetic_problem(T=6, n=12, seed=1)
    mm = allocate(prob0, "minmax")
    cap = np.full((6, 12), np.inf)
    cap[3] = 0.8 * mm.H_t[3]  # sample 4 (index 3) cannot be served within +-cap
    prob = AllocationProblem(prob0.J, prob0.b, lower=-cap, upper=cap)
    with pytest.raises(InfeasibleError, match="first at sample 4,") as info:
        allocate(prob, "penalty", w=10.0, horizon=horizon)
    assert info.value.sample == 3
    # least violation: scaling the min-max forces down shows it is at most 0.2 H_3
    assert 0 < info.value.violation <= 0.2 * mm.H_t[3] + 1e-6


def test_infeasible_mutation_bound_is_reported():
    prob = synthetic_problem(T=6, n=12, seed=2)
    with pytest.raises(InfeasibleError, match="mutation"):
        allocate(prob, "constrained", max_mutation=1e-6)


def test_trajectory_nan_names_row_and_column(tmp_path):
    p = tmp_path / "t.csv"
    p.write_text("t,x,y,z,phi_x,phi_y,phi_z\n" + "\n".join(
        f"{0.1 * k},0,0,0.7776,0,0,{'nan' if k == 3 else 0}" for k in range(1, 7)))
    with pytest.raises(TrajectoryError, match=r"row 3, column 'phi_z'"):
        read_trajectory_csv(p)


def test_trajectory_bad_header_and_time(tmp_path):
    p = tmp_path / "t.csv"
    p.write_text("t,x,y\n0,0,0\n")
    with pytest.raises(TrajectoryError, match="header"):
        read_trajectory_csv(p)
    p.write_text("t,x,y,z,phi_x,phi_y,phi_z\n" + "\n".join(
        f"{t},0,0,0.7776,0,0,0" for t in (0.1, 0.2, 0.2, 0.3, 0.4)))
    with pytest.raises(TrajectoryError, match="row 3, column 't'.*strictly increasing"):
        read_trajectory_csv(p)


def test_unreachable_pose_names_sample_and_leg():
    traj = sinusoidal_trajectory(np.arange(5) * 0.1, [0, 0, 0.4, 0, 0, 0], 3.0,
                                 offset=[0, 0, 0.7776, 0, 0, 0])
    with pytest.raises(PoseError, match=r"sample (\d+): leg f1\d_\d .*outside the stroke") as info:
        inverse_dynamics(paper_model("1x2"), traj)
    assert info.value.sample > 0 and info.value.leg is not None
    assert f"sample {info.value.sample + 1}:" in str(info.value)  # messages count from 1
    assert paper_model("1x2").leg_labels[info.value.leg] in str(info.value)


def test_badly_conditioned_J_is_an_error():
    model = model_from_dict({"checks": {"max_condition": 1.5}})
    with pytest.raises(SingularityError, match="sample 1: J_t is singular or badly conditioned"):
        inverse_dynamics(model, paper_trajectory(n_samples=3))


@pytest.mark.parametrize("data, key", [
    ({"load": {"mass": -1.0}}, "load.mass"),
    ({"load": {"inertia": [1.0, 1.0, 5.0]}}, "load.inertia"),
    ({"platform": {"inertia": [[1, 0, 0], [0, -1, 0], [0, 0, 1]]}}, "platform.inertia"),
    ({"module": {"a": [[0, 0, 0]] * 5}}, "module.a"),
    ({"leg": {"l3": 1.0}}, "leg.l3"),
    ({"colour": "red"}, "colour"),
    ({"gravity": [0, -10]}, "gravity"),
    ({"layout": {"rows": 0}}, "layout.rows"),
    ({"leg": {"cylinder_mass": "heavy"}}, "leg.cylinder.mass"),
])
def test_config_errors_name_the_key(data, key):
    with pytest.raises(ConfigError) as info:
        model_from_dict(data)
    assert info.value.key == key
    assert str(info.value).startswith(key)


# ----------------------------------------------------------------------------- arrays
def test_all_zero_J_t_is_rejected_at_construction_naming_the_sample():
    prob = synthetic_problem(T=5, n=12)
    J = prob.J.copy()
    J[2] = 0.0
    with pytest.raises(InvalidProblemError, match=r"^J: all zero at sample 3"):
        AllocationProblem(J, prob.b)


def test_rank_deficient_J_t_is_rejected_at_construction_naming_the_sample():
    prob = synthetic_problem(T=5, n=12)
    J = prob.J.copy()
    J[3, 5] = J[3, 4]  # two equal rows: rank 5
    with pytest.raises(InvalidProblemError, match=r"^J: rank below 6 at sample 4"):
        AllocationProblem(J, prob.b)


@pytest.mark.parametrize("name", ["J", "b", "lower", "upper", "max_mutation", "t"])
def test_complex_input_is_rejected_without_a_warning(name):
    prob = synthetic_problem(T=4, n=12)
    args = {"J": prob.J, "b": prob.b, "lower": -1e4, "upper": 1e4, "max_mutation": 50.0,
            "t": np.arange(4.0)}
    args[name] = np.asarray(args[name]) + 0j
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(InvalidProblemError, match=rf"^{name}: complex values"):
            AllocationProblem(**args)


@pytest.mark.parametrize("convert", [lambda a: a.astype(str), lambda a: a.astype(object),
                                     lambda a: a > 0], ids=["strings", "objects", "booleans"])
def test_non_numeric_dtypes_are_rejected(convert):
    prob = synthetic_problem(T=4, n=12)
    with pytest.raises(InvalidProblemError, match=r"^J: expected real numbers, got values of "
                       "dtype"):
        AllocationProblem(convert(prob.J), prob.b)
    with pytest.raises(InvalidProblemError, match=r"^b: expected real numbers"):
        AllocationProblem(prob.J, convert(prob.b))
    with pytest.raises(InvalidProblemError, match=r"^lower: expected real numbers"):
        AllocationProblem(prob.J, prob.b, lower=convert(np.full(12, -10.0)))


def test_step_allocator_rejects_complex_samples():
    prob = synthetic_problem(T=2, n=12)
    with pytest.raises(InvalidProblemError, match="J_t: complex values"):
        StepAllocator(12).step(prob.J[0] + 0j, prob.b[0])


# ----------------------------------------------------------------------------- methods
def test_every_method_name_and_alias_is_listed():
    from allocator.api import ALIASES, METHODS

    prob = synthetic_problem(T=4, n=12)
    for bad in ("bogus", None, ["mp"]):
        with pytest.raises(InvalidProblemError) as info:
            allocate(prob, bad)
        for name in (*METHODS, *ALIASES):
            assert name in str(info.value)
            assert name in allocate.__doc__
    np.testing.assert_allclose(allocate(prob, "moore_penrose").forces,
                               allocate(prob, "mp").forces)


@pytest.mark.parametrize("method, kw, valid", [
    ("least_norm", {}, "svd"),
    ("mp", {}, "osqp"),
    ("minmax", {}, "daqp"),
    ("penalty", {"w": 5.0}, "highs"),
    ("penalty", {"w": 5.0, "horizon": "trajectory"}, "ipm"),
    ("constrained", {"max_mutation": 50.0}, "linprog"),
    ("family", {}, "CLARABEL"),
])
def test_unknown_solver_is_rejected_for_every_method(method, kw, valid):
    prob = synthetic_problem(T=4, n=12)
    with pytest.raises(InvalidProblemError, match=rf"^solver: unknown .*'bogus'.*{valid}"):
        allocate(prob, method, solver="bogus", **kw)


@pytest.mark.parametrize("method, kw, argument", [
    ("minmax", {"w": 3.0}, "w"),
    ("least_norm", {"w": 3.0}, "w"),
    ("constrained", {"w": 3.0, "max_mutation": 50.0}, "w"),
    ("minmax", {"horizon": "trajectory"}, "horizon"),
    ("mp", {"horizon": "trajectory"}, "horizon"),
    ("penalty", {"max_mutation": 5.0}, "max_mutation"),
    ("minmax", {"max_mutation": 5.0}, "max_mutation"),
    ("penalty", {"seed": 3}, "seed"),
    ("penalty", {"pso_options": object()}, "pso_options"),
    ("penalty", {"optimizer": "pso", "solver": "daqp"}, "solver"),
    ("penalty", {"optimizer": "pso", "seed": -1}, "seed"),
    ("penalty", {"w": 1e15}, "w"),
    ("constrained", {"max_mutation": 1e308}, "max_mutation"),
])
def test_an_argument_that_does_not_apply_is_an_error(method, kw, argument):
    prob = synthetic_problem(T=4, n=12)
    with pytest.raises(InvalidProblemError) as info:
        allocate(prob, method, **kw)
    assert info.value.argument == argument


def _infeasible_bounds():
    prob0 = synthetic_problem(T=6, n=12, seed=1)
    cap = np.full((6, 12), np.inf)
    cap[3] = 0.8 * allocate(prob0, "minmax").H_t[3]
    return AllocationProblem(prob0.J, prob0.b, lower=-cap, upper=cap)


@pytest.mark.parametrize("method", ["least_norm", "mp", "family"])
def test_least_norm_and_family_with_infeasible_bounds_raise_infeasible(method):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        with pytest.raises(InfeasibleError, match="first at sample 4,") as info:
            allocate(_infeasible_bounds(), method)
    assert info.value.sample == 3
    assert not caught, [str(c.message) for c in caught]


def test_least_norm_with_an_infeasible_mutation_bound_raises_infeasible_quietly():
    """OSQP reports the QP infeasible: an InfeasibleError, and neither its UserWarning (via
    qpsolvers) nor its PendingDeprecationWarning (raise_error) escapes."""
    prob0 = synthetic_problem(T=6, n=12, seed=2)
    prob = AllocationProblem(prob0.J, prob0.b, max_mutation=1e-6)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        with pytest.raises(InfeasibleError, match="mutation bound"):
            allocate(prob, "least_norm")
        allocate(AllocationProblem(prob0.J, prob0.b, lower=-1e5, upper=1e5), "least_norm")
    assert not caught, [str(c.message) for c in caught]


def test_step_horizon_infeasible_at_the_first_sample_names_sample_1():
    prob0 = synthetic_problem(T=4, n=12, seed=1)
    cap = np.full((4, 12), np.inf)
    cap[0] = 0.5 * allocate(prob0, "minmax").H_t[0]
    prob = AllocationProblem(prob0.J, prob0.b, lower=-cap, upper=cap)
    with pytest.raises(InfeasibleError, match="first at sample 1,") as info:
        allocate(prob, "minmax")
    assert info.value.sample == 0 and "sample 0" not in str(info.value)
