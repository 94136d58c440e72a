"""Progress of long benchmark runs: a total and an ETA, a display that keeps moving during a
long stage, and timestamped lines where a bar cannot be drawn (the mechanism itself, with an
injected clock: tests/test_progress_reporting.py)."""

from __future__ import annotations

import io
import re
import time

import pytest

from benchmarks.common import Reporter, StageBar, StageLines, stage_display, usable_terminal


class _Recorder:
    """A display that records what the reporter tells it."""

    def __init__(self):
        self.messages, self.total, self.skipped, self.final = [], None, 0, None
        self.work, self.works, self.skipped_work = None, [], 0.0

    def __call__(self, msg):
        self.stage(msg)

    def stage(self, msg, work=1.0):
        self.messages.append(msg)
        self.works.append(work)

    def set_total(self, n, work=None):
        self.total, self.work = n, work

    def skip(self, n, work=None):
        self.skipped += n
        self.skipped_work += n if work is None else work

    def done(self, msg):
        self.final = msg


class _FakeTerminal(io.StringIO):
    def __init__(self, columns, lines):
        super().__init__()
        self.size = (columns, lines)

    def isatty(self):
        return True

    def fileno(self):
        return 99


def test_lines_carry_the_stage_number_total_clock_and_eta():
    out = io.StringIO()
    with Reporter(StageLines(out, heartbeat=0, interval=0), total=3) as rep:
        for k in range(3):
            rep(f"stage {k}")
            time.sleep(0.01)
        rep.done("done in no time")
    lines = out.getvalue().splitlines()
    assert len(lines) == 4
    stamp = r"^\[\d\d:\d\d:\d\d \+\d+:\d\d\] "
    assert re.match(stamp + r"1/3 stage 0$", lines[0])  # no ETA before a stage has finished
    assert re.match(stamp + r"2/3 stage 1 \(ETA \d+:\d\d\)$", lines[1])
    assert re.match(stamp + r"3/3 stage 2 \(ETA \d+:\d\d\)$", lines[2])
    assert lines[3].endswith("done in no time")


def test_lines_report_a_long_stage_while_it_runs():
    out = io.StringIO()
    with Reporter(StageLines(out, heartbeat=0.05, interval=0), total=2) as rep:
        rep("a long stage")
        time.sleep(0.3)
        rep.done("done")
    text = out.getvalue()
    assert text.count("1/2 still running: a long stage") >= 2


def test_skipped_stages_shorten_the_total():
    out = io.StringIO()
    with Reporter(StageLines(out, heartbeat=0, interval=0), total=5) as rep:
        rep("one")
        rep.skip(3)
        rep("two")
        rep.done("done")
    assert "2/2 two" in out.getvalue()


def test_bar_has_a_total_and_keeps_redrawing_during_a_long_stage():
    out = io.StringIO()
    bar = StageBar("bench", out, interval=0.05)
    with Reporter(bar, total=4) as rep:
        rep("first")
        time.sleep(0.05)
        drawn = out.getvalue().count("\r")
        time.sleep(0.4)  # no message: the background refresh redraws
        assert out.getvalue().count("\r") >= drawn + 3
        rep("second")
        rep.done("done")
    text = out.getvalue()
    assert "/4" in text and "first" in text and "second" in text
    assert text.rstrip().endswith("done")


def test_plain_callables_receive_every_message_and_the_last():
    got = []
    with Reporter(got.append, total=2) as rep:
        rep("a")
        rep("b")
        rep.done("done")
    assert got == ["a", "b", "done"]


@pytest.mark.parametrize("stream, usable", [
    (io.StringIO(), False), (_FakeTerminal(0, 0), False), (_FakeTerminal(120, 40), True),
])
def test_a_bar_only_on_a_terminal_with_a_size(monkeypatch, stream, usable):
    import os

    monkeypatch.setattr(os, "get_terminal_size",
                        lambda fd: os.terminal_size(getattr(stream, "size", (0, 0))))
    assert usable_terminal(stream) is usable
    display = stage_display("bench", stream)
    try:
        assert isinstance(display, StageBar if usable else StageLines)
    finally:
        display.close()


def test_cli_bench_prints_timestamped_lines_when_not_a_terminal(tmp_path, capfd):
    from mcpm_cli.main import main

    assert main(["bench", "coupling", "--lengths", "20", "30", "--out", str(tmp_path)]) == 0
    err = capfd.readouterr().err.splitlines()
    assert re.match(r"^\[\d\d:\d\d:\d\d \+\d+:\d\d\] 1/2 coupling T = 20$", err[0])
    # the second stage has a line of its own only if it starts LINE_INTERVAL after the first
    assert all(re.match(r"^\[.*\] 2/2 coupling T = 30 \(ETA \d+:\d\d\)$", line)
               for line in err[1:-1] if "2/2" in line and "still running" not in line)
    assert err[-1].endswith(f"results in {tmp_path}")


@pytest.mark.slow
def test_paper_stage_count_is_what_the_run_reports(tmp_path):
    """The total of ``mcpm bench paper`` equals the stages the run reports plus the ones it
    skips (a front or growth study cut short by its budget), and so does the total work."""
    from benchmarks import paper

    cfg = paper.BenchmarkConfig.quick()
    rec = _Recorder()
    paper.run_paper_benchmark(tmp_path, config=cfg, progress=rec)
    assert rec.total == paper.stage_count(cfg) > 0
    assert len(rec.messages) + rec.skipped == rec.total
    assert rec.work == pytest.approx(paper.stage_work(cfg))
    assert sum(rec.works) + rec.skipped_work == pytest.approx(rec.work)
    assert rec.final.startswith("done")
