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

from allocator.progress import ProgressBar, ProgressLines, stream_writer, usable_terminal

__all__ = [
    "OUT_ROOT",
    "Progress",
    "Reporter",
    "StageBar",
    "StageLines",
    "stage_display",
    "usable_terminal",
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
stage's message (see :class:`Reporter` for the optional methods it may have), or
``False``/``None`` for silence."""

_PACKAGES = ("numpy", "scipy", "numba", "daqp", "clarabel", "highspy", "piqp", "proxsuite",
             "ortools", "mujoco", "dask", "matplotlib", "mcpm-alloc")
# vector instruction sets that change how the compiled kernels round (results at the limit of
# double precision, such as stage 2's gap at 30,000 samples, differ between machines with them)
_SIMD_FLAGS = ("avx512f", "avx2", "fma")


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
def write_summary(out: Path, stem: str, summary: dict, markdown: str) -> None:
    """``<stem>.json`` (the summary) and ``<stem>.md`` (its table) in ``out``, each replaced
    whole (a reader, or an interruption, never sees half a file)."""
    import json

    from dynamics.textfile import write_text_atomic

    write_text_atomic(out / f"{stem}.json", json.dumps(summary, indent=1, default=json_default))
    write_text_atomic(out / f"{stem}.md", markdown)


def case_outcome(status: str, res, timeout: float, **case) -> dict:
    """The entry of one :func:`run_in_subprocess` case: its result, or ``case`` with a
    ``status`` saying why there is none."""
    if status == "ok":
        return res
    if status == "timeout":
        return {**case, "status": f"not finished in {timeout:.0f} s"}
    return {**case, "status": f"{status}: {str(res)[:120]}"}


def machine_info() -> dict:
    """CPU model and vector instruction sets, cores available and reported, Python, platform
    and package versions."""
    model, simd = "unknown", []
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name") and model == "unknown":
                model = line.split(":", 1)[1].strip()
            elif line.startswith("flags"):
                flags = set(line.split(":", 1)[1].split())
                simd = [f for f in _SIMD_FLAGS if f in flags]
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
    return {"cpu_model": model, "simd": simd, "cores_available": cores,
            "cpu_count": os.cpu_count(),
            "python": platform.python_version(), "platform": platform.platform(),
            "packages": versions}


def machine_markdown(m: dict) -> list[str]:
    """The Markdown lines (machine, packages, blank) describing :func:`machine_info`'s dict."""
    pk = ", ".join(f"{k} {v}" for k, v in m["packages"].items())
    simd = ", ".join(m.get("simd") or ["none of " + "/".join(_SIMD_FLAGS)])
    return [f"Machine: {m['cpu_model']} ({simd}), {m['cores_available']} cores available "
            f"({m['cpu_count']} reported), Python {m['python']}, {m['platform']}.",
            f"Packages: {pk}.", ""]


# ----------------------------------------------------------------------------- progress
class StageLines(ProgressLines):
    """Timestamped progress lines (for logs and terminals without a usable size):
    ``[hh:mm:ss +elapsed] k/total message (ETA m:ss)``.

    A line when a stage starts, but at most one every ``interval`` seconds (a stage that
    starts sooner is told when the line is due, if it still runs); while a stage runs, a
    ``still running`` line whenever ``heartbeat`` seconds have passed without a line. The ETA
    is the remaining work over the rate measured on the stages done
    (:class:`allocator.progress.ProgressMeter`).

    Parameters
    ----------
    stream : text stream, optional
        Default ``sys.stderr`` (at construction).
    heartbeat : float [s]
        Default :data:`allocator.progress.HEARTBEAT`; ``0``: no still-running lines.
    interval : float [s]
        Default :data:`allocator.progress.LINE_INTERVAL`; ``0``: a line for every stage.
    clock : callable, optional
        Seconds of a monotonic clock (default ``time.perf_counter``).
    background : bool
        Write the due lines from a background thread (otherwise at the calls and at
        :meth:`poll`).
    """

    def __init__(self, stream=None, heartbeat: float | None = None,
                 interval: float | None = None, clock=None, background: bool = True):
        self.stream = stream or sys.stderr
        super().__init__(stream_writer(self.stream), heartbeat=heartbeat, interval=interval,
                         clock=clock, background=background)


class StageBar(ProgressBar):
    """A tqdm bar over the work of a run: its share done, the stage ``k/total`` and its
    message and running time, the elapsed time and the ETA (the remaining work over the rate
    measured on the stages done), redrawn every ``interval`` seconds. The bar appears at the
    first stage or once the total is known.

    Parameters
    ----------
    desc : str
        Label of the bar.
    stream : text stream, optional
        Default ``sys.stderr`` (at construction).
    interval : float [s]
        Redraw interval of the background refresh.
    clock : callable, optional
        Seconds of a monotonic clock (default ``time.perf_counter``).
    """

    def __init__(self, desc: str, stream=None, interval: float = 1.0, clock=None):
        super().__init__(desc, stream=stream, interval=interval, leave=True, clock=clock)


def stage_display(desc: str, stream=None):
    """The progress display of a run on ``stream`` (default ``sys.stderr``): a
    :class:`StageBar` on a usable terminal, otherwise :class:`StageLines`."""
    stream = stream or sys.stderr
    if usable_terminal(stream):
        try:
            return StageBar(desc, stream)
        except ImportError:
            pass
    return StageLines(stream)


class Reporter:
    """Stage messages of a benchmark run; a context manager that closes its display.

    Parameters
    ----------
    progress : bool, callable or None
        ``True``: :class:`StageLines` on stderr; a callable receives each stage's message
        (and the final one); ``False`` or ``None``: silent. A callable that also has
        ``stage(msg, work)``, ``set_total(n, work)``, ``skip(n, work)``, ``note(msg)``,
        ``done(msg)`` or ``close()`` (:class:`StageBar`, :class:`StageLines`) is told each
        stage's weight, the number of stages and their total weight, the stages that will not
        run, notes and the end of the run.
    total : int, optional
        Number of stages the run will report.
    work : float, optional
        Their total weight (default ``total``: one each); the ETA is the remaining weight
        over the rate measured on the stages done.
    """

    def __init__(self, progress: Progress, total: int | None = None,
                 work: float | None = None):
        self.t0 = time.perf_counter()
        if callable(progress):
            self._display = progress
        elif progress:
            self._display = StageLines()
        else:
            self._display = None
        if total is not None:
            if work is None:
                self._send("set_total", total)
            else:
                self._send("set_total", total, work)

    def _send(self, name: str, *args) -> bool:
        """Call the display's method ``name`` if it has one; whether it had."""
        func = getattr(self._display, name, None)
        if func is None:
            return False
        func(*args)
        return True

    def __call__(self, msg: str, work: float = 1.0) -> None:
        """A stage of weight ``work`` starts (the one before it has finished)."""
        if self._display is not None and not self._send("stage", msg, work):
            self._display(msg)

    def skip(self, n: int = 1, work: float | None = None) -> None:
        """``n`` of the planned stages, of total weight ``work`` (default ``n``), will not
        run."""
        if work is None:
            self._send("skip", n)
        else:
            self._send("skip", n, work)

    def note(self, msg: str) -> None:
        """A line outside the stages (what a long stage found, at its end); displays without
        ``note`` do not get it."""
        self._send("note", msg)

    def done(self, msg: str) -> None:
        """The run has finished: the last message."""
        if self._display is not None and not self._send("done", msg):
            self._display(msg)
        self._display = None

    def close(self) -> None:
        """Stop the display (idempotent; :meth:`done` closes it too)."""
        self._send("close")
        self._display = None

    def __enter__(self) -> Reporter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def elapsed(self) -> float:
        """Seconds since the reporter was made."""
        return time.perf_counter() - self.t0
