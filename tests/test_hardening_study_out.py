"""The output folder of ``mcpm study``: checked before any work (a folder in which no file can
be created is one ``error:`` line naming it, exit 2, and no case runs), and a study that fails
or is interrupted leaves no empty folder behind."""

from __future__ import annotations

import errno
import os
from pathlib import Path

import pytest
from _cli import one_error_line, run

STUDY = ["study", "faults", "--modules", "1x2", "--samples", "20", "--only", "module",
         "--workers", "1"]


def _read_only_folder(tmp_path):
    if os.geteuid() == 0:
        pytest.skip("root writes into a read-only folder")
    folder = tmp_path / "ro"
    folder.mkdir()
    folder.chmod(0o555)
    return folder / "out"


def _refusing_file_system(tmp_path):
    """``/sys``: sysfs creates no file there, not even for root."""
    sys_root = Path("/sys")
    if not sys_root.is_dir():
        pytest.skip("no sysfs")
    return sys_root / "mcpm-study-out"


@pytest.mark.parametrize("where", [_read_only_folder, _refusing_file_system],
                         ids=["read-only folder", "refusing file system"])
@pytest.mark.parametrize("suite", ["faults", "sizing"])
def test_an_unwritable_out_is_one_line_before_any_work(where, suite, tmp_path, capfd):
    out = where(tmp_path)
    argv = [*STUDY, "--out", str(out)] if suite == "faults" else \
        ["study", "sizing", "--layouts", "1x2", "--samples", "20", "--out", str(out)]
    try:
        code, stdout, err = run(argv, capfd)
    finally:
        if out.parent != Path("/sys"):
            out.parent.chmod(0o755)
    assert code == 2
    line = one_error_line(err)  # the only line: no progress, no case ran
    assert line.startswith(f"error: --out {out}: ") and "writable" in line, line
    assert stdout == "" and not out.exists()


@pytest.mark.slow
@pytest.mark.parametrize("failure", [OSError(errno.ENOSPC, "No space left on device"),
                                     KeyboardInterrupt()], ids=["disk full", "interrupted"])
def test_a_failed_study_leaves_no_empty_folder(failure, tmp_path, capfd, monkeypatch):
    """The first cache write fails after its folder is made (a full disk), or the study is
    interrupted there: the folders made for the study, empty, are removed."""
    import studies.engine

    def store(cache_dir, task, outcome, extra):
        studies.engine._cache_path(cache_dir, task.key).parent.mkdir(parents=True)
        raise failure

    monkeypatch.setattr(studies.engine, "_store", store)
    out = tmp_path / "new" / "deeper" / "out"
    code, _, err = run([*STUDY, "--out", str(out)], capfd)
    assert code == (130 if isinstance(failure, KeyboardInterrupt) else 1)
    assert sum(ln.startswith("error:") for ln in err.splitlines()) == 1, err
    assert list(tmp_path.iterdir()) == []
