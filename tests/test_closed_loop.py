"""Closed-loop co-simulation (:mod:`dynamics.closed_loop`, :mod:`control`): physics checks.

MuJoCo integrates the machine; the checks are the physics of force control through lagging
actuators: with ideal actuators the motion depends only on the wrench, so every allocation
gives the same motion; with a lag the wrench error is the first-order response of each leg's
actuator to its own command, so a change inside the null space of ``J_t`` leaks into the
platform only through the spread of the lags; a wrong payload mass gives the steady error the
linearised loop predicts, which the integral term removes; a failed leg that is dropped and
reallocated lets the platform return, one that is not does not.

The runs are on the 2x2 machine along Eq. (27): its min-max allocation switches its active
set (a force jump of about 80 N) at t = 4.04 s.
"""

from __future__ import annotations

import dataclasses
import functools

import numpy as np
import pytest

from control.compare import failure_leg
from control.policies import make_policy, tick_weights
from dynamics import inverse_dynamics, paper_model, paper_trajectory
from dynamics.closed_loop import (
    Actuators,
    Controller,
    LegFailure,
    closed_loop,
    controller_gains,
    loop_spectral_radius,
    mass_matrix,
)
from dynamics.cosim import DivergenceError, _Path, linearisation
from dynamics.errors import CosimError
from dynamics.trajectory import Trajectory

pytestmark = pytest.mark.slow

LAYOUT = "2x2"
JUMP = 4.04  # [s] the min-max switch inside the runs
DURATION = 4.5  # [s] simulated from t = 0.1 s
BOUNDS = {"lower": -3000.0, "upper": 3000.0}


@functools.cache
def _model(payload: float = 1000.0):
    m = paper_model(LAYOUT)
    return dataclasses.replace(m, load=dataclasses.replace(m.load, mass=payload))


@functools.cache
def _run(method: str, tau: float = 5e-3, spread: float = 0.1, *, payload: float = 1000.0,
         integral: bool = True, failure: LegFailure | None = None,
         duration: float = DURATION):
    """A closed-loop run of the 1000 kg machine whose controller believes ``payload`` kg."""
    model = _model()
    pol = make_policy(method, model.n_legs, max_mutation=100.0, **BOUNDS)
    return closed_loop(model, paper_trajectory(), pol,
                       actuators=Actuators(time_constant=tau, spread=spread),
                       controller=Controller(integral=integral), failure=failure,
                       controller_model=_model(payload), duration=duration, keep_forces=True)


def _reference_J(result) -> np.ndarray:
    """``J_t`` (K, 6, n) at the reference pose of every tick, computed afresh."""
    path = _Path(paper_trajectory())
    return inverse_dynamics(_model(), Trajectory(result.t, *path(result.t)), check=False).J


# ------------------------------------------------------------------ ideal actuators
def test_ideal_actuators_every_method_gives_the_same_motion():
    # a 1 % payload error gives the controller a tracking error to correct (micrometres);
    # the allocations differ by hundreds of newtons in the null space, the motion must not
    runs = {m: _run(m, tau=0.0, spread=0.0, payload=990.0)
            for m in ("least_norm", "minmax", "penalty")}
    length = _model().moment_scale  # [m] weighs an angle against a displacement

    def pose(r):
        return np.hstack([r.pose_error[:, :3], length * r.pose_error[:, 3:]])

    ref = runs["least_norm"]
    track = np.abs(pose(ref)).max()
    assert track > 1e-6
    u = {m: r.forces for m, r in runs.items()}
    assert np.abs(u["minmax"] - u["least_norm"]).max() > 100.0  # really different forces
    for m, r in runs.items():
        assert np.abs(pose(r) - pose(ref)).max() < 1e-4 * track, m


# ------------------------------------------------------------------ lag: the wrench error
def _lag_recursion(result):
    """The delivered-minus-commanded forces of an exact first-order lag under a command held
    over each tick: ``g_k = a (g_(k-1) - du_k)``, ``a = exp(-h / tau)``, from the first
    tick's delivered force (``u`` the command, ``f`` the force at the tick's end)."""
    h = 1.0 / result.settings["controller"]["rate"]
    a = np.exp(-h / result.time_constants)
    u, f = result.forces, result.delivered
    g = np.empty_like(u)
    g[0] = f[0] - u[0]
    for k in range(1, u.shape[0]):
        g[k] = a * (g[k - 1] - (u[k] - u[k - 1]))
    return g


@pytest.mark.parametrize("spread", [0.0, 0.1])
def test_delivered_forces_follow_the_first_order_lag(spread):
    r = _run("penalty", spread=spread)
    g = _lag_recursion(r)
    # MuJoCo integrates the lag by RK4: (h / tau)^5 / 120 = 3e-6 of the difference per step
    assert np.abs((r.delivered - r.forces) - g).max() < 1e-4 * np.abs(g).max()
    J = _reference_J(r)
    # the recorded wrench error is J_t (f - u) at the reference pose
    np.testing.assert_allclose(r.wrench_error,
                               np.einsum("kin,kn->ki", J, r.delivered - r.forces), atol=1e-9)


@pytest.mark.parametrize("spread", [0.0, 0.1])
def test_wrench_error_is_the_first_order_lag_of_the_commands(spread):
    # smooth commands: J (f - u) = -sum_i c_i J_i du_i/dt, c_i = h a_i / (1 - a_i) = tau_i -
    # h/2 + O(h^2 / tau), the lag of a first-order filter behind a ramp held per tick
    r = _run("least_norm", spread=spread)
    h = 1e-3
    a = np.exp(-h / r.time_constants)
    c = h * a / (1 - a)
    J = _reference_J(r)
    rate = np.gradient(r.forces, h, axis=0)
    pred = -np.einsum("kin,kn->ki", J, c * rate)
    m = r.after(r.t[0] + 0.2)  # past the start's transient
    err = r.wrench_error[m] - pred[m]
    assert np.sqrt((err ** 2).mean()) < 0.02 * np.sqrt((pred[m] ** 2).mean())


def test_equal_lag_does_not_leak_null_space_changes():
    lag = {m: _run(m, spread=0.0) for m in ("least_norm", "minmax")}
    spread = {m: _run(m, spread=0.1) for m in ("least_norm", "minmax")}
    r = lag["minmax"]
    k = int(np.argmax(r.mutation[1:])) + 1  # the switch: a jump of tens of newtons
    assert abs(r.t[k] - JUMP) < 0.02 and r.mutation[k] > 20.0
    assert r.null_rate[k] > 1e3 * lag["least_norm"].null_rate[1:].max()
    # ... yet with equal lags the wrench error and the attitude error stay those of the
    # least-norm allocation (within 1 % of what the same jump costs with a 10 % spread)
    late = r.after(1.0)
    for name in ("wrench_error", "attitude_error"):
        def peak(run, name=name):
            return np.abs(getattr(run, name)[late]).max()

        excess_equal = peak(lag["minmax"]) - peak(lag["least_norm"])
        excess_spread = peak(spread["minmax"]) - peak(spread["least_norm"])
        assert excess_spread > 0
        assert excess_equal < 0.01 * excess_spread, name


def test_lag_spread_leaks_the_null_space_rate_into_the_attitude():
    spread = {m: _run(m, spread=0.1) for m in ("least_norm", "minmax", "penalty")}
    att = {m: r.summary()["attitude_error_max_urad"] for m, r in spread.items()}
    null = {m: r.summary()["null_rate_max_N_per_s"] for m, r in spread.items()}
    # the ordering of the null-space rates is the ordering of the attitude errors
    order = sorted(att, key=att.get)
    assert order == sorted(null, key=null.get)
    assert att["minmax"] > 20 * att["least_norm"]
    # the spike follows the switch, and its wrench is the spread's share of the jump
    r = spread["minmax"]
    k = int(np.argmax(r.mutation[1:])) + 1
    dev = r.time_constants - r.time_constants.mean()
    J = _reference_J(r)
    du = r.forces[k] - r.forces[k - 1]
    null_part = du - np.linalg.pinv(J[k]) @ (J[k] @ du)
    leak = np.abs(J[k] @ (dev / r.time_constants.mean() * null_part))[:3].max()
    assert leak > 1.0  # newtons: the spread of a null-space jump is a platform force
    peak = np.abs(r.wrench_error[k - 2:k + 30, :3]).max()
    assert 0.3 * leak < peak < 3.0 * leak


# ------------------------------------------------------------------ payload and integral
def test_wrong_payload_steady_error_and_the_integral_term():
    # ideal actuators: the payload is the only wrench the feedforward misses
    pd = _run("least_norm", tau=0.0, spread=0.0, payload=990.0, integral=False)
    pid = _run("least_norm", tau=0.0, spread=0.0, payload=990.0, integral=True)
    # quasi-static balance b_true - b_ctrl = (M kp - K) e, with K the stiffness of the
    # machine under fixed forces and M the controller's mass matrix (at the first sample)
    traj = paper_trajectory()
    model = _model()
    k = int(np.argmin(np.abs(pd.t - 3.0)))
    i = int(np.argmin(np.abs(traj.t - pd.t[k])))
    one = Trajectory(traj.t[i:i + 1], traj.q[i:i + 1], traj.qd[i:i + 1], traj.qdd[i:i + 1])
    db = (inverse_dynamics(model, one).b - inverse_dynamics(_model(990.0), one).b)[0]
    M = mass_matrix(_model(990.0), traj, 0)
    _, K = linearisation(model, traj, pd.forces[k], i)
    kp = controller_gains(Controller(integral=False))[0]
    e_pred = np.linalg.solve(M * kp - K, db)
    np.testing.assert_allclose(pd.pose_error[k], e_pred, rtol=0.02,
                               atol=0.02 * np.abs(e_pred).max())
    late = pid.after(3.0)
    assert np.abs(pid.pose_error[late]).max() < 1e-3 * np.abs(e_pred).max()


# ------------------------------------------------------------------ failure
def test_failed_leg_with_reallocation_returns_without_it_does_not():
    model = _model()
    t_fail = 2.0
    leg = failure_leg(model, paper_trajectory(), t_fail)
    intact = _run("penalty", integral=False)
    runs = {re: _run("penalty", integral=False, failure=LegFailure(leg, t_fail,
                                                                    reallocate=re))
            for re in (True, False)}
    lost = abs(intact.forces[int(np.argmin(np.abs(intact.t - t_fail))), leg])
    # bound: the lost force on the moving mass, unopposed for the detection delay plus the
    # loop's response time 3 / omega (a free-fall estimate)
    mass = model.load.mass + model.platform.mass
    t_react = 0.01 + 3.0 / (2 * np.pi * 10.0)
    bound = 0.5 * lost / mass * t_react ** 2
    s = {re: r.summary(intact)["failure"] for re, r in runs.items()}
    assert s[True]["peak_position_error_um"] * 1e-6 < bound
    assert s[True]["return_time_s"] is not None and s[True]["return_time_s"] < 1.0
    assert s[False]["return_time_s"] is None
    # without reallocation a PD loop holds the steady error of the missing leg's wrench
    late = runs[False].after(t_fail + 1.0)
    assert runs[False].position_error[late].min() > 100 * intact.position_error.max()


# ------------------------------------------------------------------ settings and inputs
def test_spectral_radius_separates_stable_from_unstable_gains():
    model = _model()
    traj = paper_trajectory()
    M = mass_matrix(model, traj, 0)
    tau0 = inverse_dynamics(model, traj).least_norm()[0]
    _, K = linearisation(model, traj, tau0, 0)
    assert loop_spectral_radius(M, K, Controller(), 5e-3) < 1.0
    assert loop_spectral_radius(M, K, Controller(bandwidth=80.0), 5e-3) > 1.0
    with pytest.raises(CosimError, match="unstable"):
        closed_loop(model, traj, make_policy("least_norm", model.n_legs),
                    controller=Controller(bandwidth=80.0), duration=0.1)


@pytest.mark.parametrize("kw, match", [
    ({"failure": LegFailure(24, 1.0)}, "leg 24 is out of range"),
    ({"failure": LegFailure(3, 99.0)}, "failure time 99"),
    ({"controller": Controller(rate=1500.0)}, "whole number of physics steps"),
])
def test_bad_settings_are_named(kw, match):
    model = _model()
    with pytest.raises(CosimError, match=match):
        closed_loop(model, paper_trajectory(), make_policy("least_norm", model.n_legs),
                    duration=1.0, **kw)


def test_a_failing_allocator_stops_the_run_with_its_report():
    model = _model()

    class Broken:
        name = "broken"

        def __call__(self, k, t, J, w, out):
            if k == 5:
                raise RuntimeError("no allocation")
            out[:] = np.linalg.pinv(J) @ w

        def drop(self, leg):
            pass

    with pytest.raises(DivergenceError, match="allocator failed") as info:
        closed_loop(model, paper_trajectory(), Broken(), duration=0.1)
    assert info.value.result.t.size == 5


def test_tick_weights_keep_the_rates():
    w_h, k_h = tick_weights(500.0, 100.0, 0.1, 1e-3)
    assert w_h == pytest.approx(5e4) and k_h == pytest.approx(1.0)
    # the same penalty per second and the same bound per second
    assert w_h * 1e-3 == pytest.approx(500.0 * 0.1) and k_h / 1e-3 == pytest.approx(100 / 0.1)


def test_force_noise_is_seeded_and_force_limits_clamp():
    model = paper_model("1x2")
    traj = paper_trajectory()

    def run(**act):
        return closed_loop(model, traj, make_policy("least_norm", model.n_legs),
                           actuators=Actuators(**act), duration=0.3, keep_forces=True)

    quiet, a, b, c = run(), run(noise=5.0, seed=1), run(noise=5.0, seed=1), run(noise=5.0,
                                                                                 seed=2)
    np.testing.assert_array_equal(a.pose_error, b.pose_error)
    assert not np.array_equal(a.pose_error, c.pose_error)
    assert a.position_error.max() > 10 * quiet.position_error.max()
    # a limit below the largest force the legs need: the delivered forces stop at it
    need = np.abs(quiet.forces).max()
    limited = run(lower=-0.9 * need, upper=0.9 * need)
    assert np.abs(limited.delivered).max() <= 0.9 * need * (1 + 1e-12)
    assert np.isclose(np.abs(limited.delivered).max(), 0.9 * need)


def test_a_mutation_bound_the_loop_cannot_meet_is_relaxed_and_counted():
    # after a failure the controller asks for more change per tick than K_h = 1 N allows:
    # those ticks are solved as min-max, counted, and the platform returns
    leg = failure_leg(_model(), paper_trajectory(), 2.0)
    intact = _run("mutation")
    r = _run("mutation", failure=LegFailure(leg, 2.0))
    assert intact.policy_stats == {"fallbacks": 0, "relaxed": 0}
    assert r.policy_stats["relaxed"] > 0 and r.policy_stats["fallbacks"] == 0
    assert r.stopped is None and r.t.size == intact.t.size
    assert r.summary(intact)["failure"]["return_time_s"] < 1.0


def test_plan_policy_follows_the_plan_and_adds_the_least_change():
    from scipy.interpolate import CubicSpline

    from dynamics.closed_loop import PlanPolicy

    traj = paper_trajectory()
    dyn = inverse_dynamics(paper_model("1x2"), traj)
    plan = dyn.least_norm() + np.sin(traj.t)[:, None]  # any smooth plan
    pol, ref = PlanPolicy(traj.t, plan), CubicSpline(traj.t, plan, axis=0)
    rng = np.random.default_rng(3)
    out = np.empty(12)
    for t in rng.uniform(traj.t[0], traj.t[-1], 50):
        np.testing.assert_allclose(pol.plan(t), ref(t), rtol=1e-12, atol=1e-9)
        J = dyn.J[int(np.argmin(np.abs(traj.t - t)))]
        w = J @ ref(t) + rng.normal(size=6)
        pol(0, t, J, w, out)
        np.testing.assert_allclose(J @ out, w, atol=1e-9)
        dev = out - ref(t)
        np.testing.assert_allclose(dev, np.linalg.pinv(J) @ (J @ dev), atol=1e-9)  # row space
