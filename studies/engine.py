"""Run independent cases on Dask, one task per case, with an on-disk cache that resumes.

:func:`run_cases` looks every case up in the cache first (``<cache_dir>/<key[:2]>/<key>.json``,
keyed by the case's content, :func:`studies.cases.case_key`), submits one task per case that
is not there, gathers the results as they complete (:func:`distributed.as_completed`) and
writes each to the cache as it arrives (temporary file and :func:`os.replace`, so a cache file
is whole or absent). A rerun therefore computes only what is missing, and an interrupted study
resumes where it stopped.

* Cache integrity: an entry holds the SHA-256 of its key and its row (:func:`entry_checksum`).
  An entry that does not match it (edited by hand, damaged), that holds another case's key or
  that is not JSON is not used: the case is computed again and the entry replaced, and the
  report and the first progress event name it (``rejected``).
* Cluster (:mod:`studies.cluster`): by default an embedded :class:`distributed.LocalCluster` of
  ``min(cases, cores)`` worker processes with one thread each (never more workers than the
  cores this process may use); ``scheduler="tcp://host:8786"`` connects to a running cluster
  instead, after checking within ``connect_timeout`` seconds that a Dask scheduler answers
  there, and ``client=`` uses a :class:`distributed.Client` the caller owns.
* Threads: each task runs with its BLAS and OpenMP pools limited to one thread
  (:func:`threadpoolctl.threadpool_limits`), and the embedded workers start with
  ``OMP_NUM_THREADS=OPENBLAS_NUM_THREADS=MKL_NUM_THREADS=1``, so ``w`` workers use ``w`` cores.
* Failures: an exception inside a case is caught in the task and comes back as a failed
  :class:`CaseOutcome` with its error; the other cases go on. Failed cases are not cached (a
  rerun tries them again).
* Interruption: :class:`KeyboardInterrupt` (or any exception) while the cases run ends the run
  at once: the cases finished so far are in the cache, the embedded cluster is shut down in
  order and quietly (:mod:`studies.cluster`), and the exception is passed on.
* Logging: Dask's own loggers (``distributed``) are set to ERROR unless ``verbose``, and
  silenced while a cluster shuts down; Python warnings raised inside a case are recorded in
  its cache file, not printed.

Dask is imported when the first case has to be computed, never at import.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import logging
import os
import tempfile
import time
import uuid
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from .cases import canonical_json
from .cluster import CONNECT_TIMEOUT, SchedulerError, held_signals, open_client

__all__ = ["Task", "CaseOutcome", "EngineReport", "ProgressEvent", "run_cases", "usable_cores",
           "entry_checksum", "SchedulerError", "CACHE_FORMAT"]

_log = logging.getLogger(__name__)

CACHE_FORMAT = 2
"""Version of the cache files' layout; an entry of another version is not read (its case is
computed again)."""
_THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS",
                "NUMEXPR_NUM_THREADS", "NUMBA_NUM_THREADS")


@dataclass(frozen=True)
class Task:
    """One case to run.

    Attributes
    ----------
    key : str
        Content key of the case's inputs (:func:`studies.cases.case_key`).
    label : str
        Short name for progress and messages (``"leg f12_3"``).
    payload : object
        What the solve function receives (picklable).
    inputs : dict
        JSON description of the inputs, stored beside the result in the cache.
    """

    key: str
    label: str
    payload: object
    inputs: dict = field(default_factory=dict, compare=False)


@dataclass(frozen=True)
class CaseOutcome:
    """The result of one case.

    Attributes
    ----------
    key, label : str
    ok : bool
        Whether the solve function returned (``False``: it raised; see ``error``).
    row : dict or None
        What the solve function returned (JSON data).
    error : str or None
        ``"ExceptionType: message"`` of a failed case.
    seconds : float
        Wall-clock time of the case inside its task [s].
    cached : bool
        Taken from the cache, not computed in this run.
    """

    key: str
    label: str
    ok: bool
    row: dict | None
    error: str | None
    seconds: float
    cached: bool = False


@dataclass(frozen=True)
class ProgressEvent:
    """What a progress callback receives after each case.

    Attributes
    ----------
    done, total : int
        Cases finished (cached included) and cases in the study.
    cached : int
        Cases taken from the cache.
    failed : int
        Failed cases so far.
    label : str
        The case that just finished (``""`` for the first event, sent before any computing).
    ok : bool
    rejected : tuple of (str, str)
        First event only: ``(label, why)`` of every cache entry found but not used (see
        :attr:`EngineReport.rejected`); those cases are computed again.
    """

    done: int
    total: int
    cached: int
    failed: int
    label: str = ""
    ok: bool = True
    rejected: tuple = ()


@dataclass(frozen=True)
class EngineReport:
    """The outcome of :func:`run_cases`.

    Attributes
    ----------
    outcomes : tuple of (CaseOutcome or None)
        In the order of the tasks; ``None`` for a case not run (``complete`` is ``False``).
    computed : int
        Cases computed in this run (failed ones included).
    cached : int
        Cases taken from the cache.
    failed : int
        Failed cases.
    complete : bool
        Every case has an outcome (``False`` when ``limit`` stopped the run).
    n_workers : int
        Workers of the cluster used (0 when nothing was computed).
    wall_time : float [s]
    scheduler : str
        ``"local"`` (embedded cluster), the address given, ``"client"`` or ``"none"``.
    rejected : tuple of (str, str)
        ``(label, why)`` of every cache entry found but not used: its value does not match
        its checksum, it holds another case, or it is not JSON. Those cases were computed
        again (or, past ``limit``, are pending).
    """

    outcomes: tuple
    computed: int
    cached: int
    failed: int
    complete: bool
    n_workers: int
    wall_time: float
    scheduler: str
    rejected: tuple = ()


# ----------------------------------------------------------------------------- cores, cache
def usable_cores() -> int:
    """Cores this process may run on (its CPU affinity), at least 1."""
    try:
        return max(len(os.sched_getaffinity(0)), 1)
    except AttributeError:  # not Linux
        return max(os.cpu_count() or 1, 1)


def _cache_path(cache_dir: Path, key: str) -> Path:
    return cache_dir / key[:2] / f"{key}.json"


def entry_checksum(key: str, row) -> str:
    """SHA-256 (hex) of the canonical JSON (:func:`studies.cases.canonical_json`) of a cache
    entry's key and row: a changed value, or a value moved to another case's entry, no longer
    matches it."""
    return hashlib.sha256(canonical_json({"key": key, "row": row}).encode()).hexdigest()


def _load_cached(cache_dir: Path | None, task: Task) -> tuple[CaseOutcome | None, str | None]:
    """``(outcome, None)`` from the cache, or ``(None, why)`` for an entry found but not used,
    or ``(None, None)`` when there is no entry (absent, or of another :data:`CACHE_FORMAT`)."""
    if cache_dir is None:
        return None, None
    path = _cache_path(cache_dir, task.key)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        return None, None
    except OSError as err:
        return None, f"cannot be read ({err.strerror or err})"
    try:
        data = json.loads(text)
    except ValueError:
        return None, "is not JSON"
    if not isinstance(data, dict):
        return None, "is not a cache entry"
    if data.get("format") != CACHE_FORMAT:
        return None, None
    if data.get("key") != task.key:
        return None, "holds another case"
    if "row" not in data or data.get("checksum") != entry_checksum(task.key, data["row"]):
        return None, "does not match its checksum"
    try:
        seconds = float(data.get("seconds", 0.0))
    except (TypeError, ValueError):
        return None, "does not match its checksum"
    return CaseOutcome(task.key, task.label, True, data["row"], None, seconds,
                       cached=True), None


def _store(cache_dir: Path, task: Task, outcome: CaseOutcome, extra: dict) -> None:
    """Write one successful outcome atomically (temporary file, then :func:`os.replace`)."""
    path = _cache_path(cache_dir, task.key)
    path.parent.mkdir(parents=True, exist_ok=True)
    data = {"format": CACHE_FORMAT, "key": task.key, "label": task.label,
            "inputs": task.inputs, "row": outcome.row,
            "checksum": entry_checksum(task.key, outcome.row), "seconds": outcome.seconds,
            "finished": time.strftime("%Y-%m-%dT%H:%M:%S%z"), **extra}
    fd, tmp = tempfile.mkstemp(prefix=f".{task.key[:8]}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            json.dump(data, fh, indent=1, sort_keys=True, allow_nan=False)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


# ----------------------------------------------------------------------------- the task
def _execute(solve: Callable, payload, shared) -> dict:
    """Run one case in a worker with one BLAS thread; never raises an ``Exception``.

    Returns ``{"ok", "row", "error", "seconds", "warnings", "worker_pid"}``.
    """
    from threadpoolctl import threadpool_limits

    t0 = time.perf_counter()
    with warnings.catch_warnings(record=True) as caught, threadpool_limits(limits=1):
        warnings.simplefilter("always")
        try:
            row = solve(payload, shared)
            ok, error = True, None
        except Exception as err:  # reported as a failed case, the study goes on
            row, ok = None, False
            error = f"{type(err).__name__}: {' '.join(str(err).split())}"
    return {"ok": ok, "row": row, "error": error, "seconds": time.perf_counter() - t0,
            "warnings": [f"{w.category.__name__}: {w.message}" for w in caught[:20]],
            "worker_pid": os.getpid()}


# ----------------------------------------------------------------------------- clusters
@contextlib.contextmanager
def _quiet_dask(verbose: bool):
    """Dask's loggers at ERROR (WARNING with ``verbose``) for the duration, and the worker
    processes' environment: one BLAS/OpenMP thread, the same logging level."""
    import dask
    import distributed  # noqa: F401 - its defaults must be in dask's config before set()

    level = "warning" if verbose else "error"
    names = ("distributed", "distributed.worker", "distributed.scheduler", "distributed.nanny",
             "distributed.core", "distributed.comm", "distributed.batched",
             "distributed.deploy", "distributed.client", "distributed.utils_perf",
             "tornado", "asyncio", "bokeh")
    saved = {n: logging.getLogger(n).level for n in names}
    for n in names:
        logging.getLogger(n).setLevel(logging.WARNING if verbose else logging.ERROR)
    env = dict.fromkeys(_THREAD_VARS, "1")
    env["DASK_LOGGING__DISTRIBUTED"] = level
    env["PYTHONWARNINGS"] = "ignore"
    config = {"distributed.nanny.pre-spawn-environ": env,
              "distributed.admin.system-monitor.gil.enabled": False,
              "logging": {"distributed": level}}
    try:
        with dask.config.set(config):
            yield
    finally:
        for n, lv in saved.items():
            logging.getLogger(n).setLevel(lv)


# ----------------------------------------------------------------------------- run
def run_cases(tasks: Sequence[Task], solve: Callable, shared=None, *,
              cache_dir: str | os.PathLike | None = None, scheduler: str | None = None,
              client=None, n_workers: int | None = None, limit: int | None = None,
              progress: Callable[[ProgressEvent], None] | None = None,
              verbose: bool = False, connect_timeout: float = CONNECT_TIMEOUT) -> EngineReport:
    """Run ``solve(task.payload, shared)`` for every task not in the cache, on Dask.

    Parameters
    ----------
    tasks : sequence of Task
        Keys must be unique.
    solve : callable
        ``solve(payload, shared) -> dict`` (JSON data), a module-level function that the
        workers can import.
    shared : object, optional
        Data every case needs (for example the trajectory's ``J`` and ``b``); scattered once
        (:meth:`distributed.Client.scatter`) and copied by Dask to each worker that needs it.
        Not with ``broadcast=True``: its replication through the scheduler can leave the
        client waiting for ever (dask/distributed#4907).
    cache_dir : path, optional
        Folder of the on-disk cache (created when needed; ``None``: no cache).
    scheduler : str, optional
        Address of a running Dask scheduler (``tcp://host:8786``); default: an embedded
        :class:`~distributed.LocalCluster`.
    client : distributed.Client, optional
        A client the caller owns (not closed here); excludes ``scheduler``.
    n_workers : int, optional
        Workers of the embedded cluster (default ``min(cases to compute, cores)``; more than
        the cores is reduced to the cores).
    limit : int, optional
        Compute at most this many cases in this run, then stop (the others stay pending; the
        report has ``complete=False``). ``0`` only reads the cache.
    progress : callable, optional
        Receives a :class:`ProgressEvent` before the first case is computed and after each
        case.
    verbose : bool
        Let Dask log its warnings (also while a cluster shuts down).
    connect_timeout : float
        With ``scheduler``: seconds the scheduler has to accept the connection, and again to
        answer who it is (:func:`studies.cluster.identify_scheduler`).

    Returns
    -------
    EngineReport

    Raises
    ------
    ValueError
        Duplicate keys, ``client`` together with ``scheduler``, or ``n_workers < 1``.
    SchedulerError
        ``scheduler`` given and no Dask scheduler answers there within ``connect_timeout``
        (raised only when a case has to be computed).
    KeyboardInterrupt
        Passed on (as any exception raised while the cases run) after the embedded cluster is
        shut down, or the pending tasks of the caller's client are cancelled; every case
        finished before it is in the cache.
    """
    t_start = time.perf_counter()
    keys = [t.key for t in tasks]
    if len(set(keys)) != len(keys):
        raise ValueError("run_cases: two tasks have the same key (the same inputs)")
    if client is not None and scheduler is not None:
        raise ValueError("run_cases: give a client or a scheduler address, not both")
    if n_workers is not None and n_workers < 1:
        raise ValueError(f"run_cases: n_workers must be >= 1, got {n_workers}")
    cache = None if cache_dir is None else Path(cache_dir)
    outcomes: dict[str, CaseOutcome] = {}
    rejected = []
    for t in tasks:
        hit, why = _load_cached(cache, t)
        if hit is not None:
            outcomes[t.key] = hit
        elif why is not None:
            rejected.append((t.label, why))
            _log.info("studies: the cache entry of %s %s: computing it again", t.label, why)
    n_cached = len(outcomes)
    todo = [t for t in tasks if t.key not in outcomes]
    if limit is not None:
        todo = todo[:max(int(limit), 0)]
    state = {"failed": 0}

    def tell(label: str = "", ok: bool = True, first: bool = False) -> None:
        if progress is not None:
            progress(ProgressEvent(len(outcomes), len(tasks), n_cached, state["failed"],
                                   label, ok, tuple(rejected) if first else ()))

    tell(first=True)
    used, where = 0, "none"
    if todo:
        cores = usable_cores()
        want = min(len(todo), cores) if n_workers is None else min(n_workers, cores)
        if n_workers is not None and n_workers > cores:
            _log.info("studies: %d workers asked for, %d cores available: using %d",
                      n_workers, cores, cores)
        with _quiet_dask(verbose), open_client(scheduler, client, want, verbose,
                                               connect_timeout) as (c, used, where):
            _compute(c, todo, solve, shared, cache, outcomes, state, tell,
                     release=client is not None)
    ordered = tuple(outcomes.get(k) for k in keys)
    return EngineReport(ordered, len(outcomes) - n_cached, n_cached, state["failed"],
                        all(o is not None for o in ordered), used,
                        time.perf_counter() - t_start, where, tuple(rejected))


def _error_result(err) -> dict:
    """The result of a task that did not return: the worker died, or it could not run."""
    text = " ".join(str(err).split())
    name = type(err).__name__ if isinstance(err, BaseException) else "Error"
    return {"ok": False, "row": None, "seconds": 0.0, "warnings": [],
            "error": f"{name}: {text}" if text else name}


def _compute(client, todo, solve, shared, cache, outcomes, state, tell, release) -> None:
    """Submit ``todo``, gather the results as they complete, store each outcome as it comes.

    The results are gathered by :func:`distributed.as_completed` in the client's event loop,
    so that the main thread only waits on a condition and an interruption never lands inside
    one of Dask's blocking calls. With ``release`` (the caller's client, which stays open),
    the futures still pending and the shared data are cancelled on the way out; the engine's
    own clients are closed, which releases them.
    """
    from distributed import as_completed

    token = uuid.uuid4().hex[:8]
    futures = []
    shared_ref = None
    aborted = False
    try:
        by_key = {}
        with held_signals():
            shared_ref = client.scatter(shared) if shared is not None else None
            for t in todo:
                f = client.submit(_execute, solve, t.payload, shared_ref,
                                  key=f"case-{t.key}-{token}", pure=False, retries=0)
                by_key[f.key] = t
                futures.append(f)
            results = as_completed(futures, with_results=True, raise_errors=False)
        for fut, res in results:
            task = by_key[fut.key]
            if fut.status != "finished" or not isinstance(res, dict):
                # a failed future's result is (type, exception, traceback); a cancelled one's
                # is the CancelledError
                res = _error_result(res[1] if isinstance(res, tuple) and len(res) == 3 else res)
            outcome = CaseOutcome(task.key, task.label, res["ok"], res["row"], res["error"],
                                  float(res["seconds"]))
            if outcome.ok and cache is not None:
                _store(cache, task, outcome, {"warnings": res["warnings"],
                                              "worker_pid": res.get("worker_pid")})
            if not outcome.ok:
                state["failed"] += 1
                _log.info("studies: case %s failed: %s", task.label, outcome.error)
            outcomes[task.key] = outcome
            tell(task.label, outcome.ok)
            fut.release()
    except BaseException:
        aborted = True
        raise
    finally:
        if release:
            with held_signals(act=not aborted):
                pending = [f for f in futures if not f.done()]
                if shared_ref is not None:
                    pending.extend(shared_ref if isinstance(shared_ref, list) else [shared_ref])
                if pending:
                    with contextlib.suppress(Exception):
                        client.cancel(pending)
