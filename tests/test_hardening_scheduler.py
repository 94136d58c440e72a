"""``mcpm study --scheduler ADDRESS`` where no Dask scheduler answers: a closed port, a server
that accepts and says nothing, an HTTP server, a server that greets with its own banner (read
by Dask as an absurd frame size), a malformed address. Each ends within the connect timeout
with one ``error:`` line naming the address, exit 2, and no output folder; a Dask worker's
address is named as such, and a real scheduler is used."""

from __future__ import annotations

import contextlib
import http.server
import socket
import threading

import pytest
from _cli import one_error_line, run
from _processes import SAFETY, start

STUDY = ["study", "faults", "--modules", "1x2", "--samples", "20", "--only", "module"]


@contextlib.contextmanager
def _tcp_server(greeting: bytes | None):
    """A local TCP server in a thread: accepts every connection, sends ``greeting`` (or
    nothing) and then holds the connection open without a word; yields its port."""
    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen()
    server.settimeout(0.1)
    stop = threading.Event()
    held = []

    def serve():
        while not stop.is_set():
            try:
                conn, _ = server.accept()
            except (TimeoutError, OSError):
                continue
            held.append(conn)
            if greeting:
                with contextlib.suppress(OSError):
                    conn.sendall(greeting)

    thread = threading.Thread(target=serve, daemon=True)
    thread.start()
    try:
        yield server.getsockname()[1]
    finally:
        stop.set()
        thread.join()
        for conn in held:
            conn.close()
        server.close()


@contextlib.contextmanager
def _http_server():
    httpd = http.server.ThreadingHTTPServer(("127.0.0.1", 0),
                                            http.server.BaseHTTPRequestHandler)
    httpd.RequestHandlerClass.log_message = lambda *a: None
    thread = threading.Thread(target=httpd.serve_forever, daemon=True)
    thread.start()
    try:
        yield httpd.server_address[1]
    finally:
        httpd.shutdown()
        httpd.server_close()
        thread.join()


@contextlib.contextmanager
def _closed_port():
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()  # nothing listens there any more
    yield port


PEERS = {
    "closed port": (_closed_port, "connection refused"),
    "silent server": (lambda: _tcp_server(None), "did not answer Dask's handshake within 1 s"),
    "http server": (_http_server, "not a Dask scheduler"),
    "banner server": (lambda: _tcp_server(b"SSH-2.0-OpenSSH_9.6\r\n"), "not a Dask scheduler"),
}


@pytest.mark.parametrize("peer", list(PEERS))
def test_no_dask_scheduler_at_the_address_is_one_line_and_exit_2(peer, tmp_path):
    """With ``--connect-timeout 1``: the error names the option and the address and says what
    is there; no output folder is left."""
    server, says = PEERS[peer]
    out = tmp_path / "out"
    with server() as port:
        address = f"tcp://127.0.0.1:{port}"
        proc = start([*STUDY, "--scheduler", address, "--connect-timeout", "1", "--out",
                      str(out)])
        _, err = proc.communicate(timeout=SAFETY)
    assert proc.returncode == 2, err
    line = [ln for ln in err.splitlines() if ln.strip()][-1]
    assert line.startswith(f"error: --scheduler {address}: "), err
    assert says in line, err
    assert sum(ln.startswith("error:") for ln in err.splitlines()) == 1
    assert "Traceback" not in err and "EiB" not in err and "distributed" not in err
    assert not out.exists()


@pytest.mark.parametrize("address,says", [
    ("tcp://", ("not a scheduler address",)),
    ("nosuchscheme://x:1", ("not a scheduler address",)),
    # a resolver that cannot be reached times out instead of answering "no such host"
    ("tcp://no-such-host.invalid:8786", ("does not resolve", "no connection within 1 s"))])
def test_an_address_that_is_not_one_is_one_line(address, says, tmp_path, capfd):
    code, _, err = run([*STUDY, "--scheduler", address, "--connect-timeout", "1", "--out",
                        str(tmp_path / "out")], capfd)
    assert code == 2
    line = one_error_line(err)
    assert line.startswith(f"error: --scheduler {address}: ") and any(s in line for s in says)
    assert not (tmp_path / "out").exists()


def test_connect_timeout_needs_a_scheduler_and_has_one_default(tmp_path, capfd):
    from mcpm_cli.cmd_study import _CONNECT_TIMEOUT
    from studies.cluster import CONNECT_TIMEOUT

    assert _CONNECT_TIMEOUT == CONNECT_TIMEOUT
    code, _, err = run([*STUDY, "--connect-timeout", "2", "--out", str(tmp_path / "o")], capfd)
    assert code == 2 and "--connect-timeout applies to --scheduler" in one_error_line(err)
    code, _, err = run([*STUDY, "--scheduler", "tcp://127.0.0.1:1", "--connect-timeout", "0",
                        "--out", str(tmp_path / "o")], capfd)
    assert code == 2 and "--connect-timeout" in one_error_line(err)


@pytest.mark.slow
def test_a_running_scheduler_is_used_and_a_workers_address_is_named(tmp_path, capfd):
    """A real cluster: its scheduler identifies itself and runs the study; one of its
    workers' addresses is refused as a worker's."""
    from _study_setup import local_client

    from studies.cluster import SchedulerError, identify_scheduler

    with local_client(1) as client:
        address = client.scheduler.address
        assert identify_scheduler(address, 5.0)["type"] == "Scheduler"
        worker = next(iter(client.scheduler_info()["workers"]))
        with pytest.raises(SchedulerError, match="a Dask (Worker|Nanny) answers there"):
            identify_scheduler(worker, 5.0)
        code, out, err = run([*STUDY, "--scheduler", address, "--out", str(tmp_path / "o")],
                             capfd)
    assert code == 0, err
    assert "cases    3: 3 computed on 1 workers" in out
