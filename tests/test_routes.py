"""The routes measured for large layouts (benchmarks/bench_routes.py, benchmarks/leg_recursion.py)
and the layout anchors (benchmarks/bench_anchors.py): the leg-space factor solves the normal
equations, the vertex comparison classifies rows correctly, the exponent fit, and PDLP's
certificate is a valid lower bound."""

from __future__ import annotations

import numpy as np
import pytest

from allocator.backends.banded_ipm.leg_kernels import LegKernelOperator
from allocator.formulations.staged import build_penalty_trajectory
from allocator.synthetic import synthetic_problem

leg_recursion = pytest.importorskip("benchmarks.leg_recursion")


def _residual(op, fac, D, ry, rs):
    dy, ds = fac.solve(ry, rs)
    My, Ms = op.apply_t(D * op.apply(dy, ds))
    return max(np.max(np.abs(My - ry)), abs(Ms - rs)) / max(np.max(np.abs(ry)), abs(rs))


@pytest.mark.parametrize("T, n, w, spread", [(30, 12, 50.0, 0.0), (40, 18, 50.0, 2.0),
                                             (25, 12, 0.0, 1.0)])
def test_leg_space_factor_solves_the_normal_equations(T, n, w, spread):
    """With weights over a few decades the leg-space recursion (range-space elimination of the
    legs, semiseparable Q_k^-1) solves A^T D A dz = r like the block Cholesky does; the
    residual is the IPM operator's own product."""
    slp = build_penalty_trajectory(synthetic_problem(T, n, seed=3), w)
    op = LegKernelOperator(slp)
    Z = leg_recursion.complement_basis(op.C1)
    assert np.abs(np.matmul(op.C1.transpose(0, 2, 1), Z)).max() < 1e-13
    assert np.allclose(np.matmul(Z.transpose(0, 2, 1), Z), np.eye(Z.shape[2]), atol=1e-13)
    rng = np.random.default_rng(4)
    D = 10.0 ** rng.uniform(-spread, spread, size=(op.T, op.r))
    ry, rs = rng.standard_normal((op.T, op.p)), float(rng.standard_normal())
    leg = leg_recursion.LegRecursionFactor(op, Z, D)
    block = op.factor(D, reg=1e-17)
    assert _residual(op, leg, D, ry, rs) < 1e-9
    dy_l, ds_l = leg.solve(ry, rs)
    dy_b, ds_b = block.solve(ry, rs)
    assert np.abs(dy_l - dy_b).max() < 1e-8 * np.abs(dy_b).max()
    assert abs(ds_l - ds_b) < 1e-8 * max(abs(ds_b), 1.0)


def test_ties_classify_the_epigraph_rows():
    from benchmarks.bench_routes import ties

    F = np.array([[3.0, -3.0, 1.0],
                  [2.0, -4.0, 3.0],    # leg 1 at -H; leg 2's change +2 = U, leg 0's -1
                  [2.5, -4.0, 3.5]])   # leg 1 at -H again; legs 0 and 2 change +0.5 = U
    t = ties(F)
    assert t[0].tolist() == [1, -1, 0]
    assert t[1].tolist() == [0, -1, 2]
    assert t[2].tolist() == [2, -1, 2]


def test_time_exponent_fits_the_slope_in_n():
    from benchmarks.bench_anchors import time_exponent

    cases = [{"solver": "banded-ipm", "T": 628, "n": n, "time_s": 0.01 * n ** 2.5}
             for n in (12, 24, 54, 96)]
    assert time_exponent(cases) == pytest.approx(2.5, abs=1e-12)
    assert time_exponent(cases[:2]) is None  # 1x2 is left out: one layout left


@pytest.mark.slow
def test_pdlp_anchor_certifies_a_valid_lower_bound():
    """OR-Tools PDLP stopped early: its forces (projected onto the dynamics) and multipliers give
    a certificate whose bound does not exceed the banded IPM's certified optimum."""
    pytest.importorskip("ortools")
    from benchmarks.bench_anchors import _anchor_case

    exact = _anchor_case(40, "banded-ipm", "1x2", 1.0)
    pdlp = _anchor_case(40, "pdlp", "1x2", 2.0)
    assert exact["gap"] < 1e-7
    assert pdlp["bound"] <= exact["V"] * (1 + 1e-9)  # weak duality: never above the optimum
    assert pdlp["V"] >= exact["bound"] * (1 - 1e-9)  # projected forces: feasible, so above it


def test_bench_layouts_rejects_a_bad_layout(tmp_path, capfd):
    from _cli import one_error_line, run

    out = tmp_path / "lay"
    code, _, err = run(["bench", "layouts", "--layouts", "2y2", "--out", str(out)], capfd)
    assert code == 2
    assert "2y2" in one_error_line(err)
    assert not out.exists()


@pytest.mark.slow
def test_bench_layouts_measures_every_solver_on_one_layout(tmp_path, capfd):
    """``mcpm bench layouts`` on 1 x 2 (40 samples): a row per solver, the exact IPM's
    certificate below 1e-7 and every other solver's certified bound below its optimum."""
    import json

    from _cli import run

    pytest.importorskip("ortools")
    code, _, _ = run(["bench", "layouts", "--layouts", "1x2", "--samples", "40",
                      "--pdlp-time", "1", "--out", str(tmp_path)], capfd)
    assert code == 0
    cases = json.loads((tmp_path / "anchors.json").read_text())["cases"]
    by = {c["solver"]: c for c in cases}
    assert set(by) == {"banded-ipm", "banded-ipm-gap", "piqp-ldlt", "pdlp"}
    exact = by["banded-ipm"]
    assert exact["gap"] < 1e-7 and exact["layout"] == "1x2" and exact["n"] == 12
    for c in cases:
        assert c["bound"] <= exact["V"] * (1 + 1e-9), c["solver"]
        assert c["V"] >= exact["bound"] * (1 - 1e-9), c["solver"]
    assert by["banded-ipm-gap"]["gap"] <= 1e-4
    assert "| 1x2 | 12 | 40 | pdlp |" in (tmp_path / "anchors.md").read_text()
