"""The progress of long runs (:mod:`allocator.progress`): the ETA is the remaining work over
the rate measured on the work done; off a terminal at most one line per interval and one at
least every heartbeat while a stage runs; every long command writes progress lines to a stderr
that is not a terminal.

The clock of the mechanism is injected: no assertion depends on wall-clock time."""

from __future__ import annotations

import io
import logging
import re

import numpy as np
import pytest

from allocator import progress as P
from allocator.progress import (
    ProgressBar,
    ProgressLines,
    ProgressMeter,
    StageProgress,
    clock_text,
    run_progress,
)


class FakeClock:
    def __init__(self, t: float = 100.0):
        self.t = t

    def __call__(self) -> float:
        return self.t

    def tick(self, dt: float) -> None:
        self.t += dt


def _lines(clock, **kw):
    written = []
    lines = ProgressLines(lambda text, elapsed: written.append((clock(), text)), clock=clock,
                          background=False, **kw)
    return lines, written


# ----------------------------------------------------------------------------- the meter
def test_eta_is_the_remaining_work_over_the_rate_of_the_finished_stages():
    clock = FakeClock()
    m = ProgressMeter(total=10.0, stages=4, clock=clock)
    m.start("a", 1.0)
    assert m.eta() is None  # nothing measured yet
    clock.tick(2.0)
    m.start("b", 3.0)  # a: 1 unit in 2 s
    assert m.rate() == pytest.approx(0.5)
    assert m.eta() == pytest.approx((10.0 - 1.0) / 0.5)
    clock.tick(6.0)
    m.start("c", 2.0)  # a and b: 4 units in 8 s
    assert m.rate() == pytest.approx(4.0 / 8.0)
    assert m.eta() == pytest.approx((10.0 - 4.0) / 0.5)
    assert m.position() == "3/4"
    # while c runs the ETA counts down, but never below what the stages after it need
    clock.tick(3.0)
    assert m.eta() == pytest.approx(12.0 - 3.0)
    clock.tick(100.0)
    assert m.eta() == pytest.approx((10.0 - 4.0 - 2.0) / 0.5)


def test_a_preamble_without_work_is_not_in_the_rate_and_skips_shorten_the_total():
    clock = FakeClock()
    m = ProgressMeter(total=6.0, stages=6, clock=clock)
    m.start("preamble", 0.0, counted=False)
    clock.tick(50.0)
    m.start("one", 1.0)
    assert m.position() == "1/6"
    clock.tick(1.0)
    m.start("two", 1.0)
    assert m.rate() == pytest.approx(1.0)  # the 50 s preamble does not count
    m.skip(3, 3.0)
    assert m.stages == 3 and m.total == pytest.approx(3.0)
    assert m.eta() == pytest.approx(2.0)


def test_increments_give_the_rate_of_the_samples_done():
    clock = FakeClock()
    m = ProgressMeter(total=628, clock=clock)
    for _ in range(157):
        clock.tick(0.02)
        m.advance()
    assert m.rate() == pytest.approx(50.0)
    assert m.eta() == pytest.approx((628 - 157) / 50.0)
    assert m.counts("samples") == "157/628 samples"


def test_clock_text():
    assert [clock_text(s) for s in (0, 59.9, 61, 3723)] == ["0:00", "0:59", "1:01", "1:02:03"]


# ----------------------------------------------------------------------------- lines
def test_lines_come_at_most_once_per_interval_and_tell_the_latest_stage():
    clock = FakeClock()
    lines, written = _lines(clock, interval=3.0, heartbeat=8.0)
    lines.set_total(20)
    for k in range(20):  # a stage every 0.5 s
        lines.stage(f"stage {k}")
        clock.tick(0.5)
        lines.poll()
    times = [t for t, _ in written]
    assert np.diff(times).min() >= 3.0
    assert len(written) == 4  # at 0, 3, 6 and 9 s of a 10 s run
    assert written[0][1] == "1/20 stage 0"
    # each line tells the stage running when it was due, with the ETA of the stages done
    assert written[1][1] == "6/20 stage 5 (ETA 0:07)"  # 5 stages in 2.5 s, 15 to go


def test_a_long_stage_gets_a_line_every_heartbeat_and_no_silence_is_longer():
    clock = FakeClock()
    lines, written = _lines(clock, interval=3.0, heartbeat=8.0)
    lines.set_total(3)
    lines.stage("short")
    clock.tick(1.0)
    lines.stage("linprog")  # within the interval: told when due
    for _ in range(160):  # 40 s
        clock.tick(0.25)
        lines.poll()
    lines.stage("last")
    lines.done("done")
    texts = [text for _, text in written]
    times = [t for t, _ in written]
    assert texts[1] == "2/3 linprog (ETA 0:01)" and times[1] == 103.0
    still = [t for t in texts if t.startswith("2/3 still running: linprog (")]
    assert len(still) == 4  # at 11, 19, 27 and 35 s
    assert np.diff(times).max() <= 8.0
    assert texts[-2].startswith("3/3 last") and texts[-1] == "done"


def test_a_library_run_shorter_than_the_interval_writes_nothing():
    clock = FakeClock()
    lines, written = _lines(clock, interval=3.0, quiet_start=True, closing_line=True,
                            desc="pso w=1: ", unit="samples")
    lines.meter.total = 10
    for _ in range(10):
        clock.tick(0.2)
        lines.advance()
    lines.close()
    assert written == []


def test_a_long_library_run_writes_counts_with_the_eta_and_a_closing_line():
    clock = FakeClock()
    lines, written = _lines(clock, interval=3.0, quiet_start=True, closing_line=True,
                            desc="pso w=500: ", unit="samples")
    lines.meter.total = 628
    for _ in range(628):  # 64 samples per second
        clock.tick(1 / 64)
        lines.advance()
    lines.close()
    texts = [text for _, text in written]
    assert len(texts) == 4  # at 3, 6 and 9 s, then the end
    assert texts[0] == "pso w=500: 192/628 samples (ETA 0:06)"  # 436 left at 64 per s
    assert texts[1] == "pso w=500: 384/628 samples (ETA 0:03)"
    assert texts[-1] == "pso w=500: 628/628 samples in 0:09"


def test_an_interrupted_run_writes_no_closing_line():
    clock = FakeClock()
    lines, written = _lines(clock, interval=1.0, quiet_start=True, closing_line=True,
                            unit="samples")
    with pytest.raises(KeyboardInterrupt), lines:
        for _ in range(100):
            clock.tick(0.1)
            lines.advance()
            if len(written) == 2:
                raise KeyboardInterrupt
    assert len(written) == 2 and " in " not in written[-1][1]


# ----------------------------------------------------------------------------- the bar
def test_the_bar_shows_the_measured_eta_and_the_share_of_the_work():
    clock = FakeClock()
    out = io.StringIO()
    bar = ProgressBar("bench", stream=out, clock=clock, background=False, interval=0.0)
    bar.set_total(3, work=10.0)
    bar.stage("first", 2.0)
    clock.tick(4.0)
    bar.stage("second", 3.0)  # 2 units in 4 s: 8 units left at 0.5 per s
    assert "ETA 0:16" in bar.text() and "2/3 second" in bar.text()
    assert " 20%|" in out.getvalue().split("\r")[-1]
    bar.done("finished")
    assert out.getvalue().rstrip().endswith("finished")


# ----------------------------------------------------------------------------- library runs
@pytest.fixture
def no_interval(monkeypatch):
    """Lines at every update (the interval is read when a display is made)."""
    monkeypatch.setattr(P.display, "LINE_INTERVAL", 0.0)


@pytest.fixture
def progress_records(caplog):
    caplog.set_level(logging.INFO, logger=P.PROGRESS_LOGGER)
    return lambda: [r.getMessage() for r in caplog.records if r.name == P.PROGRESS_LOGGER]


def test_the_progress_logger_is_shown_at_info_unless_configured():
    assert logging.getLogger(P.PROGRESS_LOGGER).getEffectiveLevel() <= logging.INFO


def test_run_progress_follows_the_progress_argument(monkeypatch):
    import sys

    monkeypatch.setattr(sys, "stderr", io.StringIO())  # not a terminal
    assert isinstance(run_progress(False, "x"), P.NoProgress)
    for progress, kind in ((None, ProgressLines), (True, ProgressBar)):
        shown = run_progress(progress, "x", total=3)
        try:
            assert isinstance(shown, kind)
        finally:
            shown.close()


def test_pso_logs_progress_off_a_terminal_and_the_forces_do_not_change(no_interval,
                                                                      progress_records):
    from allocator.pso import PSOOptions, pso_penalty_step
    from allocator.synthetic import synthetic_problem

    problem = synthetic_problem(12, 12, seed=3)
    opts = PSOOptions(swarm_size=8, max_iterations=10, stall_iterations=5)
    a = pso_penalty_step(problem, 5.0, opts, seed=1)  # stderr is not a terminal here
    records = progress_records()
    assert any(re.search(r"pso w=5: \d+/12 samples", r) for r in records), records
    assert re.search(r"pso w=5: 12/12 samples in \d+:\d\d$", records[-1]), records
    b = pso_penalty_step(problem, 5.0, opts, seed=1, progress=False)
    np.testing.assert_array_equal(a.forces, b.forces)


def test_weight_search_logs_each_grid_point_off_a_terminal(no_interval, progress_records):
    from allocator.search import WeightSearchError, search_penalty_weight
    from allocator.synthetic import synthetic_problem

    problem = synthetic_problem(10, 12, seed=5)
    with pytest.raises(WeightSearchError):
        search_penalty_weight(problem, 1e-9, dw=1.0, w_max=3.0, compare=False)
    records = progress_records()
    assert any("search w (K = 1e-09 N): 4/4 w = 3" in r for r in records), records
    assert re.search(r"search w \(K = 1e-09 N\): 4/4 grid points in \d+:\d\d$", records[-1])


def test_trajectory_stages_log_their_iterations_off_a_terminal(no_interval, progress_records,
                                                               monkeypatch):
    """The lines of :class:`StageProgress` give both stages' iterations and gaps: a
    trajectory solve picks them (``StageProgress.for_run(None, ...)``) when stderr is not a
    terminal."""
    import sys

    from allocator import allocate
    from allocator.synthetic import synthetic_problem

    monkeypatch.setattr(sys, "stderr", io.StringIO())  # not a terminal
    chosen = StageProgress.for_run(None, 30)
    assert chosen is not None and chosen._lines is not None
    chosen.close()
    assert StageProgress.for_run(False, 30) is None
    allocate(synthetic_problem(30, 12, seed=19), "penalty", w=100.0, horizon="trajectory")
    records = progress_records()
    assert any(re.search(r"trajectory \(T = 30\): stage 1: iteration \d+, gap", r)
               for r in records), records
    assert any("stage 2: iteration" in r for r in records)
    # records, not prints (a handler of an earlier command in this process may show them)
    assert all(line.startswith("INFO allocator.progress: ")
               for line in sys.stderr.getvalue().splitlines())


# ----------------------------------------------------------------------------- commands
PROGRESS_LINE = re.compile(r"^INFO allocator\.progress: \[\+\d+:\d\d\] ", re.MULTILINE)


@pytest.fixture
def small_trajectory(tmp_path):
    from dynamics import paper_trajectory, write_trajectory_csv

    path = tmp_path / "traj.csv"
    write_trajectory_csv(paper_trajectory(n_samples=24), path)
    return path


def test_allocate_with_pso_writes_progress_lines(no_interval, small_trajectory, tmp_path,
                                                 capsys):
    from mcpm_cli.main import main

    assert main(["allocate", "--modules", "1x2", "--trajectory", str(small_trajectory),
                 "--method", "penalty", "--w", "50", "--optimizer", "pso", "--particles", "8",
                 "--iterations", "10", "--out", str(tmp_path / "F.csv"), "--quiet"]) == 0
    err = capsys.readouterr().err
    assert PROGRESS_LINE.search(err) and "pso w=50: " in err and "/24 samples" in err, err


def test_search_w_writes_progress_lines(no_interval, small_trajectory, capsys):
    from mcpm_cli.main import main

    code = main(["search-w", "--modules", "1x2", "--trajectory", str(small_trajectory),
                 "--max-mutation", "1e-6", "--w-max", "4", "--no-compare"])
    err = capsys.readouterr().err
    assert code == 3
    assert PROGRESS_LINE.search(err) and "search w (K = 1e-06 N): " in err, err
    assert "5/5 w = 4" in err and err.strip().splitlines()[-1].startswith("error:")


def test_cosim_writes_progress_lines(no_interval, small_trajectory, tmp_path, capsys):
    pytest.importorskip("mujoco")
    from mcpm_cli.main import main

    code = main(["cosim", "--modules", "1x2", "--trajectory", str(small_trajectory),
                 "--out", str(tmp_path / "cosim")])
    err = capsys.readouterr().err
    assert code in (0, 1)
    assert PROGRESS_LINE.search(err) and "cosim: " in err and "/24 samples" in err, err


@pytest.mark.slow
def test_bench_paper_quick_writes_progress_lines_and_a_note_per_linprog_case(tmp_path, capfd):
    from mcpm_cli.main import main

    assert main(["bench", "paper", "--quick", "--skip-growth", "--out", str(tmp_path)]) == 0
    err = capfd.readouterr().err
    assert re.search(r"^\[\d\d:\d\d:\d\d \+\d+:\d\d\] 1/\d+ 1x2: least norm", err,
                     re.MULTILINE), err
    assert "performance: linprog, 1x2, T = 50: " in err
    assert err.rstrip().endswith(f"results in {tmp_path}")
