"""The Dask cluster of a study: opened, checked and shut down without noise.

:func:`open_client` yields a :class:`distributed.Client` on one of three clusters and closes
what it opened, whether the study ends, fails or is interrupted:

* the embedded :class:`distributed.LocalCluster` (worker processes on this machine);
* a running scheduler at an address: first asked, within ``connect_timeout`` seconds, who it
  is (:func:`identify_scheduler`), so that nothing listening, a server that is not Dask's and a
  Dask worker's address are each one :class:`SchedulerError` naming the address instead of a
  long wait, a hang or an absurd allocation;
* a client the caller owns (used, never closed).

Signals. The embedded cluster is started with SIGINT and SIGHUP blocked in the calling thread,
so its event-loop thread and its worker processes inherit them blocked: Ctrl-C in a terminal
(which signals the whole process group) reaches only this process, whose main thread raises
:class:`KeyboardInterrupt` and shuts the cluster down in order. While the cluster starts and
while it shuts down, SIGINT, SIGTERM and SIGHUP are held (:func:`held_signals`) and acted on
when that step is over: a start or a shutdown is never cut in half.

Shutdown, in this order: the client is closed (the scheduler releases its tasks), the worker
processes are stopped (asked, and killed after :data:`STOP_GRACE` ``* 0.8`` seconds if a case
is still running: its result is no longer wanted), then the scheduler. Dask's loggers are
silenced while it happens (:func:`silenced_dask`; not with ``verbose``): a cluster stopped
under running tasks reports closed connections and lost tasks that say nothing to a user.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import os
import signal
import socket
import threading

__all__ = ["SchedulerError", "open_client", "identify_scheduler", "held_signals",
           "silenced_dask", "CONNECT_TIMEOUT", "STOP_GRACE"]

CONNECT_TIMEOUT = 5.0
"""Default seconds a scheduler at an address has to accept the connection, and again to
answer who it is."""
STOP_GRACE = 1.0
"""Seconds an embedded worker process is given to stop (killed after 80 % of it)."""
_CLOSE_TIMEOUT = 30.0
"""Safety net of the client's and the cluster's close [s]; they take far less."""

_HELD = tuple(getattr(signal, name) for name in ("SIGINT", "SIGTERM", "SIGHUP")
              if hasattr(signal, name))
_INHERITED_BLOCKED = tuple(getattr(signal, name) for name in ("SIGINT", "SIGHUP")
                           if hasattr(signal, name))
"""The signals a terminal sends to its whole foreground process group."""
_DASK_LOGGERS = ("distributed", "tornado", "asyncio", "bokeh")


class SchedulerError(ConnectionError):
    """No Dask scheduler answers at the address given: nothing listens there, the server there
    does not speak Dask's protocol or is not a scheduler, or it did not answer in time. The
    message begins with the address."""

    def __init__(self, address: str, reason: str):
        super().__init__(f"{address}: {reason}")
        self.address = address
        self.reason = reason


# ----------------------------------------------------------------------------- signals
def _start_resource_tracker() -> None:
    """Start :mod:`multiprocessing`'s resource tracker now if it is not running.

    The tracker is started by the first semaphore a process creates. Started from a thread
    that blocks SIGINT (the cluster's event loop creating a worker's queues), it unblocks
    SIGINT and SIGTERM in that thread once it is launched (CPython's
    ``resource_tracker.ensure_running`` unblocks them rather than restoring the mask), and
    the worker processes started from there would get Ctrl-C again.
    """
    with contextlib.suppress(Exception):
        from multiprocessing import resource_tracker

        resource_tracker.ensure_running()


@contextlib.contextmanager
def held_signals(act: bool = True, block_inherited: bool = False):
    """SIGINT, SIGTERM and SIGHUP held back for the duration, then acted on.

    A signal that arrives meanwhile is recorded; when the block ends normally and ``act`` is
    true, the first one is raised again (:func:`signal.raise_signal`) under the handlers that
    were in place, so Ctrl-C raises :class:`KeyboardInterrupt` right after the block. When the
    block raises, or ``act`` is false (an interruption is already under way), it is dropped.
    With ``block_inherited``, SIGINT and SIGHUP are also blocked in this thread for the
    duration, so that the threads and processes started meanwhile keep them blocked.

    Only the main thread can set signal handlers; in another thread this does nothing.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    caught: list[int] = []

    def hold(signum, frame):
        caught.append(signum)

    previous = {}
    for sig in _HELD:
        with contextlib.suppress(OSError, ValueError):
            previous[sig] = signal.signal(sig, hold)
    mask = None
    if block_inherited and hasattr(signal, "pthread_sigmask"):
        _start_resource_tracker()
        mask = signal.pthread_sigmask(signal.SIG_BLOCK, _INHERITED_BLOCKED)
    try:
        yield
    finally:
        if mask is not None:  # a signal pending meanwhile is delivered to hold() here
            signal.pthread_sigmask(signal.SIG_SETMASK, mask)
        for sig, handler in previous.items():
            signal.signal(sig, signal.SIG_DFL if handler is None else handler)
    if caught and act:
        signal.raise_signal(caught[0])


# ----------------------------------------------------------------------------- logging
@contextlib.contextmanager
def silenced_dask(enabled: bool = True):
    """Every logger of Dask and of its event loop (``distributed.*``, ``tornado.*``,
    ``asyncio``, ``bokeh``) above CRITICAL for the duration; restored after."""
    if not enabled:
        yield
        return
    names = {n for n in list(logging.root.manager.loggerDict)
             if n.split(".")[0] in _DASK_LOGGERS} | set(_DASK_LOGGERS)
    saved = {n: logging.getLogger(n).level for n in names}
    for n in names:
        logging.getLogger(n).setLevel(logging.CRITICAL + 1)
    try:
        yield
    finally:
        for n, level in saved.items():
            logging.getLogger(n).setLevel(level)


# ----------------------------------------------------------------------------- scheduler
def _reason(err: BaseException | None, timeout: float) -> str:
    """Why no connection was made, from the last attempt's error (and its causes)."""
    chain, seen = [], err
    while seen is not None and seen not in chain:
        chain.append(seen)
        seen = seen.__cause__ or seen.__context__
    for cause in chain:
        if isinstance(cause, ConnectionRefusedError) or "refused" in str(cause).lower():
            return f"connection refused (nothing listens there; tried for {timeout:g} s)"
        if isinstance(cause, socket.gaierror):
            return "the host name does not resolve"
    if err is None or isinstance(err, TimeoutError | asyncio.TimeoutError):
        return f"no connection within {timeout:g} s"
    text = " ".join(str(err).split()) or type(err).__name__
    return f"no connection within {timeout:g} s ({text})"


async def _identify(address: str, timeout: float) -> dict:
    from distributed.comm import CommClosedError, parse_address
    from distributed.comm.registry import get_backend

    try:
        scheme, location = parse_address(address)
        connector = get_backend(scheme).get_connector()
    except (ValueError, TypeError) as err:
        raise SchedulerError(address, f"not a scheduler address ({err})") from None
    loop = asyncio.get_running_loop()
    deadline = loop.time() + timeout
    last: BaseException | None = None
    pause = 0.05
    while True:  # a refused connection is tried again: a scheduler may be starting
        left = deadline - loop.time()
        if left <= 0:
            raise SchedulerError(address, _reason(last, timeout))
        try:
            comm = await asyncio.wait_for(connector.connect(location, deserialize=True), left)
            break
        except TimeoutError as err:
            last = err
        except OSError as err:
            last = err
            await asyncio.sleep(min(pause, max(deadline - loop.time(), 0.0)))
            pause = min(2 * pause, 0.5)
        except ValueError as err:  # a location the transport cannot use
            raise SchedulerError(address, f"not a scheduler address ({err})") from None
    not_dask = "the server there does not speak Dask's protocol: not a Dask scheduler"

    async def converse():
        await comm.write(comm.handshake_info())
        await comm.read()  # the peer's handshake
        await comm.write({"op": "identity", "reply": True})
        answer = await comm.read()
        with contextlib.suppress(Exception):
            await comm.write({"op": "close", "reply": False})
        return answer

    try:
        reply = await asyncio.wait_for(converse(), timeout)
    except TimeoutError:
        raise SchedulerError(address, f"a server accepts connections there but did not answer "
                             f"Dask's handshake within {timeout:g} s: not a Dask scheduler, "
                             f"or one too busy to answer in time") from None
    except CommClosedError:
        raise SchedulerError(address, "the server there closed the connection without a Dask "
                             "handshake: not a Dask scheduler") from None
    except (MemoryError, Exception):  # noqa: BLE001 - garbage read as frame sizes and data
        raise SchedulerError(address, not_dask) from None
    finally:
        comm.abort()
    if not isinstance(reply, dict) or "type" not in reply:
        raise SchedulerError(address, not_dask)
    if reply["type"] != "Scheduler":
        raise SchedulerError(address, f"a Dask {reply['type']} answers there, not a scheduler "
                             f"(give the scheduler's address)")
    return reply


def identify_scheduler(address: str, timeout: float = CONNECT_TIMEOUT) -> dict:
    """Ask the server at ``address`` who it is; returns a Dask scheduler's identity.

    The connection must be accepted within ``timeout`` seconds (a refused one is tried again
    until then), and the server's handshake and its answer within ``timeout`` seconds more.

    Raises
    ------
    SchedulerError
        Not an address, nothing listens there, the server there does not speak Dask's protocol
        (it is silent, or what it sends is not Dask's framing), or it is a Dask worker or nanny.
    """
    if timeout <= 0:
        raise ValueError(f"connect timeout must be > 0, got {timeout}")
    try:
        asyncio.get_running_loop()
    except RuntimeError:  # no event loop in this thread: the usual case
        return asyncio.run(_identify(address, float(timeout)))
    # an event loop runs in this thread (a notebook): ask from a thread of its own
    outcome: dict = {}

    def ask() -> None:
        try:
            outcome["identity"] = asyncio.run(_identify(address, float(timeout)))
        except BaseException as err:  # noqa: BLE001 - raised in the caller's thread
            outcome["error"] = err

    thread = threading.Thread(target=ask, name="identify-scheduler", daemon=True)
    thread.start()
    thread.join()
    if "error" in outcome:
        raise outcome["error"]
    return outcome["identity"]


# ----------------------------------------------------------------------------- the client
async def _stop_workers(workers, grace: float) -> None:
    await asyncio.gather(*(w.close(timeout=grace, reason="study-closing") for w in workers),
                         return_exceptions=True)


def _shut_down(client, cluster, *, quiet: bool, act: bool) -> None:
    """Close ``client``, then the embedded ``cluster``'s workers, then its scheduler."""
    with held_signals(act=act), silenced_dask(quiet):
        if client is not None:
            with contextlib.suppress(Exception):
                client.close(timeout=_CLOSE_TIMEOUT)
        if cluster is not None:
            with contextlib.suppress(Exception):
                cluster.sync(_stop_workers, list(cluster.workers.values()), STOP_GRACE)
            with contextlib.suppress(Exception):
                cluster.close(timeout=_CLOSE_TIMEOUT)


@contextlib.contextmanager
def open_client(scheduler: str | None, client, n_workers: int, verbose: bool,
                connect_timeout: float = CONNECT_TIMEOUT):
    """``(client, n_workers, scheduler name)`` of the cluster to use; closes what it opened.

    The scheduler name is ``"client"`` (the caller's client), the address given, or
    ``"local"`` (an embedded cluster of ``n_workers`` processes, one thread each).

    Raises
    ------
    SchedulerError
        ``scheduler`` given and no Dask scheduler answers there (:func:`identify_scheduler`).
    """
    if client is not None:
        yield client, len(client.scheduler_info().get("workers", {})), "client"
        return
    from distributed import Client, LocalCluster

    saved = dict(os.environ)
    cluster = c = None
    aborted = False
    try:
        if scheduler is not None:
            identify_scheduler(scheduler, connect_timeout)
            with held_signals():
                try:
                    c = Client(scheduler, timeout=connect_timeout)
                    workers = len(c.scheduler_info().get("workers", {}))
                except OSError as err:
                    raise SchedulerError(scheduler, _reason(err, connect_timeout)) from None
            yield c, workers, scheduler
        else:
            with held_signals(block_inherited=True):
                cluster = LocalCluster(n_workers=n_workers, threads_per_worker=1,
                                       processes=True, dashboard_address=":0",
                                       scheduler_port=0,
                                       # a worker's own errors (a heartbeat to a scheduler
                                       # that is shutting down) are not the study's: a case
                                       # that fails comes back to the client as its result
                                       silence_logs=logging.WARNING if verbose
                                       else logging.CRITICAL)
                c = Client(cluster)
            yield c, n_workers, "local"
    except BaseException:
        aborted = True
        raise
    finally:
        _shut_down(c, cluster, quiet=not verbose, act=not aborted)
        # the nanny writes its pre-spawn variables into this process's os.environ
        for k in set(os.environ) - set(saved):
            os.environ.pop(k, None)
        os.environ.update(saved)
