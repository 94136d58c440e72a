"""Running ``mcpm`` as a process from the tests: the command, when it handles a signal, and
its Dask worker processes."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

MCPM = [sys.executable, "-c", "from mcpm_cli.main import entry; entry()"]
"""``mcpm`` as its console script runs it (:func:`mcpm_cli.main.entry`)."""

SAFETY = 240.0
"""Seconds after which a test gives up waiting on a child (a hang, not a slow machine)."""


def start(argv, **kwargs) -> subprocess.Popen:
    """``mcpm argv`` in a new process, stdout and stderr captured as text, SIGINT at its
    default (a child of a shell job that ignores SIGINT would inherit that)."""
    import signal

    kwargs.setdefault("stdout", subprocess.PIPE)
    kwargs.setdefault("stderr", subprocess.PIPE)
    return subprocess.Popen([*MCPM, *argv], text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
                            **kwargs)


def catches(pid: int, signum: int) -> bool:
    """Whether process ``pid`` has a handler for ``signum`` (Linux: ``SigCgt`` of
    ``/proc/PID/status``)."""
    try:
        status = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return False
    for line in status.splitlines():
        if line.startswith("SigCgt:"):
            return bool(int(line.split()[1], 16) >> (signum - 1) & 1)
    return False


def blocks(pid: int, signum: int) -> bool:
    """Whether process ``pid``'s main thread blocks ``signum`` (Linux: ``SigBlk`` of
    ``/proc/PID/status``)."""
    status = Path(f"/proc/{pid}/status").read_text()
    for line in status.splitlines():
        if line.startswith("SigBlk:"):
            return bool(int(line.split()[1], 16) >> (signum - 1) & 1)
    return False


def wait_until(condition, proc: subprocess.Popen, what: str) -> None:
    """Poll ``condition()`` until it holds; fail if ``proc`` ends first (with its output)."""
    deadline = time.monotonic() + SAFETY
    while not condition():
        if proc.poll() is not None:
            out, err = proc.communicate()
            raise AssertionError(f"mcpm ended (exit {proc.returncode}) before {what}:\n{err}")
        if time.monotonic() > deadline:
            proc.kill()
            raise AssertionError(f"no {what} after {SAFETY} s")
        time.sleep(0.05)


def dask_workers(pid: int) -> list[int]:
    """The worker processes (multiprocessing's spawned children) of process ``pid``."""
    import psutil

    try:
        children = psutil.Process(pid).children()
    except psutil.NoSuchProcess:
        return []
    found = []
    for child in children:
        try:
            if "spawn_main" in " ".join(child.cmdline()):
                found.append(child.pid)
        except psutil.Error:
            pass
    return found


def running(pid: int) -> bool:
    """Whether ``pid`` is a live process (a zombie is not)."""
    import psutil

    try:
        return psutil.Process(pid).status() != psutil.STATUS_ZOMBIE
    except psutil.NoSuchProcess:
        return False


def environment(**extra) -> dict:
    """This process's environment with ``extra``; the tests' own Python path kept."""
    env = dict(os.environ)
    env.update(extra)
    return env
