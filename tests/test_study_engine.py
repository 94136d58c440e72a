"""The Dask engine: an interrupted study resumes and loses and recomputes nothing, a failing
case is reported while the rest complete, and 1 and 2 workers give identical tables."""

from __future__ import annotations

import json
import sys

import cloudpickle
import pytest
from _study_setup import local_client, small_model, small_trajectory

from studies.cases import case_key
from studies.engine import Task, run_cases
from studies.faults import FaultStudy, run_fault_study
from studies.report import csv_text

cloudpickle.register_pickle_by_value(sys.modules[__name__])  # the workers run this module's
# functions without importing it


def _square_or_fail(payload, shared):
    """A solve function for the engine tests: fails honestly on a bad payload."""
    if payload < 0:
        raise ValueError(f"negative input {payload}")
    return {"x": payload, "y": payload * payload + shared}


@pytest.fixture(scope="module")
def client():
    with local_client(2) as c:
        yield c


def _study():
    return FaultStudy(small_model("1x2"), small_trajectory(), lower=-2500.0, upper=2500.0)


def _cache_files(folder):
    return sorted(p.name for p in folder.rglob("*.json"))


def test_interrupted_and_resumed(client, tmp_path):
    study = _study()
    whole = run_fault_study(study, tmp_path / "whole", client=client)
    assert whole.engine.complete and whole.engine.computed == 15

    cache = tmp_path / "resumed"
    first = run_fault_study(study, cache, client=client, limit=6)
    assert not first.engine.complete and first.engine.computed == 6
    assert len(_cache_files(cache)) == 6
    assert sum(r["status"] == "pending" for r in first.rows) == 9
    second = run_fault_study(study, cache, client=client)
    assert second.engine.complete
    assert second.engine.cached == 6 and second.engine.computed == 9  # nothing twice
    assert len(_cache_files(cache)) == 15
    assert csv_text(second.columns, second.rows) == csv_text(whole.columns, whole.rows)
    third = run_fault_study(study, cache, client=client)
    assert third.engine.computed == 0 and third.engine.cached == 15
    assert third.engine.n_workers == 0  # nothing to compute: no cluster is used


def test_cache_file_holds_inputs_and_row(client, tmp_path):
    res = run_fault_study(_study(), tmp_path, client=client, limit=1)
    (path,) = list(tmp_path.rglob("*.json"))
    data = json.loads(path.read_text())
    assert data["key"] == path.stem and data["row"]["case"] == res.rows[0]["case"]
    assert data["inputs"]["case"]["kind"] == "none" and data["seconds"] > 0


def test_a_failing_case_is_reported_and_the_rest_complete(client, tmp_path):
    tasks = [Task(case_key({"x": x}), f"x={x}", x) for x in (1, 2, -3, 4)]
    rep = run_cases(tasks, _square_or_fail, 10, cache_dir=tmp_path, client=client)
    assert rep.complete and rep.failed == 1 and rep.computed == 4
    by = {o.label: o for o in rep.outcomes}
    assert by["x=-3"].ok is False and by["x=-3"].error == "ValueError: negative input -3"
    assert [by[f"x={x}"].row["y"] for x in (1, 2, 4)] == [11, 14, 26]
    again = run_cases(tasks, _square_or_fail, 10, cache_dir=tmp_path, client=client)
    assert again.cached == 3 and again.computed == 1 and again.failed == 1  # failures retried


def test_one_and_two_workers_give_identical_tables(tmp_path):
    study = _study()
    one = run_fault_study(study, tmp_path / "one", n_workers=1)
    two = run_fault_study(study, tmp_path / "two", n_workers=2)
    assert one.engine.n_workers == 1 and two.engine.n_workers == 2
    assert one.engine.computed == two.engine.computed == 15
    assert csv_text(one.columns, one.rows) == csv_text(two.columns, two.rows)


def test_keys_follow_the_inputs():
    base = {"model": {"rows": 1}, "lower": -3000.0, "case": [1]}
    assert case_key(base) == case_key(dict(reversed(list(base.items()))))
    assert case_key(base) != case_key({**base, "lower": -2999.0})
    assert case_key(base) != case_key({**base, "case": [2]})


def test_engine_refuses_duplicate_keys_and_bad_workers():
    t = Task("k", "a", 1)
    with pytest.raises(ValueError, match="same key"):
        run_cases([t, t], _square_or_fail)
    with pytest.raises(ValueError, match="n_workers"):
        run_cases([t], _square_or_fail, n_workers=0)


@pytest.mark.slow
def test_ctrl_c_ends_a_study_with_its_finished_cases_cached(tmp_path):
    """SIGINT while a study runs: exit 130 with one error line on stderr and no traceback or
    Dask log line, the cases finished so far in the cache, no table written.

    The signal may land anywhere in the gathering loop: the results are gathered in the
    client's event loop (the main thread never waits inside one of Dask's blocking calls,
    whose interruption logs an error from the loop), and the cluster is shut down with its
    loggers silenced and further signals held (studies.cluster)."""
    import signal

    from _processes import SAFETY, start, wait_until

    out = tmp_path / "study"
    proc = start(["study", "faults", "--modules", "2x2", "--samples", "400", "--methods",
                  "minmax,penalty", "--workers", "2", "--out", str(out)])
    wait_until(lambda: _cache_files(out), proc, "a finished case")
    done = set(_cache_files(out))
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=SAFETY)
    assert proc.returncode == 130, err
    lines = [line for line in err.splitlines() if line.strip()]
    # progress lines (stderr is not a terminal: one timestamped line per case), then one error
    assert lines[-1] == "error: interrupted", err
    assert sum(line.startswith("error:") for line in lines) == 1
    assert "Traceback" not in err and "distributed" not in err
    assert done <= set(_cache_files(out)) and not (out / "faults.csv").exists()
