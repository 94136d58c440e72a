"""Helpers shared by the benchmark suites: output folders, the paper problems, timing, cases in
fresh processes, machine description, JSON and progress reporting.

Every suite writes into one folder, by default ``./mcpm-bench/<suite>`` in the current
directory (:func:`default_out_dir`); nothing is written into the installed package.
"""

from __future__ import annotations

import enum
import multiprocessing as mp
import os
import platform
import resource
import sys
import time
from collections.abc import Callable
from importlib import metadata
from pathlib import Path

import numpy as np

__all__ = [
    "OUT_ROOT",
    "Progress",
    "Reporter",
    "default_out_dir",
    "json_default",
    "load_problem",
    "machine_info",
    "machine_markdown",
    "maxrss_mb",
    "prepare_out_dir",
    "run_in_subprocess",
    "timed",
]

OUT_ROOT = "mcpm-bench"
"""Folder, relative to the current directory, that holds one sub-folder per suite."""

Progress = bool | Callable[[str], None] | None
"""A progress argument: ``True`` for timestamped lines on stderr, a callable that receives each
stage's message, or ``False``/``None`` for silence."""

_PACKAGES = ("numpy", "scipy", "daqp", "clarabel", "highspy", "matplotlib", "mcpm-alloc")


# ----------------------------------------------------------------------------- output
def default_out_dir(suite: str) -> Path:
    """``./mcpm-bench/<suite>``, resolved against the current directory when called."""
    return Path.cwd() / OUT_ROOT / suite


def prepare_out_dir(out_dir, suite: str) -> Path:
    """``out_dir`` (or :func:`default_out_dir` of ``suite`` if ``None``), created if missing."""
    out = default_out_dir(suite) if out_dir is None else Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    return out


def json_default(o):
    """``default=`` of :func:`json.dumps`: numpy scalars and arrays as Python values, enums
    by value, anything else as its string."""
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, enum.Enum):
        return o.value
    return str(o)


# ----------------------------------------------------------------------------- problems
def load_problem(layout: str, T: int | None = None, prefix: int | None = None):
    """The paper's allocation problem for ``layout`` on the trajectory of Eq. (27).

    Parameters
    ----------
    layout : str
        ``"MxN"`` module layout of :func:`dynamics.paper_model` (e.g. ``"2x2"``).
    T : int, optional
        Resample the trajectory to ``T`` samples (default: its 628 samples).
    prefix : int, optional
        Keep only the first ``prefix`` samples.

    Returns
    -------
    allocator.AllocationProblem
        ``J: (T, 6, n)``, ``b: (T, 6)`` [N, N·m] and the sample times ``t`` [s].
    """
    from allocator import AllocationProblem
    from dynamics import inverse_dynamics, paper_model, paper_trajectory

    traj = paper_trajectory()
    if T is not None and T != len(traj):
        traj = traj.resample(T)
    dyn = inverse_dynamics(paper_model(layout), traj)
    J, b, t = dyn.J, dyn.b, dyn.t
    if prefix is not None:
        J, b, t = J[:prefix], b[:prefix], t[:prefix]
    return AllocationProblem(J, b, t=t)


# ----------------------------------------------------------------------------- timing
def timed(func, *args, **kwargs):
    """``(func(*args, **kwargs), wall-clock seconds)``."""
    t0 = time.perf_counter()
    out = func(*args, **kwargs)
    return out, time.perf_counter() - t0


def maxrss_mb() -> float:
    """Peak resident set size of this process so far [MB] (Linux ``ru_maxrss`` is in KiB)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _child_main(conn, func, args):
    try:
        conn.send(("ok", func(*args)))
    except Exception as err:  # noqa: BLE001 - reported to the parent
        conn.send(("error", f"{type(err).__name__}: {err}"))
    finally:
        conn.close()


def run_in_subprocess(func: Callable, args: tuple, timeout: float) -> tuple[str, object]:
    """Run ``func(*args)`` in a freshly spawned process, with a timeout.

    Parameters
    ----------
    func : callable
        A module-level function of an importable module (it is pickled by reference).
    args : tuple
        Picklable arguments.
    timeout : float [s]
        The child is killed if it has not answered by then.

    Returns
    -------
    (status, value)
        ``("ok", result)``, ``("error", message)`` or ``("timeout", None)``.
    """
    ctx = mp.get_context("spawn")
    rx, tx = ctx.Pipe(duplex=False)
    proc = ctx.Process(target=_child_main, args=(tx, func, args), daemon=True)
    proc.start()
    tx.close()
    try:
        out = rx.recv() if rx.poll(timeout) else ("timeout", None)
    except EOFError:
        out = ("error", f"child exited with code {proc.exitcode}")
    proc.join(2.0)
    if proc.is_alive():
        proc.kill()
        proc.join()
    return out


# ----------------------------------------------------------------------------- machine
def machine_info() -> dict:
    """CPU model, cores available and reported, Python, platform and package versions."""
    model = "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:
        cores = os.cpu_count()
    versions = {}
    for pkg in _PACKAGES:
        try:
            versions[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            versions[pkg] = "not installed"
    return {"cpu_model": model, "cores_available": cores, "cpu_count": os.cpu_count(),
            "python": platform.python_version(), "platform": platform.platform(),
            "packages": versions}


def machine_markdown(m: dict) -> list[str]:
    """The Markdown lines (machine, packages, blank) describing :func:`machine_info`'s dict."""
    pk = ", ".join(f"{k} {v}" for k, v in m["packages"].items())
    return [f"Machine: {m['cpu_model']}, {m['cores_available']} cores available "
            f"({m['cpu_count']} reported), Python {m['python']}, {m['platform']}.",
            f"Packages: {pk}.", ""]


# ----------------------------------------------------------------------------- progress
class Reporter:
    """Stage messages of a benchmark run.

    Parameters
    ----------
    progress : bool, callable or None
        ``True``: one timestamped line per stage on stderr; a callable receives each message;
        ``False`` or ``None``: silent.
    """

    def __init__(self, progress: Progress):
        self.t0 = time.perf_counter()
        if callable(progress):
            self._func = progress
        elif progress:
            self._func = self._line
        else:
            self._func = None

    def _line(self, msg: str) -> None:
        print(f"[{self.elapsed():7.1f} s] {msg}", file=sys.stderr, flush=True)

    def __call__(self, msg: str) -> None:
        if self._func is not None:
            self._func(msg)

    def elapsed(self) -> float:
        """Seconds since the reporter was made."""
        return time.perf_counter() - self.t0
