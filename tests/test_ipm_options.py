"""IPMOptions: validation, what Settings derives for a plain solve and for each stage, and that
the options alone steer a banded IPM solve."""

from __future__ import annotations

import dataclasses
import math

import pytest

from allocator.backends.banded_ipm import solve_staged
from allocator.formulations.staged import build_penalty_trajectory
from allocator.ipm_options import IPMOptions
from allocator.result import Status
from allocator.settings import Settings
from allocator.synthetic import synthetic_problem


@pytest.mark.parametrize("field, value", [
    ("tol", 0.0), ("dual_tol", -1.0), ("primal_tol", 0.0), ("certificate_tol", -1e-3),
    ("delta", -1e-9), ("max_iter", -1), ("max_iter", 2.5), ("correctors", -1),
    ("refine", -2), ("certificate_patience", 1.5), ("step_fraction", 1.0),
    ("penalty_raise_factor", 1.0), ("kernels", "fortran"), ("purify_ratios", (1e-2, 0.0)),
])
def test_invalid_options_are_rejected_naming_the_field(field, value):
    with pytest.raises(ValueError, match=f"IPMOptions.{field}"):
        IPMOptions(**{field: value})


def test_every_settings_knob_of_the_ipm_reaches_its_options():
    """Each ``ipm_*`` field of Settings that has an IPMOptions twin is carried over."""
    s = Settings(ipm_tol=3e-10, ipm_dual_tol=2e-8, ipm_delta=4e-11, ipm_correctors=1,
                 ipm_step_fraction=0.95, ipm_factor_reg=1e-16, ipm_refine_floor=1e-13,
                 ipm_refine_all_rows=1e4, ipm_certify_below=1e-3, ipm_certify_extra=2,
                 ipm_purify_ratios=(1e-3,), ipm_fixed_global_iter=7,
                 ipm_fixed_global_patience=3, ipm_penalty_raises=1,
                 ipm_penalty_raise_factor=10.0, ipm_penalty_slack_tol=1e-8, kernels="numpy",
                 blas_min_block=64, ipm_max_iter=50, ipm_max_iter_samples=10)
    o = s.ipm_options(100)
    assert (o.tol, o.dual_tol, o.delta, o.correctors, o.step_fraction) == \
        (3e-10, 2e-8, 4e-11, 1, 0.95)
    assert (o.factor_reg, o.refine_floor, o.refine_all_rows) == (1e-16, 1e-13, 1e4)
    assert (o.certify_below, o.certify_extra, o.purify_ratios) == (1e-3, 2, (1e-3,))
    assert (o.fixed_global_iter, o.fixed_global_patience) == (7, 3)
    assert (o.penalty_raises, o.penalty_raise_factor, o.penalty_slack_tol) == (1, 10.0, 1e-8)
    assert (o.kernels, o.blas_min_block, o.max_iter) == ("numpy", 64, 60)
    assert o.primal_tolerance == o.tol and o.stop_certified_at == o.tol


def test_stage_policy_lives_in_stage_options():
    """Stage 1 carries the certificate; stage 2 is the tie-break with the end game."""
    s = Settings(gap_tol=1e-6, ipm_tol=1e-9, ipm_stage1_refine=4)
    one, two = s.stage_options(1, 100), s.stage_options(2, 100)
    assert one.certify and not two.certify
    assert one.certificate_alone and not two.certificate_alone
    assert not one.certificate_projected and two.certificate_projected
    assert not one.fix_global and two.fix_global
    assert one.stop_certified_at == pytest.approx(0.5e-6) and two.stop_certified_at == 1e-6
    assert (one.refine, one.refine_gap) == (4, math.inf)
    assert (two.refine, two.refine_gap) == (None, None)
    refined = dataclasses.replace(s, ipm_stage2_refine=6).stage_options(2, 100)
    assert (refined.refine, refined.refine_gap) == (6, math.inf)


def test_long_penalty_stage2_gets_the_tight_primal_tolerance_and_its_own_delta():
    s = Settings(stage2_primal_samples=50, ipm_stage2_delta=3e-9)
    short = s.stage_options(2, 49, kind="penalty", w=100.0)
    long = s.stage_options(2, 50, kind="penalty", w=100.0)
    assert short.primal_tolerance == short.tol and short.delta == s.ipm_delta
    assert long.primal_tolerance == pytest.approx(long.tol / 100.0) and long.delta == 3e-9
    asked = s.stage_options(2, 10, kind="penalty", w=100.0, tight_primal=True)
    assert asked.primal_tolerance == pytest.approx(asked.tol / 100.0)
    assert asked.delta == s.ipm_delta  # the stronger regularisation only for long trajectories
    constrained = s.stage_options(2, 50, kind="constrained")
    assert constrained.primal_tolerance == constrained.tol
    assert s.stage_options(2, 50, kind="penalty", w=100.0, delta=1e-12).delta == 1e-12
    with pytest.raises(ValueError, match="stage"):
        s.stage_options(3, 50)


def test_default_refinement_depends_on_the_lp_size():
    o = IPMOptions(refine_all_rows=1000)
    assert o.refinement(1001) == (3, math.inf)
    assert o.refinement(1000) == (1, 1e-3)
    assert IPMOptions(refine=5, refine_gap=1e-2).refinement(10**9) == (5, 1e-2)


def test_options_alone_steer_the_solve():
    """The iteration limit of the options is the IPM's; default options are Settings()'s."""
    slp = build_penalty_trajectory(synthetic_problem(30, 12, seed=3), 50.0)
    short = solve_staged(slp, Settings().ipm_options(slp.n_samples).replace(max_iter=3))
    assert short.status == Status.MAX_ITER and short.iterations == 3
    a = solve_staged(slp)
    b = solve_staged(slp, Settings().ipm_options(slp.n_samples))
    assert a.status == b.status == Status.OPTIMAL
    assert a.objective == b.objective and a.iterations == b.iterations
