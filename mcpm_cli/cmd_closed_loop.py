"""``mcpm cosim --closed-loop``: the allocator inside the machine's controller, in MuJoCo.

Every leg is force-driven through a first-order actuator (``--lag``, ``--lag-spread``,
``--force-noise``, ``--force-limit``); a feedforward plus PID controller (``--bandwidth``,
``--control-rate``, ``--no-integral``) commands a platform wrench at every tick, and the
allocation method turns it into leg forces:

* ``--method least_norm`` (or ``mp``), ``minmax``, ``penalty`` (the paper's step, the default),
  ``constrained --max-mutation K`` (the step with a mutation bound): allocated at every tick;
* ``--method penalty --horizon trajectory``, or ``--forces FILE`` (a plan from
  ``mcpm allocate``): the plan as feedforward, the rest of the wrench allocated online by the
  least change from it.

``--fail-leg LEG --fail-time S`` lets a leg fail (its force goes to zero); after
``--detection-delay`` the allocator drops it and reallocates (``--no-reallocate``: never). The
intact run is simulated as well, for the time to return. ``--compare`` runs every method under
every actuator condition instead (the comparison table). Writes ``closed_loop.csv``,
``closed_loop.json`` and two figures (or the comparison's files) into ``--out DIR``.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from .common import (
    UsageError,
    check_output_dir,
    error,
    input_files,
    leg_array,
    leg_index,
    option_type,
)

__all__ = ["add_closed_loop_arguments", "run_closed_loop", "CLOSED_LOOP_OPTIONS"]

CLOSED_LOOP_OPTIONS = {
    "control_rate": "--control-rate", "bandwidth": "--bandwidth", "no_integral": "--no-integral",
    "lag": "--lag", "lag_spread": "--lag-spread", "actuator_seed": "--actuator-seed",
    "force_noise": "--force-noise", "force_limit": "--force-limit", "fail_leg": "--fail-leg",
    "fail_time": "--fail-time", "detection_delay": "--detection-delay",
    "no_reallocate": "--no-reallocate", "duration": "--duration", "compare": "--compare",
    "lower": "--lower", "upper": "--upper",
}
"""The options that apply only with ``--closed-loop`` (attribute -> flag)."""


def add_closed_loop_arguments(parser) -> None:
    """The ``--closed-loop`` option group of ``mcpm cosim`` (every option defaults to
    ``None``/``False``: "not given")."""
    g = parser.add_argument_group("closed loop (--closed-loop)")
    g.add_argument("--closed-loop", action="store_true", help="every leg force-driven under "
                   "pose feedback, the allocator called at every control tick")
    g.add_argument("--control-rate", type=option_type("--control-rate"), metavar="HZ",
                   help="control rate [Hz] (default 1000); a whole number of --timestep")
    g.add_argument("--bandwidth", type=option_type("--bandwidth"), metavar="HZ",
                   help="closed-loop bandwidth [Hz] (default 10)")
    g.add_argument("--no-integral", action="store_true", help="PD only (no integral term)")
    g.add_argument("--lag", type=option_type("--lag"), metavar="S",
                   help="actuator time constant [s] (default 0.005; 0: ideal actuators)")
    g.add_argument("--lag-spread", type=option_type("--lag-spread"),
                   metavar="F", help="relative per-leg spread of the lag, uniform in +-F "
                   "(default 0.1)")
    g.add_argument("--actuator-seed", type=option_type("--actuator-seed"), metavar="S",
                   help="seed of the spread and the noise (default 0)")
    g.add_argument("--force-noise", type=option_type("--force-noise"), metavar="N",
                   help="standard deviation of a white force noise per tick [N] (default 0)")
    g.add_argument("--force-limit", type=option_type("--force-limit"), metavar="N",
                   help="actuators deliver at most +-N [N] (default: no limit)")
    g.add_argument("--lower", metavar="N", help="allocator's lower force bound [N] (a value "
                   "or one per leg; default none)")
    g.add_argument("--upper", metavar="N", help="allocator's upper force bound [N]")
    g.add_argument("--fail-leg", metavar="LEG", help="leg that fails: its label (f11_1) or "
                   "index from 0")
    g.add_argument("--fail-time", type=option_type("--fail-time"), metavar="S",
                   help="when it fails [s] (trajectory time; default halfway)")
    g.add_argument("--detection-delay", type=option_type("--detection-delay"), metavar="S",
                   help="delay before the allocator drops the failed leg [s] (default 0.01)")
    g.add_argument("--no-reallocate", action="store_true",
                   help="never drop the failed leg")
    g.add_argument("--duration", type=option_type("--duration"), metavar="S",
                   help="simulate this long from the first sample [s] (default: all)")
    g.add_argument("--compare", action="store_true", help="every method under every "
                   "actuator condition (ideal, lag, lag with spread, a leg failure), and a "
                   "spread sweep")


def check_closed_loop_options(args) -> None:
    """Raise :class:`UsageError` for a closed-loop option without ``--closed-loop`` or an
    option that does not apply with it."""
    given = [flag for name, flag in CLOSED_LOOP_OPTIONS.items()
             if getattr(args, name, None) not in (None, False)]
    if not args.closed_loop:
        if given:
            raise UsageError(f"{', '.join(given)} appl{'ies' if len(given) == 1 else 'y'} to "
                             "--closed-loop")
        return
    for name, flag in (("open_loop", "--open-loop"), ("motion_module", "--motion-module"),
                       ("drift", "--drift")):
        if getattr(args, name, None) not in (None, False):
            raise UsageError(f"{flag} does not apply to --closed-loop (every leg is "
                             "force-driven)")
    for name in ("optimizer", "seed", "particles", "iterations"):
        if getattr(args, name, None) is not None:
            raise UsageError(f"--{name} does not apply to --closed-loop (the allocation in "
                             "the loop is exact)")
    fail_only = [f for n, f in (("fail_time", "--fail-time"),
                                ("detection_delay", "--detection-delay"),
                                ("no_reallocate", "--no-reallocate"))
                 if getattr(args, n) not in (None, False)]
    if fail_only and args.fail_leg is None and not args.compare:
        raise UsageError(f"{', '.join(fail_only)} need{'s' if len(fail_only) == 1 else ''} "
                         "--fail-leg")
    if args.compare:
        for name in ("forces", "method", "w", "horizon", "max_mutation", "solver", "gap"):
            if getattr(args, name, None) is not None:
                raise UsageError(f"--{name.replace('_', '-')} does not apply to --compare "
                                 "(it runs every method)")
        if args.no_reallocate:
            raise UsageError("--no-reallocate does not apply to --compare")
    from control.report import COMPARE_FILES
    from dynamics.closed_loop_report import CLOSED_LOOP_FILES

    check_output_dir(args.out, files=COMPARE_FILES if args.compare else CLOSED_LOOP_FILES,
                     inputs=input_files(args))


def _settings(args, traj):
    """Actuators, controller, physics settings and the run's span from the options."""
    from dynamics.closed_loop import Actuators, Controller
    from dynamics.cosim import CosimSettings

    controller = Controller(bandwidth=10.0 if args.bandwidth is None else args.bandwidth,
                            rate=1000.0 if args.control_rate is None else args.control_rate,
                            integral=not args.no_integral)
    h, dt = controller.period, args.timestep
    if abs(round(h / dt) * dt - h) > 1e-9 * h or round(h / dt) < 1:
        raise UsageError(f"--control-rate {controller.rate:g}: its period {h:g} s must be a "
                         f"whole number of --timestep {dt:g} s")
    limit = args.force_limit
    actuators = Actuators(time_constant=5e-3 if args.lag is None else args.lag,
                          spread=0.1 if args.lag_spread is None else args.lag_spread,
                          seed=0 if args.actuator_seed is None else args.actuator_seed,
                          noise=0.0 if args.force_noise is None else args.force_noise,
                          lower=None if limit is None else -limit,
                          upper=None if limit is None else limit)
    span = float(traj.t[-1] - traj.t[0])
    if args.duration is not None:
        if args.duration > span:
            raise UsageError(f"--duration {args.duration:g}: longer than the trajectory "
                             f"({span:g} s)")
        span = args.duration
    return actuators, controller, CosimSettings(timestep=dt), span


def _plan_rate_check(controller, t) -> None:
    rate = 1.0 / float(np.median(np.diff(t)))
    if controller.rate < rate * (1 - 1e-9):
        raise UsageError(f"--control-rate {controller.rate:g} Hz is below the sample rate of "
                         f"the plan ({rate:g} Hz)")


def _policy(args, model, traj, problem, controller, bounds):
    """``(policy, description)`` from the allocation options."""
    from allocator import InvalidProblemError, allocate
    from control.policies import make_policy

    from .common import allocation_kwargs, option_usage

    dt = float(np.median(np.diff(traj.t)))
    common = {"sample_period": dt, "control_period": controller.period, **bounds}
    if args.forces:
        from dynamics.forcefile import read_force_csv

        forces = read_force_csv(args.forces, model.leg_labels, traj.t)
        _plan_rate_check(controller, traj.t)
        return make_policy("plan", model.n_legs, plan=(traj.t, forces), **common), \
            f"plan from {args.forces}, least change online"
    method = args.method or "penalty"
    kw = allocation_kwargs(args, method, w_default=500.0)
    canonical = "least_norm" if method in ("mp", "least_norm") else method
    if canonical == "penalty" and kw["horizon"] == "trajectory":
        _plan_rate_check(controller, traj.t)
        try:
            res = allocate(problem, "penalty", **kw)
        except InvalidProblemError as err:
            raise option_usage(err) from err
        return make_policy("plan", model.n_legs, plan=(traj.t, res.forces), **common), \
            f"plan: penalty, w = {kw['w']:g}, horizon trajectory; least change online"
    if canonical == "constrained":
        if "max_mutation" not in kw:
            raise UsageError("--closed-loop with --method constrained needs --max-mutation "
                             "K (per sample)")
        return make_policy("mutation", model.n_legs, max_mutation=kw["max_mutation"],
                           backend=kw.get("solver"), **common), \
            f"step with a mutation bound K = {kw['max_mutation']:g} N per sample"
    if canonical == "penalty":
        return make_policy("penalty", model.n_legs, w=kw["w"], backend=kw.get("solver"),
                           **common), f"penalty step, w = {kw['w']:g} per sample"
    if canonical == "minmax":
        return make_policy("minmax", model.n_legs, backend=kw.get("solver"), **common), \
            "min-max"
    return make_policy("least_norm", model.n_legs, **common), "least norm"


def run_closed_loop(args) -> int:
    """The ``--closed-loop`` branch of ``mcpm cosim``."""
    from dynamics import paper_trajectory, read_trajectory_csv
    from dynamics.closed_loop import LegFailure, closed_loop
    from dynamics.closed_loop_report import write_closed_loop
    from dynamics.cosim import DivergenceError

    from .common import build_model, build_problem

    check_closed_loop_options(args)
    model = build_model(args)
    traj = read_trajectory_csv(args.trajectory) if args.trajectory else paper_trajectory()
    actuators, controller, settings, span = _settings(args, traj)
    n = model.n_legs
    lower, upper = leg_array(args.lower, n, "lower"), leg_array(args.upper, n, "upper")
    bounds = {"lower": -np.inf if lower is None else lower,
              "upper": np.inf if upper is None else upper}
    leg = None if args.fail_leg is None else leg_index(model, args.fail_leg, "--fail-leg")
    t_fail = traj.t[0] + 0.5 * span if args.fail_time is None else args.fail_time
    if (leg is not None or args.compare) and not traj.t[0] <= t_fail < traj.t[0] + span:
        raise UsageError(f"--fail-time {t_fail:g}: outside the run ({traj.t[0]:g} to "
                         f"{traj.t[0] + span:g} s)")
    out = Path(args.out)
    if args.compare:
        return _compare(args, model, traj, actuators, controller, settings, span, leg, t_fail,
                        bounds, out)
    problem = build_problem(args)[0] if (args.method == "penalty" and
                                         args.horizon == "trajectory") else None
    policy, source = _policy(args, model, traj, problem, controller, bounds)
    failure = None if leg is None else LegFailure(
        leg, float(t_fail), 0.01 if args.detection_delay is None else args.detection_delay,
        reallocate=not args.no_reallocate)
    progress = _progress(int(span * controller.rate) * (1 if failure is None else 2))

    def run(fail, pol):
        try:
            return closed_loop(model, traj, pol, actuators=actuators, controller=controller,
                               failure=fail, settings=settings, duration=span,
                               progress=progress)
        except DivergenceError as err:
            return err.result

    try:
        reference = None
        if failure is not None:
            reference = run(None, policy)
            policy, _ = _policy(args, model, traj, problem, controller, bounds)
        res = run(failure, policy)
    finally:
        progress.close()
    write_closed_loop(res, out, source, reference=reference)
    s = res.summary(reference)
    print(f"policy   {source}")
    if res.stopped:
        print(f"stopped  {res.stopped} ({res.t.size} ticks)")
    else:
        print(f"run      {s['ticks']} ticks at {controller.rate:g} Hz, {span:.1f} s simulated "
              f"in {res.wall_time:.1f} s")
        print(f"pose     after the first second: max {s['position_error_max_um']:.4g} µm, "
              f"{s['attitude_error_max_urad']:.4g} µrad (RMS {s['position_error_rms_um']:.3g} "
              f"µm, {s['attitude_error_rms_urad']:.3g} µrad)")
        print(f"forces   max change per tick {s['mutation_max_N']:.3g} N, null-space rate max "
              f"{s['null_rate_max_N_per_s']:.3g} N/s (RMS {s['null_rate_rms_N_per_s']:.3g})")
        print(f"latency  allocator median {s['latency_median_us']:.1f} µs, p99 "
              f"{s['latency_p99_us']:.1f} µs, max {s['latency_max_us']:.1f} µs")
        st = s.get("policy_stats", {})
        if st.get("fallbacks") or st.get("relaxed"):
            print(f"ticks    {st.get('fallbacks', 0)} solved by the fallback backend, "
                  f"{st.get('relaxed', 0)} without the mutation bound (it could not be met)")
        if failure is not None:
            f = s["failure"]
            back = ("never" if f.get("return_time_s") is None
                    else f"after {f['return_time_s']:.3f} s")
            print(f"failure  leg {model.leg_labels[leg]} at {t_fail:g} s: peak "
                  f"{f['peak_position_error_um']:.4g} µm, {f['peak_attitude_error_urad']:.4g} "
                  f"µrad; back within {f['return_factor']:g}x the intact maximum {back}")
    print(f"wrote    {out}", file=sys.stderr)
    if res.stopped:
        error(f"{res.stopped}; the report is in {out}")
        return 1
    return 0


def _compare(args, model, traj, actuators, controller, settings, span, leg, t_fail, bounds,
             out) -> int:
    from control.compare import run_comparison
    from control.report import write_comparison

    from .common import build_problem

    build_problem(args)  # the dynamics of the trajectory, checked as for any command
    lo, hi = bounds["lower"], bounds["upper"]
    total_runs = 5 * 4 + 3 * 5
    shown = _progress(total_runs, unit="runs")
    try:
        cmp = run_comparison(model, traj, f"{model.rows}x{model.cols}", duration=span,
                             actuators=actuators, controller=controller,
                             lower=None if np.all(np.isinf(lo)) else lo,
                             upper=None if np.all(np.isinf(hi)) else hi,
                             fail_leg=leg, fail_time=t_fail, settings=settings,
                             progress=shown)
    finally:
        shown.close()
    write_comparison(cmp, out)
    print(f"compared {len(cmp.rows)} runs and a sweep of {len(cmp.sweep)} in "
          f"{cmp.wall_time:.0f} s")
    print(f"wrote    {out}", file=sys.stderr)
    return 0


def _progress(total: int, unit: str = "ticks"):
    """``progress(done, total)``: a bar on a usable terminal, else a log line at most every
    few seconds (:func:`allocator.progress.run_progress`)."""
    from allocator.progress import run_progress

    shown = run_progress(None, "closed loop", total=total, unit=unit)
    state = {"base": 0, "last": 0}

    def update(done, _total):
        # a run's ticks restart at 0 for the next run: count them on
        if done < state["last"]:
            state["base"] += state["last"]
        state["last"] = done
        shown.advance(state["base"] + done - shown.meter.done)

    update.close = shown.close
    return update
