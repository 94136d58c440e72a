"""Solver settings: every tuning knob of the exact allocator, in one frozen dataclass.

Pass an instance explicitly, ``allocate(problem, ..., settings=Settings(gap_tol=1e-6))``; the
defaults are what ``Settings()`` holds. Nothing in the library reads a module global or an
environment variable instead. The reasons behind the defaults are in ``docs/banded_ipm.md``
and ``docs/methods.md``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .ipm_options import KERNELS, IPMOptions

__all__ = ["Settings", "KERNELS", "TRAJECTORY_SOLVERS", "IPMOptions"]

TRAJECTORY_SOLVERS = ("ipm", "clarabel", "highs", "linprog")
"""Backends of the trajectory horizon: the banded IPM and the general LP backends."""

_STAGE1_GAP_SHARE = 0.5
"""Stage 1 stops at this share of ``gap_tol``: the final certificate is that of stage 2's
forces, whose ``V`` may exceed stage 1's by the cap's width and the IPM's residual."""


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
    while the mean-V columns cost ``1 / T``; a weaker regularisation lets the rounding of the
    normal equations (``D`` up to ``1 / delta``) spoil that residual (``docs/banded_ipm.md``)."""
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
    ``None``: the IPM's default (see ``ipm_refine_all_rows``)."""
    ipm_purify_ratios: tuple[float, ...] = (1e-2, 1e-4)
    """Stage 2's certificate also tries the multipliers kept only on the rows the iterate calls
    active (multiplier above this ratio times the slack) and projected there to dual
    feasibility, one projection per ratio, in order, until one certifies ``gap_tol``; the best
    is kept. It removes the complementarity of the inactive rows, which at a centred iterate
    is most of the gap (``docs/banded_ipm.md``). ``()`` turns it off."""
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
    weighted stage 2's certificate misses ``gap_tol`` (``IPMOptions.fix_global``)."""
    ipm_fixed_global_patience: int = 8
    """Iterations without a better certificate that end the continuation with ``S`` fixed."""
    ipm_penalty_raises: int = 2
    """Re-solves, each with ``ipm_penalty_raise_factor`` times the penalty, when an
    exact-penalty slack does not vanish (the soft-cap stage 2)."""
    ipm_penalty_raise_factor: float = 100.0
    """Factor by which an exact penalty is raised for its re-solve."""
    ipm_penalty_slack_tol: float = 1e-9
    """An exact-penalty slack at most this, relative to ``max(cap, 1)``, counts as vanished."""
    kernels: str = "auto"
    """Linear algebra of leg-structured LPs; one of :data:`KERNELS`."""
    blas_min_block: int = 160
    """Blocks of at least this many variables per sample are factored through LAPACK/BLAS
    rather than the compiled loops."""

    # -- general LP backends of the trajectory horizon
    lp_tol: float = 1e-9
    """Tolerance passed to Clarabel, HiGHS and linprog for the trajectory LPs."""

    # -- resources
    memory_limit: float | None = None
    """Largest estimated peak memory [bytes] of a solve (``allocator.resources.
    allocation_memory``); a solve above it raises ``MemoryLimitError`` before it starts
    instead of running out of memory. ``None``: the machine's physical memory."""

    # -- progress
    progress_interval: float = 0.5
    """Seconds between redraws of a progress bar."""

    def __post_init__(self):
        positive = ("gap_tol", "stage2_tolerance", "stage2_penalty", "ipm_tol", "ipm_dual_tol",
                    "ipm_delta", "ipm_stage2_delta", "lp_tol", "parallel_memory_fraction",
                    "ipm_certify_below", "ipm_penalty_slack_tol")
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
                     "ipm_certify_extra", "ipm_fixed_global_iter",
                     "ipm_fixed_global_patience"):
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
        if not (isinstance(self.ipm_penalty_raise_factor, int | float)
                and self.ipm_penalty_raise_factor > 1):
            raise ValueError(f"Settings.ipm_penalty_raise_factor must be a number > 1, got "
                             f"{self.ipm_penalty_raise_factor!r}")
        if self.kernels not in KERNELS:
            raise ValueError(f"Settings.kernels must be one of {KERNELS}, got {self.kernels!r}")
        if self.memory_limit is not None and not (
                isinstance(self.memory_limit, int | float) and self.memory_limit > 0):
            raise ValueError(f"Settings.memory_limit must be None or a number > 0, got "
                             f"{self.memory_limit!r}")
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

    def ipm_options(self, n_samples: int) -> IPMOptions:
        """Options of a plain banded-IPM solve of a ``T = n_samples`` LP (no stage policy:
        the IPM's own stop test at ``ipm_tol``, certified final multipliers)."""
        return IPMOptions(
            tol=self.ipm_tol, dual_tol=self.ipm_dual_tol,
            max_iter=self.max_iter(n_samples), delta=self.ipm_delta,
            refine_all_rows=self.ipm_refine_all_rows, refine_floor=self.ipm_refine_floor,
            correctors=self.ipm_correctors, step_fraction=self.ipm_step_fraction,
            factor_reg=self.ipm_factor_reg, certify_below=self.ipm_certify_below,
            certify_extra=self.ipm_certify_extra, purify_ratios=self.ipm_purify_ratios,
            fixed_global_iter=self.ipm_fixed_global_iter,
            fixed_global_patience=self.ipm_fixed_global_patience,
            penalty_raises=self.ipm_penalty_raises,
            penalty_raise_factor=self.ipm_penalty_raise_factor,
            penalty_slack_tol=self.ipm_penalty_slack_tol, kernels=self.kernels,
            blas_min_block=self.blas_min_block,
        )

    def tight_primal(self, stage: int, kind: str, n_samples: int,
                     asked: bool | None = None) -> bool:
        """Whether a stage runs its IPM to the primal tolerance ``tol / w``: stage 2 of the
        penalty form only, when ``asked`` or (``asked=None``) from ``stage2_primal_samples``
        samples on."""
        if asked is None:
            asked = n_samples >= self.stage2_primal_samples
        return bool(stage == 2 and kind == "penalty" and asked)

    def stage_options(self, stage: int, n_samples: int, *, kind: str = "penalty",
                      w: float = 0.0, delta: float | None = None,
                      tight_primal: bool | None = None) -> IPMOptions:
        """Options of the banded IPM for stage ``stage`` (1 or 2) of a whole-trajectory solve.

        Stage 1 carries the certificate: every direction is refined
        (``ipm_stage1_refine``), its final multipliers are projected to exact dual
        feasibility, and its certified stop is at half of ``gap_tol``. Stage 2 (the
        tie-break, weighted form ``M S + mean V``) must also hold ``S`` at the stage-1 value,
        so its certificate stops it only with the IPM's own test; its ``M S`` dwarfs mean
        ``V``, so the projected and purified multipliers are certified too, and the solve goes
        on with ``S`` fixed where the gap is measured in mean ``V`` itself. ``delta`` overrides
        the dual regularisation (``None``: ``ipm_delta``, or ``ipm_stage2_delta`` for a long
        penalty stage 2); ``tight_primal`` see :meth:`tight_primal`.
        """
        if stage not in (1, 2):
            raise ValueError(f"stage must be 1 or 2, got {stage!r}")
        tol = min(self.gap_tol, self.ipm_tol)
        refine, refine_gap = None, None
        if stage == 1:
            refine, refine_gap = self.ipm_stage1_refine, math.inf
        elif self.ipm_stage2_refine is not None:
            refine, refine_gap = self.ipm_stage2_refine, math.inf
        primal_tol = None
        if self.tight_primal(stage, kind, n_samples, tight_primal):
            # a residual r of a mutation row lets the forces' V exceed the LP's by w r
            primal_tol = tol / max(1.0, w)
            if delta is None and n_samples >= self.stage2_primal_samples:
                delta = self.ipm_stage2_delta
        return self.ipm_options(n_samples).replace(
            tol=tol, primal_tol=primal_tol,
            delta=self.ipm_delta if delta is None else delta,
            refine=refine, refine_gap=refine_gap,
            certify=stage == 1,
            certificate_tol=self.gap_tol * (_STAGE1_GAP_SHARE if stage == 1 else 1.0),
            certificate_alone=stage == 1,
            certificate_projected=stage == 2,
            fix_global=stage == 2,
        )
