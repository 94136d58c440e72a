"""Every bad input gets one clear error naming the problem and the place."""

from __future__ import annotations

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
    with pytest.raises(InvalidProblemError, match=r"J: NaN or inf at index \(2, 3, 1\)"):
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
    with pytest.raises(InvalidProblemError, match="sample 2, leg 5"):
        AllocationProblem(prob.J, prob.b, lower=lo, upper=5.0)


@pytest.mark.parametrize("horizon", ["step", "trajectory"])
def test_infeasible_bounds_name_first_sample_and_violation(horizon):
    prob0 = synthetic_problem(T=6, n=12, seed=1)
    mm = allocate(prob0, "minmax")
    cap = np.full((6, 12), np.inf)
    cap[3] = 0.8 * mm.H_t[3]  # sample 3 cannot be served within +-cap
    prob = AllocationProblem(prob0.J, prob0.b, lower=-cap, upper=cap)
    with pytest.raises(InfeasibleError, match="first at sample 3") as info:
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
    with pytest.raises(PoseError, match=r"sample \d+: leg 1\d_\d .*outside the stroke") as info:
        inverse_dynamics(paper_model("1x2"), traj)
    assert info.value.sample > 0 and info.value.leg is not None


def test_badly_conditioned_J_is_an_error():
    model = model_from_dict({"checks": {"max_condition": 1.5}})
    with pytest.raises(SingularityError, match="sample 0: J_t is singular or badly conditioned"):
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
