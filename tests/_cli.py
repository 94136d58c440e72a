"""Running ``mcpm`` in process from the tests, and its one-line error contract."""

from __future__ import annotations

from mcpm_cli.main import main


def run(argv, capfd):
    """Exit code, stdout and stderr of ``mcpm argv``."""
    code = main(argv)
    out = capfd.readouterr()
    return code, out.out, out.err


def one_error_line(err: str) -> str:
    """The single ``error:`` line of ``err`` (fails the test if there is anything else)."""
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    return lines[0]
