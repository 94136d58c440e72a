"""A standard output closed by its reader (``mcpm model --json | head -1``): every command ends
quietly, as Unix tools do: no message (no ``error:``, no "Broken pipe", no "Exception
ignored" from the interpreter's flush at exit), exit 141 (128 + SIGPIPE)."""

from __future__ import annotations

import os
import shlex
import subprocess

import pytest
from _processes import MCPM, SAFETY

NOISE = ("error:", "Broken pipe", "BrokenPipe", "Exception ignored", "Traceback")


def _commands(tmp):
    return {
        "model": ["model"],
        "model --json": ["model", "--json"],
        "allocate": ["allocate", "--method", "mp", "--out", str(tmp / "f.csv")],
        "study faults": ["study", "faults", "--modules", "1x2", "--samples", "20", "--only",
                         "module", "--workers", "1", "--out", str(tmp / "study")],
    }


COMMANDS = ("model", "model --json", "allocate", "study faults")


@pytest.mark.parametrize("command", COMMANDS)
def test_a_closed_stdout_ends_every_command_quietly_with_141(command, tmp_path):
    """Standard output is a pipe whose read end is closed before the command starts: its
    first write fails, and the command ends with exit 141 and nothing on stderr but its own
    progress."""
    read, write = os.pipe()
    os.close(read)
    try:
        proc = subprocess.run([*MCPM, *_commands(tmp_path)[command]], stdout=write,
                              stderr=subprocess.PIPE, text=True, timeout=SAFETY)
    finally:
        os.close(write)
    assert proc.returncode == 141, proc.stderr
    assert not any(word in proc.stderr for word in NOISE), proc.stderr
    if command.startswith("model"):
        assert proc.stderr == ""


def test_head_reading_one_line_of_the_model():
    """The pipeline itself: ``head -1`` may close the pipe before or after ``mcpm`` has
    written everything (exit 141 or 0); either way nothing is said."""
    pipeline = f"{shlex.join([*MCPM, 'model', '--json'])} | head -1; " \
        'echo "status=${PIPESTATUS[0]}" >&2'
    proc = subprocess.run(["bash", "-c", pipeline], capture_output=True, text=True,
                          timeout=SAFETY)
    assert proc.stdout == "{\n"
    status = [ln for ln in proc.stderr.splitlines() if ln.startswith("status=")]
    assert status in (["status=0"], ["status=141"]), proc.stderr
    assert not any(word in proc.stderr for word in NOISE), proc.stderr
