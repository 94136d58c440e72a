"""The two-stage whole-trajectory solve (:mod:`allocator.two_stage`): stage 2 holds stage 1's
optimum, parallel and sequential stages agree, retries, the stage-2 safeguards, progress bars.

Stage solves are intercepted by wrapping :func:`allocator.stage.solve_stage` (the seam between
orchestration and backends); no solver setting is reassigned: each test passes a
:class:`~allocator.settings.Settings`.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from allocator import AllocationProblem, Settings, Status, allocate
from allocator import stage as stage_module
from allocator.errors import NotOptimalError
from allocator.metrics import mutation, peak_force
from allocator.synthetic import synthetic_problem

PARALLEL = Settings(parallel_stages=True)
SEQUENTIAL = Settings(parallel_stages=False)


def _rel(a: float, b: float) -> float:
    return abs(a - b) / max(abs(a), abs(b), 1.0)


def _wrap_stage(monkeypatch, after):
    """Route every stage solve through ``after(args, kwargs, result) -> result``."""
    real = stage_module.solve_stage
    calls = []

    def wrapped(*args, **kwargs):
        calls.append((args, kwargs))
        return after(args, kwargs, real(*args, **kwargs))

    monkeypatch.setattr(stage_module, "solve_stage", wrapped)
    return calls


def _stage_of(args) -> int:
    return args[2]


def _spy_solve_staged(monkeypatch, *keys):
    """Record ``(stage, options.<key>...)`` of every banded-IPM solve a stage makes."""
    real = stage_module.solve_staged
    seen = []

    def spy(slp, options, **kw):
        seen.append((slp.form.stage, *(getattr(options, k) for k in keys)))
        return real(slp, options, **kw)

    monkeypatch.setattr(stage_module, "solve_staged", spy)
    return seen


def test_paper_2x2_stages_are_certified_and_consistent(paper_problem):
    """The paper's 2 x 2 case at w = 500: stage 1 certified, stage 2 within its cap, the
    reported objectives recomputed from the forces."""
    prob = paper_problem("2x2")
    a = allocate(prob, "penalty", w=500.0, horizon="trajectory", progress=False)
    s1, s2 = a.trajectory.stage1, a.trajectory.stage2
    assert a.certificate.gap <= 1e-7 and s1.bound <= a.V
    assert a.V <= s1.objective * (1 + 1e-8) * (1 + 1e-12)
    assert s2.objective == pytest.approx(a.V_t().sum(), rel=1e-12)
    assert s1.status.value == s2.status.value == "optimal"


def test_trajectory_beats_step_and_stage2_keeps_V():
    prob = synthetic_problem(T=20, n=12, seed=6)
    w = 100.0
    step = allocate(prob, "penalty", w=w, horizon="step")
    traj = allocate(prob, "penalty", w=w, horizon="trajectory")
    report = traj.trajectory
    assert traj.V <= step.V * (1 + 1e-9)
    assert traj.V <= report.stage1.objective * (1 + Settings().stage2_tolerance)
    V_t = peak_force(traj.forces) + w * mutation(traj.forces)
    assert report.stage2.objective == pytest.approx(V_t.sum(), rel=1e-12)
    # stage 2 is a tie-break: it cannot raise the sum above stage 1's forces' sum
    assert report.stage2.bound <= report.stage2.objective * (1 + 1e-9)
    assert report.stage1.bound <= traj.V * (1 + 1e-12)
    assert report.iterations == report.stage1.iterations + report.stage2.iterations


def test_parallel_stages_equal_sequential():
    """Stage 2 solved in a second thread gives the same certified answer as in sequence."""
    problem = synthetic_problem(60, 12, seed=16, limits=True)
    a = allocate(problem, "penalty", w=300.0, horizon="trajectory", settings=PARALLEL)
    b = allocate(problem, "penalty", w=300.0, horizon="trajectory", settings=SEQUENTIAL)
    assert a.trajectory.parallel_stages and not b.trajectory.parallel_stages
    assert a.certificate.gap <= 1e-7 and b.certificate.gap <= 1e-7
    assert _rel(a.objective, b.objective) <= 1e-9
    np.testing.assert_allclose(a.forces, b.forces, atol=1e-6 * problem.force_scale)


def test_parallel_stage_two_failure_is_retried_in_sequence(monkeypatch, caplog):
    """If the stage 2 solved beside stage 1 fails, it is solved again after stage 1."""
    problem = synthetic_problem(30, 12, seed=17)
    real = stage_module.solve_stage
    calls = []

    def flaky(*args, **kw):
        calls.append((_stage_of(args), kw.get("cap")))
        if _stage_of(args) == 2 and kw.get("cap") is None:  # the parallel attempt: no cap yet
            raise NotOptimalError("ipm", "injected failure")
        return real(*args, **kw)

    monkeypatch.setattr(stage_module, "solve_stage", flaky)
    with caplog.at_level("INFO", logger="allocator.two_stage"):
        a = allocate(problem, "penalty", w=100.0, horizon="trajectory", settings=PARALLEL)
    assert "injected failure" in caplog.text
    stage2 = [cap for stage, cap in calls if stage == 2]
    assert stage2[0] is None and stage2[-1] is not None  # retried with the cap
    assert a.certificate.gap <= 1e-7


def test_parallel_stages_run_blas_single_threaded(monkeypatch):
    """While both stages run in threads, BLAS pools are limited to one thread (two stages on
    two cores); the limits are restored afterwards."""
    from threadpoolctl import threadpool_info

    def blas_threads():
        return {i["filepath"]: i["num_threads"] for i in threadpool_info()
                if i["user_api"] == "blas"}

    before = blas_threads()
    seen = []
    _wrap_stage(monkeypatch, lambda args, kw, res: seen.append(blas_threads()) or res)
    problem = synthetic_problem(30, 12, seed=17)
    a = allocate(problem, "penalty", w=100.0, horizon="trajectory", settings=PARALLEL)
    assert a.trajectory.parallel_stages and len(seen) >= 2
    assert all(set(s.values()) == {1} for s in seen if s)
    assert blas_threads() == before


@pytest.mark.parametrize("parallel", [True, False])
def test_trajectory_progress_bars_report_both_stages(monkeypatch, capfd, parallel):
    """``progress=True`` draws one bar per stage on stderr, told of every iterate of its
    stage, and returns the same forces as ``progress=False``."""
    from allocator.progress import StageProgress

    counts = {}
    make = StageProgress.callback

    def counting(self, stage):
        report = make(self, stage)

        def wrapped(*args):
            counts[stage] = counts.get(stage, 0) + 1
            report(*args)

        return wrapped

    monkeypatch.setattr(StageProgress, "callback", counting)
    settings = Settings(parallel_stages=parallel, progress_interval=0.0)  # redraw every iterate
    problem = synthetic_problem(30, 12, seed=19)
    a = allocate(problem, "penalty", w=100.0, horizon="trajectory", settings=settings,
                 progress=True)
    err = capfd.readouterr().err
    assert "stage 1 (T = 30)" in err and "stage 2 (T = 30)" in err and "gap" in err
    # one report per iterate: iterations + 1 per solve
    assert counts[1] == a.trajectory.stage1.iterations + 1
    assert counts[2] == sum(its + 1 for _, its in a.trajectory.stage2.tries)
    counts.clear()
    quiet = allocate(problem, "penalty", w=100.0, horizon="trajectory", settings=settings,
                     progress=False)
    assert capfd.readouterr().err == "" and not counts
    np.testing.assert_array_equal(a.forces, quiet.forces)


@pytest.mark.parametrize("columns, lines, drawn", [(0, 0, False), (120, 40, True)])
def test_default_progress_draws_bars_only_on_a_terminal_with_a_size(monkeypatch, columns,
                                                                    lines, drawn):
    """``progress=None`` draws the stage bars on a terminal that has a size, and nothing on
    one that reports 0 x 0 (where tqdm cannot draw)."""
    import io
    import os
    import sys

    class Terminal(io.StringIO):
        def isatty(self):
            return True

        def fileno(self):
            return 2

    stream = Terminal()
    monkeypatch.setattr(sys, "stderr", stream)
    monkeypatch.setattr(os, "get_terminal_size", lambda fd: os.terminal_size((columns, lines)))
    problem = synthetic_problem(30, 12, seed=19)
    allocate(problem, "penalty", w=100.0, horizon="trajectory",
             settings=Settings(progress_interval=0.0))
    assert ("stage 1 (T = 30)" in stream.getvalue()) is drawn


@pytest.mark.parametrize("excess, kept", [(0.5, True), (2.0, False)])
def test_stage2_a_little_above_the_cap_is_kept_while_stage1_stays_certified(monkeypatch,
                                                                            excess, kept):
    """A stage 2 whose forces end above the stage-1 cap (its ``S`` too) by less than the gap
    tolerance, with the stage-1 bound still certifying their V, is kept without a re-solve
    (a larger M cannot do better than the tolerance); twice the tolerance is re-solved.

    The first stage-2 solve is replaced by exactly feasible forces with V at
    ``cap (1 + excess gap_tol)``: a mix of the true stage-2 forces with those of a stage 2
    whose weight is far too small (which trade the peak for the mean)."""
    prob = synthetic_problem(T=20, n=12, seed=6)
    w = 100.0
    settings = Settings(parallel_stages=False)
    weak = stage_module.solve_stage(prob, stage_module.TrajectoryObjective("penalty", w), 2,
                                    "ipm", settings, penalty=1e-6).forces
    from allocator.metrics import penalty_values

    def doctor(args, kw, res):
        if _stage_of(args) != 2 or calls_2:
            return res
        calls_2.append(1)
        cap = kw["cap"]
        target = cap * (1 + excess * settings.gap_tol)
        lo, hi = 0.0, 1.0  # V of the mix grows from <= cap to far above it
        assert penalty_values(weak, w).max() > target >= penalty_values(res.forces, w).max()
        for _ in range(200):
            mid = 0.5 * (lo + hi)
            F = (1 - mid) * res.forces + mid * weak
            lo, hi = (mid, hi) if penalty_values(F, w).max() < target else (lo, mid)
        F = (1 - hi) * res.forces + hi * weak
        return dataclasses.replace(res, forces=F, global_value=float(penalty_values(F, w).max()))

    calls_2: list = []
    _wrap_stage(monkeypatch, doctor)
    a = allocate(prob, "penalty", w=w, horizon="trajectory", settings=settings, progress=False)
    report = a.trajectory
    assert a.status is Status.OPTIMAL and report.stage1.gap <= settings.gap_tol
    if kept:
        assert len(report.stage2.tries) == 1
        assert report.stage2.cap_excess == pytest.approx(excess * settings.gap_tol, rel=1e-3)
        assert (a.V - report.stage1.bound) / a.V <= settings.gap_tol
    else:
        assert len(report.stage2.tries) >= 2 and report.stage2.cap_excess == 0.0


def test_stage2_penalty_is_raised_until_V_keeps_the_stage1_optimum():
    """With a stage-2 weight far below the cap's multiplier, stage 2 trades the peak for the
    mean; the allocator must notice (V above the stage-1 cap) and re-solve with a larger one."""
    prob = synthetic_problem(T=20, n=12, seed=6)
    w = 100.0
    ref = allocate(prob, "penalty", w=w, horizon="trajectory")
    M = ref.trajectory.stage2.penalty
    weak = Settings(stage2_penalty=1e-6, stage2_penalty_retries=(M / 1e-6,))
    traj = allocate(prob, "penalty", w=w, horizon="trajectory", settings=weak)
    tries = traj.trajectory.stage2.tries
    assert [m for m, _ in tries] == [1e-6, pytest.approx(M, rel=1e-12)]
    V1 = traj.trajectory.stage1.objective
    assert traj.V <= V1 * (1 + weak.stage2_tolerance)
    # the accepted stage 2 is the default one: same tie-break
    assert traj.trajectory.stage2.objective == pytest.approx(ref.trajectory.stage2.objective,
                                                             rel=1e-7)


def _push_worst_peak(prob, F, w, rel):
    """``F`` with the peak leg of its worst sample pushed out by ``rel`` of that sample's
    ``V_t``, along the null space (the dynamics still hold)."""
    V_t = peak_force(F) + w * mutation(F)
    t = int(np.argmax(V_t))
    k = int(np.argmax(np.abs(F[t])))
    C1 = prob.null_basis[t]
    d = C1 @ C1[k]
    F = F.copy()
    F[t] += rel * V_t[t] * np.sign(F[t, k]) * d / d[k]
    return F


def test_stage2_within_its_cap_is_not_resolved_for_a_residual_excess(monkeypatch):
    """Stage 2 whose LP kept S within the cap but whose forces exceed it slightly (the rows'
    primal residual, times w) is accepted without raising the penalty; the excess is reported
    and the certificate is computed from the returned forces."""
    prob = synthetic_problem(T=20, n=12, seed=6)
    w = 100.0

    V1 = []

    def nudged(args, kw, res):
        V_t = peak_force(res.forces) + w * mutation(res.forces)
        if _stage_of(args) == 1:
            V1.append(float(V_t.max()))
            return res
        # just above the cap (the smallest push by powers of 2 from 1e-12 that breaks it), far
        # below the gap tolerance
        cap = V1[-1] * (1 + SEQUENTIAL.stage2_tolerance)
        rel = 1e-12
        while True:
            F = _push_worst_peak(prob, res.forces, w, rel)
            if (peak_force(F) + w * mutation(F)).max() > cap:
                return dataclasses.replace(res, forces=F)
            rel *= 2

    _wrap_stage(monkeypatch, nudged)
    a = allocate(prob, "penalty", w=w, horizon="trajectory", settings=SEQUENTIAL)
    s2 = a.trajectory.stage2
    cap = a.trajectory.stage1.objective * (1 + SEQUENTIAL.stage2_tolerance)
    assert a.V > cap  # the nudge did break the cap ...
    assert s2.global_value <= cap  # ... while the LP's S kept it
    assert len(s2.tries) == 1
    assert s2.cap_excess == pytest.approx((a.V - cap) / cap)
    assert a.certificate.gap <= 1e-7
    assert a.certificate.objective == pytest.approx(a.V, rel=1e-15)


@pytest.mark.parametrize("parallel", [False, True])
def test_stage2_exceeding_the_cap_by_its_residual_is_resolved_to_a_tight_primal_tolerance(
        monkeypatch, parallel):
    """Stage 2 whose LP kept S within the cap but whose forces exceed it by more than the gap
    tolerance (the primal residual of the mutation rows, times w) is solved again to a primal
    tolerance divided by w (the penalty is not raised), and that answer is returned."""
    prob = synthetic_problem(T=20, n=12, seed=6)
    w = 100.0
    seen = []

    def loose(args, kw, res):
        if _stage_of(args) != 2:
            return res
        seen.append(res.tight_primal)
        if not res.tight_primal:  # as a loose primal residual would do
            return dataclasses.replace(res, forces=_push_worst_peak(prob, res.forces, w, 1e-6))
        return res

    _wrap_stage(monkeypatch, loose)
    settings = Settings(parallel_stages=parallel)
    a = allocate(prob, "penalty", w=w, horizon="trajectory", settings=settings)
    cap = a.trajectory.stage1.objective * (1 + settings.stage2_tolerance)
    assert seen == [False, True]
    tries = a.trajectory.stage2.tries
    assert len(tries) == 2 and tries[0][0] == tries[1][0]  # same penalty, tighter tolerance
    assert a.trajectory.stage2.tight_primal
    assert a.V <= cap * (1 + 1e-9) and a.certificate.gap <= 1e-7


def test_stage1_is_retried_with_the_next_regularisation_until_certified(monkeypatch):
    """A stage 1 that misses the gap is solved again with the next dual regularisation of
    ``Settings.ipm_retry_deltas``; the certified attempt is kept and reported."""
    prob = synthetic_problem(T=20, n=12, seed=6)
    real_bound = stage_module.StageResult.lower_bound
    attempts = []

    def weak_first(self, cap=None):
        b = real_bound(self, cap)
        if cap is None and len(attempts) == 1 and b is not None:
            return b - 1e-3 * abs(b)  # the first attempt's bound misses the gap
        return b

    def count(args, kw, res):
        if _stage_of(args) == 1:
            attempts.append(kw.get("delta"))
        return res

    _wrap_stage(monkeypatch, count)
    monkeypatch.setattr(stage_module.StageResult, "lower_bound", weak_first)
    settings = Settings(parallel_stages=False, ipm_retry_deltas=(None, 1e-8))
    a = allocate(prob, "penalty", w=100.0, horizon="trajectory", settings=settings)
    assert attempts == [None, 1e-8]
    assert a.trajectory.stage1.delta == 1e-8 and a.certificate.gap <= 1e-7


def test_uncertified_stage1_raises_not_optimal(monkeypatch):
    """A stage 1 whose bound never reaches the gap tolerance is an error, not a result."""
    prob = synthetic_problem(T=20, n=12, seed=6)
    real_bound = stage_module.StageResult.lower_bound

    def weak(self, cap=None):
        b = real_bound(self, cap)
        return b if cap is not None or b is None else b - 1e-3 * abs(b)

    monkeypatch.setattr(stage_module.StageResult, "lower_bound", weak)
    with pytest.raises(NotOptimalError, match="relative gap"):
        allocate(prob, "penalty", w=100.0, horizon="trajectory",
                 settings=Settings(ipm_retry_deltas=(None,)))


@pytest.mark.slow
def test_window_of_a_finely_resampled_trajectory_is_certified(paper_dynamics):
    """3,001 samples of the paper's 2 x 2 trajectory resampled to 30,000 (a window of
    ``mcpm bench coupling``): stage 2's forces must hold the stage-1 cap although the primal
    residual of the mutation rows is multiplied by w = 500."""
    dyn = paper_dynamics("2x2", 30000)
    prob = AllocationProblem(dyn.J[6465:9466], dyn.b[6465:9466])
    a = allocate(prob, "penalty", w=500.0, horizon="trajectory", progress=False)
    assert a.certificate.gap <= 1e-7
    assert a.V <= a.trajectory.stage1.objective * (1 + 1e-8) * (1 + 1e-9)
    r = a.residuals(prob)
    assert r["dynamics_relative"] <= 1e-12


def test_a_set_stop_event_cancels_the_ipm_between_iterations():
    """The stop event the parallel stage 2 is given ends its IPM with SolveCancelled."""
    import threading

    from allocator.backends.banded_ipm import solve_staged
    from allocator.errors import SolveCancelled
    from allocator.formulations.staged import build_penalty_trajectory

    slp = build_penalty_trajectory(synthetic_problem(30, 12, seed=3), 50.0)
    stop = threading.Event()
    seen = []

    def callback(it, *_):
        seen.append(it)
        if it == 3:
            stop.set()

    with pytest.raises(SolveCancelled, match="iteration 3"):
        solve_staged(slp, callback=callback, stop=stop)
    assert seen == [0, 1, 2, 3]


@pytest.mark.slow
def test_ctrl_c_ends_both_stages_promptly():
    """SIGINT during a long whole-trajectory solve (2 x 2, 20,000 samples, stages in two
    threads) ends the call with KeyboardInterrupt before it finishes, and no thread is left
    running."""
    import subprocess
    import sys
    import textwrap

    script = textwrap.dedent("""
        import os, signal, threading
        from allocator import AllocationProblem, allocate
        from dynamics import inverse_dynamics, paper_model, paper_trajectory
        d = inverse_dynamics(paper_model("2x2"), paper_trajectory().resample(20000))
        p = AllocationProblem(d.J, d.b)
        def fire():
            os.kill(os.getpid(), signal.SIGINT)
        threading.Timer(3.0, fire).start()
        try:
            allocate(p, "penalty", w=500, horizon="trajectory", progress=False)
            print("finished")
        except KeyboardInterrupt:
            print(f"interrupted {threading.active_count()}")
    """)
    import signal

    # a child of a shell job that ignores SIGINT would inherit that: restore the default
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                         timeout=600,
                         preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL)
                         ).stdout.split()
    assert out[0] == "interrupted", out
    assert int(out[1]) == 1


def test_build_and_solve_times_are_phases_that_add_up_to_the_call():
    import time

    problem = synthetic_problem(200, 12, seed=5)
    for settings in (PARALLEL, SEQUENTIAL):
        t0 = time.perf_counter()
        a = allocate(problem, "penalty", w=100.0, horizon="trajectory", settings=settings)
        wall = time.perf_counter() - t0
        assert a.build_time > 0 and a.solve_time > 0
        assert a.build_time + a.solve_time <= wall  # both phases lie within the call


@pytest.mark.slow
def test_constrained_form_near_its_feasibility_edge_is_certified_or_says_what_it_certified(
        paper_dynamics):
    """2 x 2 on the paper trajectory with K = 0.1-0.3 N, far below the min-max mutation: each K
    either gives a certified optimum or a NotOptimalError that carries verified forces, their
    certified gap and a bound below the optimum (HiGHS for K = 0.2), with no warning."""
    import warnings

    from allocator.stage import TrajectoryObjective, solve_stage

    dyn = paper_dynamics("2x2", None)
    J, b = dyn.J, dyn.b
    prob = AllocationProblem(J, b)
    for K in (0.1, 0.2, 0.3):
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            try:
                a = allocate(prob, "constrained", max_mutation=K, progress=False)
                assert a.status == Status.OPTIMAL and a.gap <= 1e-7
            except NotOptimalError as err:
                a = err.allocation
                assert a is not None and a.status == Status.INACCURATE
                assert err.gap == pytest.approx(a.gap, rel=1e-12) and 0 <= err.gap < 1e-2
        assert a.U <= K * (1 + 1e-7)
        assert np.abs(np.einsum("tin,tn->ti", J, a.forces) - b).max() <= 1e-7 * np.abs(b).max()
        if K == 0.2:
            ref = solve_stage(prob, TrajectoryObjective("constrained", max_mutation=K), 1,
                              "highs", Settings())
            assert a.certificate.bound <= ref.global_value * (1 + 1e-9)
            assert a.H >= ref.lower_bound() * (1 - 1e-9)


@pytest.mark.slow
@pytest.mark.parametrize("penalty", [1000.0, 20000.0])
def test_stage2_is_certified_to_the_gap_tolerance_whatever_its_penalty(paper_problem, penalty):
    """2 x 2, paper trajectory resampled to 1,500 samples: with M = 20,000 the weighted
    stage 2's IPM ends 2.8e-7 short in mean V (its tolerances are relative to M S); fixing S
    at its value and going on certifies it within gap_tol, and with either M the forces keep
    the stage-1 cap."""
    from allocator.stage import TrajectoryObjective, solve_stage

    prob = paper_problem("2x2", 1500)
    obj = TrajectoryObjective("penalty", w=500.0)
    st = Settings()
    one = solve_stage(prob, obj, 1, "ipm", st)
    cap = float(obj.values(one.forces).max()) * (1 + st.stage2_tolerance)
    res = solve_stage(prob, obj, 2, "ipm", st, cap=cap, penalty=penalty)
    V_t = obj.values(res.forces)
    assert V_t.max() <= cap * (1 + st.gap_tol)
    bound = res.lower_bound(float(V_t.max()))
    assert bound <= V_t.sum()
    assert (V_t.sum() - bound) / V_t.sum() <= st.gap_tol


def test_long_stage2_runs_with_its_own_dual_regularisation(monkeypatch):
    """From stage2_primal_samples samples on, stage 2 of the penalty form is solved with
    ipm_stage2_delta (its dual residual is held relative to M); stage 1, and stage 2 below
    that length, keep ipm_delta; an explicit delta wins."""
    seen = _spy_solve_staged(monkeypatch, "delta")
    prob = synthetic_problem(40, 12, seed=3)
    obj = stage_module.TrajectoryObjective("penalty", w=5.0)
    long = Settings(stage2_primal_samples=40, ipm_stage2_delta=3e-9)
    for stage in (1, 2):
        stage_module.solve_stage(prob, obj, stage, "ipm", long)
    stage_module.solve_stage(prob, obj, 2, "ipm", Settings(stage2_primal_samples=41))
    stage_module.solve_stage(prob, obj, 2, "ipm", long, delta=1e-12)
    default = Settings().ipm_delta
    assert seen == [(1, default), (2, 3e-9), (2, default), (2, 1e-12)]


def test_stage2_refinement_setting_reaches_stage_2_only(monkeypatch):
    """Settings.ipm_stage2_refine refines every stage-2 direction; stage 1 keeps
    ipm_stage1_refine, and None leaves stage 2 to the IPM's default. The refined stage 2 is
    still certified from its own multipliers."""
    seen = _spy_solve_staged(monkeypatch, "refine", "refine_gap")
    prob = synthetic_problem(40, 12, seed=3)
    obj = stage_module.TrajectoryObjective("penalty", w=5.0)
    refined = Settings(ipm_stage2_refine=6, ipm_stage1_refine=2)
    one = stage_module.solve_stage(prob, obj, 1, "ipm", refined)
    V1 = float(obj.values(one.forces).max())
    two = stage_module.solve_stage(prob, obj, 2, "ipm", refined)
    stage_module.solve_stage(prob, obj, 2, "ipm", Settings())
    assert seen == [(1, 2, np.inf), (2, 6, np.inf), (2, None, None)]
    V_t = obj.values(two.forces)
    assert V_t.max() <= V1 * (1 + 1e-7)
    bound = two.lower_bound(float(V_t.max()))
    assert (V_t.sum() - bound) / V_t.sum() <= Settings().gap_tol
