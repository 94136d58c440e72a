"""Interruption and termination: Ctrl-C (SIGINT), SIGTERM and SIGHUP end every command with one
``error:`` line and their exit code (130, 143, 129), no traceback and no partial output; a
study on Dask shuts its cluster down quietly (no Dask log line, no leaked semaphore, no worker
process left) and keeps its finished cases in the cache.

The signals are sent when the process is in a known state (a handler installed, a case in the
cache, CPU time spent in a solve), never after a sleep; a timeout on waiting is only a safety
net against a hang."""

from __future__ import annotations

import signal

import psutil
import pytest
from _cli import one_error_line, run
from _processes import SAFETY, blocks, catches, dask_workers, running, start, wait_until

EXPECTED = {signal.SIGINT: (130, "error: interrupted"),
            signal.SIGTERM: (143, "error: terminated"),
            signal.SIGHUP: (129, "error: hung up")}
NOISE = ("Traceback", "distributed", "tornado", "leaked", "Exception ignored", "Warning",
         "resource_tracker")


def _cache_files(folder):
    return sorted(p.name for p in folder.rglob("*.json"))


# ----------------------------------------------------------------------------- every command
COMMANDS = ("model", "trajectory", "allocate", "search-w", "cosim", "bench", "study faults",
            "study sizing")


def _commands(tmp):
    return {
        "model": ["model"],
        "trajectory": ["trajectory", "--out", str(tmp / "t.csv")],
        "allocate": ["allocate", "--method", "mp", "--out", str(tmp / "f.csv")],
        "search-w": ["search-w", "--max-mutation", "3"],
        "cosim": ["cosim"],
        "bench": ["bench", "paper", "--quick"],
        "study faults": ["study", "faults", "--out", str(tmp / "faults")],
        "study sizing": ["study", "sizing", "--out", str(tmp / "sizing")],
    }


@pytest.mark.parametrize("signum", list(EXPECTED), ids=lambda s: signal.Signals(s).name)
@pytest.mark.parametrize("phase", ["parsing", "running"])
@pytest.mark.parametrize("command", COMMANDS)
def test_a_signal_ends_every_command_with_its_code_and_one_line(command, phase, signum,
                                                                tmp_path, capfd, monkeypatch):
    """The signal is raised inside ``mcpm`` (``signal.raise_signal``) while it parses the
    command line, or as the command starts its work; either way the command ends with the
    signal's exit code and its one line, prints nothing on stdout and writes no file."""
    import mcpm_cli.extras
    import mcpm_cli.main

    code_expected, line = EXPECTED[signum]
    if signum != signal.SIGINT and signal.getsignal(signum) is not signal.SIG_DFL:
        pytest.skip(f"{signal.Signals(signum).name} is not at its default in this runner")
    if phase == "parsing":
        build = mcpm_cli.main.build_parser

        def parser_then_signal():
            parser = build()
            signal.raise_signal(signum)
            return parser

        monkeypatch.setattr(mcpm_cli.main, "build_parser", parser_then_signal)
    else:
        monkeypatch.setattr(mcpm_cli.extras, "require", lambda name: signal.raise_signal(signum))
    before = signal.getsignal(signal.SIGTERM)
    code, out, err = run(_commands(tmp_path)[command], capfd)
    assert code == code_expected
    assert one_error_line(err) == line
    assert out == "" and not list(tmp_path.iterdir())
    assert signal.getsignal(signal.SIGTERM) == before  # main() restores the handlers


def test_an_ignored_termination_signal_stays_ignored(tmp_path, capfd):
    """A signal the parent set to be ignored (``nohup`` ignores SIGHUP) is not handled."""
    previous = signal.signal(signal.SIGHUP, signal.SIG_IGN)
    try:
        code, out, err = run(["trajectory", "--samples", "10", "--out",
                              str(tmp_path / "t.csv")], capfd)
        assert signal.getsignal(signal.SIGHUP) is signal.SIG_IGN
    finally:
        signal.signal(signal.SIGHUP, previous)
    assert code == 0 and (tmp_path / "t.csv").exists()


# ----------------------------------------------------------------------------- a long solve
@pytest.mark.slow
@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM],
                         ids=lambda s: signal.Signals(s).name)
def test_a_signal_ends_a_long_solve_without_a_partial_file(signum, tmp_path):
    """2 x 2 on 20,000 samples, whole trajectory (about a minute, both stages in threads):
    the signal, sent once the solve has used 4 s of CPU, ends it with one error line (after
    the memory note and the progress lines of the solve so far) and its exit code, and no
    force file or temporary file is left."""
    from mcpm_cli.main import main

    traj = tmp_path / "t.csv"
    assert main(["trajectory", "--samples", "20000", "--out", str(traj)]) == 0
    out = tmp_path / "f.csv"
    proc = start(["allocate", "--modules", "2x2", "--trajectory", str(traj), "--method",
                  "penalty", "--w", "500", "--horizon", "trajectory", "--out", str(out)])
    child = psutil.Process(proc.pid)
    wait_until(lambda: catches(proc.pid, signal.SIGTERM) and sum(child.cpu_times()[:2]) >= 4.0,
               proc, "4 s of CPU in the solve")
    proc.send_signal(signum)
    _, err = proc.communicate(timeout=SAFETY)
    code, line = EXPECTED[signum]
    assert proc.returncode == code, err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert lines[-1] == line, err  # after the solve's progress lines (stderr is a pipe)
    assert all(ln.startswith(("INFO allocator.progress: ", "note: ")) for ln in lines[:-1]), err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["t.csv"]


# ----------------------------------------------------------------------------- a study on Dask
@pytest.mark.slow
@pytest.mark.parametrize("signum,group", [
    (signal.SIGINT, False), (signal.SIGINT, True), (signal.SIGTERM, False),
    (signal.SIGTERM, True)], ids=["SIGINT", "SIGINT-group", "SIGTERM", "SIGTERM-group"])
def test_a_signal_ends_a_study_quietly_with_its_finished_cases_cached(signum, group, tmp_path):
    """A fault study on 2 embedded workers, signalled once its first case is in the cache: to
    mcpm alone (``kill PID``), or to its whole process group as a terminal's Ctrl-C and a
    service manager's stop do. It exits with the signal's code; stderr is the progress lines
    then one error line, with nothing from Dask and no leaked-semaphore warning; the finished
    cases are in the cache, no table is written and no worker process is left."""
    out = tmp_path / "study"
    proc = start(["study", "faults", "--modules", "2x2", "--samples", "400", "--methods",
                  "minmax,penalty", "--workers", "2", "--out", str(out)], process_group=0)
    wait_until(lambda: _cache_files(out) and len(dask_workers(proc.pid)) == 2, proc,
               "a finished case and 2 workers")
    workers = dask_workers(proc.pid)
    # the terminal's Ctrl-C reaches mcpm only: its workers are stopped by it, in order
    assert all(blocks(pid, signal.SIGINT) and blocks(pid, signal.SIGHUP) for pid in workers)
    done = set(_cache_files(out))
    if group:
        import os

        os.killpg(proc.pid, signum)
    else:
        proc.send_signal(signum)
    _, err = proc.communicate(timeout=SAFETY)
    code, line = EXPECTED[signum]
    assert proc.returncode == code, err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert lines[-1] == line, err
    assert all(ln.startswith("[") for ln in lines[:-1]), err  # progress: one line per case
    assert not any(word in err for word in NOISE), err
    assert done <= set(_cache_files(out))
    assert not (out / "faults.csv").exists() and not list(out.rglob("*.tmp"))
    assert not [pid for pid in workers if running(pid)]


def test_held_signals_act_after_the_block_and_drop_during_a_failure():
    """:func:`studies.cluster.held_signals`: a signal during the block is acted on when it
    ends (here KeyboardInterrupt), dropped when the block fails or ``act`` is false."""
    from studies.cluster import held_signals

    before = signal.getsignal(signal.SIGINT)
    with pytest.raises(KeyboardInterrupt):
        with held_signals():
            signal.raise_signal(signal.SIGINT)
            reached = True
    assert reached
    with pytest.raises(ValueError):
        with held_signals():
            signal.raise_signal(signal.SIGINT)
            raise ValueError("the block's own failure")
    with held_signals(act=False):
        signal.raise_signal(signal.SIGINT)
    assert signal.getsignal(signal.SIGINT) is before
