"""Solver settings: every tuning knob of the exact allocator, in one frozen dataclass.

Pass an instance explicitly, ``allocate(problem, ..., settings=Settings(gap_tol=1e-6))``; the
defaults are what ``Settings()`` holds. Nothing in the library reads a module global or an
environment variable instead. The reasons behind the defaults are in ``docs/banded_ipm.md``
and ``docs/methods.md``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["Settings", "KERNELS", "TRAJECTORY_SOLVERS"]

TRAJECTORY_SOLVERS = ("ipm", "clarabel", "highs", "linprog")
"""Backends of the trajectory horizon: the banded IPM and the general LP backends."""

KERNELS = ("auto", "numba", "numpy")
"""Linear-algebra kernels of the banded IPM: ``"auto"`` (numba when installed, else numpy),
``"numba"`` (compiled; an error if numba is missing) or ``"numpy"`` (numpy and banded LAPACK)."""


@dataclass(frozen=True)
class Settings:
    """Tolerances, limits and policies of the exact allocator (all methods, all backends).

    Every field has a default; change one with ``Settings(field=value)`` or
    ``dataclasses.replace(settings, field=value)``. Invalid values raise ``ValueError`` at
    construction.
    """

    # -- acceptance (every exact method)
    gap_tol: float = 1e-7
    """Largest accepted relative optimality gap and relative residual of a returned result."""

    # -- two-stage trajectory solve
    stage2_tolerance: float = 1e-8
    """Relative width of the stage-1 cap of stage 2 (the tie-break): ``V <= V1 (1 + this)``.
    Stage-2 forces up to ``cap (1 + gap_tol)`` above it are kept while the stage-1 bound still
    certifies their ``V`` to ``gap_tol``."""
    stage2_penalty: float = 1000.0
    """Weight ``M`` of the cap slack ``S`` in the exact-penalty stage 2, per
    ``stage2_penalty_samples`` samples (see :meth:`stage2_weight`)."""
    stage2_penalty_samples: int = 2000
    """Samples per unit of the stage-2 weight: ``M = stage2_penalty max(1, T / this)``."""
    stage2_penalty_retries: tuple[float, ...] = (10.0, 100.0)
    """Factors by which ``M`` is raised, in turn, while stage 2's ``S`` exceeds the cap and its
    forces are not certified for stage 1 at ``gap_tol``."""
    stage2_primal_samples: int = 5000
    """From this many samples on, stage 2 of the penalty form runs its IPM to a primal tolerance
    ``ipm_tol / w`` from the start (below, only when its forces exceed the cap)."""
    parallel_stages: bool = True
    """Solve stage 2 (weighted form) in a second thread while stage 1 runs (banded IPM only)."""
    parallel_memory_fraction: float = 0.5
    """Run the stages at once only if twice the estimated stage memory fits in this fraction
    of the physical memory."""
    single_blas_thread_in_parallel: bool = True
    """While the stages run in two threads, limit the BLAS pools to one thread each."""

    coarse_samples: int = 4000
    """Target-gap trajectories (``allocate(..., gap=...)``): samples of the first coarse
    relaxation (its stride is ``ceil(T / coarse_samples)``, reduced until the gap holds)."""

    # -- banded interior-point method
    ipm_tol: float = 1e-9
    """Relative gap and primal residual at which the banded IPM stops."""
    ipm_dual_tol: float = 1e-7
    """Relative dual residual at which the banded IPM stops (the certificate is separate)."""
    ipm_max_iter: int = 300
    """Iteration limit of one IPM stage, plus one per ``ipm_max_iter_samples`` samples."""
    ipm_max_iter_samples: int = 200
    """Samples per extra iteration of the IPM's limit (see :meth:`max_iter`)."""
    ipm_delta: float = 1e-10
    """Dual regularisation of the Newton systems, ``D = lam / (w + delta lam)`` (scaled)."""
    ipm_stage2_delta: float = 1e-8
    """Dual regularisation of stage 2 of the penalty form from ``stage2_primal_samples``
    samples on, when no other is asked for. Its dual residual is measured relative to ``M``
    while the mean-V columns cost ``1 / T``; with ``ipm_delta`` the rounding of the normal
    equations (``D`` up to ``1 / delta``) lets that residual grow to 4e-4 at T = 30,000 and
    stall the IPM (``docs/banded_ipm.md``)."""
    ipm_retry_deltas: tuple[float | None, ...] = (None, 1e-8, 1e-12)
    """Dual regularisations tried in turn until stage 1 is certified (``None``: ``ipm_delta``)."""
    ipm_correctors: int = 2
    """Largest number of Gondzio centrality correctors per iteration."""
    ipm_step_fraction: float = 0.99
    """Fraction of the step to the boundary taken each iteration."""
    ipm_factor_reg: float = 1e-17
    """Relative regularisation of the normal-equation factor (raised 100x while a pivot fails)."""
    ipm_refine_floor: float = 1e-14
    """Refinement of a Newton direction stops once its equations hold to this (relative)."""
    ipm_refine_all_rows: float = 2e5
    """Above this many rows (``T r``) every direction is refined (3 steps); below, 1 step
    once the gap is under 1e-3."""
    ipm_stage1_refine: int = 3
    """Refinement steps of every stage-1 direction (stage 1 carries the certificate)."""
    ipm_stage2_refine: int | None = None
    """Refinement steps of every stage-2 direction (and of its continuation with ``S`` fixed);
    ``None``: the IPM's default (see ``ipm_refine_all_rows``). Stage 2's certificate is the
    complementarity of its last iterate, and more accurate directions may let ``mu`` fall
    further before rounding stops it; measured on 2 x 2 at T = 30,000 they do not reliably
    (8 steps: a stage-2 gap of 1.5e-2 against 9.7e-7 with ``None``; ``docs/performance.md``)."""
    ipm_purify_ratios: tuple[float, ...] = (1e-2, 1e-4)
    """Stage 2's certificate also tries the multipliers kept only on the rows the iterate calls
    active (multiplier above this ratio times the slack) and projected there to dual
    feasibility, one projection per ratio, in order, until one certifies ``gap_tol``; the best
    is kept. It removes the complementarity of the inactive rows, which at a centred iterate
    is most of the gap (``docs/methods.md``, "Purified multipliers"). ``()`` turns it off."""
    ipm_certified_stop: bool = True
    """Stop each trajectory stage's IPM as soon as its certified gap (a valid dual bound from
    the iterate's multipliers against its forces) is within ``gap_tol`` (stage 1: half of it,
    the rest being left for stage 2's forces); ``False`` stops on the IPM's own gap and
    residuals at ``ipm_tol``."""
    ipm_certify_extra: int = 5
    """Iterations the IPM may run on after its own test holds, while it waits for the certified
    gap to reach ``gap_tol`` (then it stops with what it has; the gap is reported)."""
    ipm_certify_below: float = 1e-4
    """Relative gap of the IPM's iterate below which a caller's certificate test is asked at
    every iteration (the whole-trajectory stages stop as soon as their certified gap holds)."""
    ipm_fixed_global_iter: int = 20
    """Iteration limit of stage 2's continuation with ``S`` fixed at its value, run when the
    weighted stage 2's certificate misses ``gap_tol`` (``fix_global`` of
    :func:`allocator.backends.banded_ipm.solve_staged`)."""
    ipm_penalty_raises: int = 2
    """Re-solves, each with a 100x penalty, when an exact-penalty slack does not vanish."""
    kernels: str = "auto"
    """Linear algebra of leg-structured LPs; one of :data:`KERNELS`."""
    blas_min_block: int = 160
    """Blocks of at least this many variables per sample are factored through LAPACK/BLAS
    rather than the compiled loops."""

    # -- general LP backends of the trajectory horizon
    lp_tol: float = 1e-9
    """Tolerance passed to Clarabel, HiGHS and linprog for the trajectory LPs."""

    # -- progress
    progress_interval: float = 0.5
    """Seconds between redraws of a progress bar."""

    def __post_init__(self):
        positive = ("gap_tol", "stage2_tolerance", "stage2_penalty", "ipm_tol", "ipm_dual_tol",
                    "ipm_delta", "ipm_stage2_delta", "lp_tol", "parallel_memory_fraction",
                    "ipm_certify_below")
        for name in positive:
            v = getattr(self, name)
            if not (isinstance(v, int | float) and v > 0):
                raise ValueError(f"Settings.{name} must be a number > 0, got {v!r}")
        for name in ("stage2_penalty_samples", "coarse_samples", "ipm_max_iter",
                     "ipm_max_iter_samples", "blas_min_block"):
            v = getattr(self, name)
            if not (isinstance(v, int) and v >= 1):
                raise ValueError(f"Settings.{name} must be an integer >= 1, got {v!r}")
        for name in ("ipm_correctors", "ipm_stage1_refine", "ipm_penalty_raises",
                     "ipm_certify_extra", "ipm_fixed_global_iter"):
            v = getattr(self, name)
            if not (isinstance(v, int) and v >= 0):
                raise ValueError(f"Settings.{name} must be an integer >= 0, got {v!r}")
        if self.ipm_stage2_refine is not None and not (
                isinstance(self.ipm_stage2_refine, int) and self.ipm_stage2_refine >= 1):
            raise ValueError(f"Settings.ipm_stage2_refine must be None or an integer >= 1, "
                             f"got {self.ipm_stage2_refine!r}")
        if not 0 < self.ipm_step_fraction < 1:
            raise ValueError(f"Settings.ipm_step_fraction must be in (0, 1), got "
                             f"{self.ipm_step_fraction!r}")
        if self.kernels not in KERNELS:
            raise ValueError(f"Settings.kernels must be one of {KERNELS}, got {self.kernels!r}")
        if not self.ipm_retry_deltas:
            raise ValueError("Settings.ipm_retry_deltas must hold at least one value")
        try:
            ratios = tuple(self.ipm_purify_ratios)
        except TypeError:
            ratios = (None,)
        if not all(isinstance(r, int | float) and 0 < r < math.inf for r in ratios):
            raise ValueError(f"Settings.ipm_purify_ratios must hold numbers > 0, got "
                             f"{self.ipm_purify_ratios!r}")
        object.__setattr__(self, "ipm_purify_ratios", ratios)
        object.__setattr__(self, "stage2_penalty_retries", tuple(self.stage2_penalty_retries))
        object.__setattr__(self, "ipm_retry_deltas", tuple(self.ipm_retry_deltas))

    def max_iter(self, n_samples: int) -> int:
        """Iteration limit of one IPM stage: ``ipm_max_iter + T // ipm_max_iter_samples``.

        Iterations grow with the horizon and with how slowly fronts of active rows travel along
        it (``docs/banded_ipm.md``); the IPM's stall test ends runs that stop improving, so a
        generous limit costs only runs that are still converging.
        """
        return self.ipm_max_iter + int(n_samples) // self.ipm_max_iter_samples

    def stage2_weight(self, n_samples: int) -> float:
        r"""Weight ``M`` of ``S`` in the exact-penalty stage 2 :math:`\min M S + \frac1T\sum_t V_t`.

        The penalty is exact once ``M`` exceeds the multiplier of the cap in the hard-cap
        stage 2, which grows with the number of samples; a larger ``M`` costs accuracy of the
        mean, so it is raised only on demand (``stage2_penalty_retries``).
        """
        return self.stage2_penalty * max(1.0, n_samples / self.stage2_penalty_samples)
