"""``mcpm capacity``: its files agree with the library, and bad input is one error line."""

from __future__ import annotations

import json

import numpy as np
import pytest
from _cli import one_error_line, run

from allocator.capacity import capacity_margin


def test_capacity_files_match_the_library(tmp_path, capfd, paper_dynamics):
    out = tmp_path / "cap"
    code, stdout, _ = run(["capacity", "--passive", "f12_3", "--out", str(out)], capfd)
    assert code == 0 and "margin   min" in stdout
    data = np.genfromtxt(out / "capacity.csv", delimiter=",", names=True, dtype=None,
                         encoding="utf-8")
    dyn = paper_dynamics("1x2", None)
    ref = capacity_margin(dyn.J, dyn.b, -3000.0, 3000.0, moment_length=0.5, passive=[8])
    np.testing.assert_allclose(data["margin_N"], ref.margin, rtol=1e-12)
    s = json.loads((out / "capacity.json").read_text())
    assert s["worst_sample"] == ref.worst + 1 and s["passive"] == ["f12_3"]
    assert s["min_margin_N"] == pytest.approx(ref.margin.min(), rel=1e-12)
    assert (out / "fig_capacity.png").stat().st_size > 10_000


@pytest.mark.parametrize("argv, message", [
    (["--passive", "f99_1"], "--passive f99_1: not a leg label"),
    (["--passive", "12"], "--passive 12: out of range"),
    (["--upper", "inf"], "--upper: the capacity needs finite force bounds"),
    (["--lower", "100", "--upper", "50"], "--lower is above --upper"),
    (["--moment-length", "0"], "--moment-length"),
])
def test_bad_capacity_input_is_one_error_line(tmp_path, capfd, argv, message):
    out = tmp_path / "cap"
    code, stdout, err = run(["capacity", *argv, "--out", str(out)], capfd)
    assert code == 2, err
    assert message in one_error_line(err)
    assert not out.exists() and not stdout
