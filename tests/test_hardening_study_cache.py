"""Study cache integrity: an entry carries the checksum of its key and row; an entry edited by
hand, moved to another case, damaged or without its checksum is never used. Its case is
computed again, the report and the progress name it, and the tables and the headline are
those of an untouched cache."""

from __future__ import annotations

import json

import pytest
from _cli import run
from _study_setup import local_client, small_model, small_trajectory

from studies.engine import CACHE_FORMAT, entry_checksum
from studies.faults import FaultStudy, run_fault_study
from studies.report import csv_text


@pytest.fixture(scope="module")
def client():
    with local_client(2) as c:
        yield c


def _entries(cache):
    """``label -> path`` of the cache's entries."""
    return {json.loads(p.read_text())["label"]: p for p in cache.rglob("*.json")}


def _edit(path, change) -> None:
    data = json.loads(path.read_text())
    change(data)
    path.write_text(json.dumps(data))


def test_a_tampered_entry_is_recomputed_never_used(client, tmp_path):
    study = FaultStudy(small_model("1x2"), small_trajectory(), lower=-2500.0, upper=2500.0)
    cache = tmp_path / "cache"
    first = run_fault_study(study, cache, client=client)
    assert first.engine.computed == 15
    worst = first.worst_leg["case"]
    entries = _entries(cache)
    others = [label for label in entries if label != worst]
    # the worst single-leg case made harmless by hand: the headline must not believe it
    _edit(entries[worst], lambda d: d["row"].update(H_N=d["row"]["H_N"] / 10))
    # another case's entry in this one's place
    entries[others[0]].write_text(entries[others[1]].read_text())
    # a damaged file
    text = entries[others[2]].read_text()
    entries[others[2]].write_text(text[: len(text) // 2])
    # no checksum at all
    _edit(entries[others[3]], lambda d: d.pop("checksum"))
    # an entry of another layout version: not read, and not a damaged one either
    _edit(entries[others[4]], lambda d: d.update(format=CACHE_FORMAT - 1))

    events = []
    second = run_fault_study(study, cache, client=client, progress=events.append)
    assert second.engine.computed == 5 and second.engine.cached == 10
    rejected = dict(second.engine.rejected)
    assert rejected == {worst: "does not match its checksum",
                        others[0]: "holds another case", others[2]: "is not JSON",
                        others[3]: "does not match its checksum"}
    assert dict(events[0].rejected) == rejected and all(not e.rejected for e in events[1:])
    assert second.worst_leg == first.worst_leg
    assert csv_text(second.columns, second.rows) == csv_text(first.columns, first.rows)
    for label, path in _entries(cache).items():  # every entry rewritten whole and right
        data = json.loads(path.read_text())
        assert data["checksum"] == entry_checksum(data["key"], data["row"]), label
    third = run_fault_study(study, cache, client=client)
    assert third.engine.computed == 0 and not third.engine.rejected


@pytest.mark.slow
def test_the_command_line_says_which_entry_it_computes_again(tmp_path, capfd):
    argv = ["study", "faults", "--modules", "1x2", "--samples", "20", "--only", "module",
            "--workers", "1", "--out", str(tmp_path)]
    code, first, _ = run(argv, capfd)
    assert code == 0
    entries = _entries(tmp_path / "cache")
    label = "module 12"
    _edit(entries[label], lambda d: d["row"].update(H_N=1.0))
    code, second, err = run(argv, capfd)
    assert code == 0
    assert f"note: the cache entry of {label} does not match its checksum: computing it " \
           f"again" in err
    assert "1 computed" in second
    assert [ln for ln in second.splitlines() if ln.startswith("worst")] == \
        [ln for ln in first.splitlines() if ln.startswith("worst")]
