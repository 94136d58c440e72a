"""Options of one banded interior-point solve, resolved from :class:`~allocator.settings.Settings`.

:class:`IPMOptions` is the only options argument of
:func:`allocator.backends.banded_ipm.solve_staged`. Build it with
:meth:`Settings.ipm_options <allocator.settings.Settings.ipm_options>` (a plain solve) or
:meth:`Settings.stage_options <allocator.settings.Settings.stage_options>` (one stage of a
whole-trajectory solve, with that stage's policy), and change a field for one solve with
:meth:`IPMOptions.replace`.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

__all__ = ["IPMOptions", "KERNELS"]

KERNELS = ("auto", "numba", "numpy")
"""Linear-algebra kernels of the banded IPM: ``"auto"`` (numba when installed, else numpy),
``"numba"`` (compiled; an error if numba is missing) or ``"numpy"`` (numpy and banded LAPACK)."""


@dataclass(frozen=True)
class IPMOptions:
    r"""Everything that steers one banded IPM solve (tolerances, limits, end-game policy).

    The fields mirror the ``ipm_*`` fields of :class:`~allocator.settings.Settings` (where the
    reasons behind the defaults are given) plus the policy of the stage being solved.

    Attributes
    ----------
    tol : float
        Stop when the relative gap :math:`|p - d| / \max(|p|, |d|, 10^{-9})` and the relative
        primal residual :math:`\|Az + w - e\|_\infty / (1 + \|e\|_\infty)` are below it and the
        relative dual residual is below ``dual_tol``.
    primal_tol : float or None
        Tolerance on the relative primal residual (``None``: ``tol``). A residual ``r`` of a row
        whose slack enters an objective with weight ``w`` (the mutation rows of :math:`V_t = h_t + w
        u_t`) lets the recomputed objective exceed the LP's by ``w r``; stage 2 of the penalty form
        passes ``tol / w``. Below ``tol`` it is reached by weakening the dual regularisation.
    dual_tol : float
        Relative dual residual :math:`\|A^\top\lambda + c\|_\infty / (1 + \|c\|_\infty)` at
        which the IPM stops (the certificate is separate).
    max_iter : int
        Iteration limit.
    delta : float
        Dual regularisation of the Newton systems, ``D = lam / (w + delta lam)`` (scaled units).
        Residuals are evaluated exactly, so it changes the path, not the answer (``0`` gives
        the plain Mehrotra method).
    refine, refine_gap : int or None, float or None
        Largest number of refinement steps of the final direction of an iteration, applied once
        the relative gap is below ``refine_gap``. ``None``: 3 steps always for long problems
        (``T r > refine_all_rows``), else 1 below a gap of 1e-3.
    refine_all_rows : float
        Size ``T r`` above which the default refinement applies to every direction.
    refine_floor : float
        Refinement stops once the direction's equations hold to this (relative).
    correctors : int
        Largest number of Gondzio centrality correctors per iteration.
    step_fraction : float
        Fraction of the step to the boundary taken each iteration.
    factor_reg : float
        Relative regularisation of the normal-equation factor (raised 100x per failed pivot).
    certify : bool
        Project the final multipliers to exact dual feasibility for ``dual_objective`` (two
        extra factorisations).
    certify_below : float
        Relative gap below which a caller's certificate is asked at every iteration.
    certify_extra : int
        Iterations past the first that meets the IPM's own test, while waiting for the
        certificate to reach ``certificate_tol``.
    certificate_tol : float or None
        Certified gap at which the solve stops (``None``: ``tol``).
    certificate_alone : bool
        The certificate alone decides the stop; ``False`` also requires the IPM's own test
        (for a certificate that does not cover everything the caller needs of the iterate).
    certificate_projected : bool
        Where the IPM's gap is below ``tol`` and the certificate misses ``certificate_tol``,
        also certify the multipliers projected onto :math:`A^\top\lambda + c = 0`, and purify
        the best-certified iterate's multipliers at each of ``purify_ratios`` at the end.
    purify_ratios : tuple of float
        Ratios of the purified multipliers (rows with :math:`\lambda_i > r w_i` kept).
    certificate_patience : int or None
        End the solve once the certificate has not improved for this many iterations
        (``None``: no such stop).
    fix_global : bool
        If the certificate misses ``certificate_tol`` at the end, continue with the global
        scalar fixed at its value (at most ``fixed_global_iter`` iterations, ending after
        ``fixed_global_patience`` without a better certificate).
    fixed_global_iter, fixed_global_patience : int
    penalty_raises : int
        Re-solves while an exact-penalty slack does not vanish, each with the penalty times
        ``penalty_raise_factor``.
    penalty_raise_factor : float
    penalty_slack_tol : float
        Slack, relative to the cap, below which an exact-penalty slack counts as vanished.
    kernels : {"auto", "numba", "numpy"}
        Linear algebra of leg-structured LPs (:data:`KERNELS`).
    blas_min_block : int
        Blocks of at least this many variables per sample are factored through LAPACK/BLAS.
    """

    tol: float = 1e-9
    primal_tol: float | None = None
    dual_tol: float = 1e-7
    max_iter: int = 300
    delta: float = 1e-10
    refine: int | None = None
    refine_gap: float | None = None
    refine_all_rows: float = 2e5
    refine_floor: float = 1e-14
    correctors: int = 2
    step_fraction: float = 0.99
    factor_reg: float = 1e-17
    certify: bool = True
    certify_below: float = 1e-4
    certify_extra: int = 5
    certificate_tol: float | None = None
    certificate_alone: bool = True
    certificate_projected: bool = False
    purify_ratios: tuple[float, ...] = (1e-2, 1e-4)
    certificate_patience: int | None = None
    fix_global: bool = False
    fixed_global_iter: int = 20
    fixed_global_patience: int = 8
    penalty_raises: int = 2
    penalty_raise_factor: float = 100.0
    penalty_slack_tol: float = 1e-9
    kernels: str = "auto"
    blas_min_block: int = 160

    def __post_init__(self):
        for name in ("tol", "dual_tol", "refine_floor", "factor_reg", "certify_below",
                     "penalty_slack_tol"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and v > 0):
                raise ValueError(f"IPMOptions.{name} must be a number > 0, got {v!r}")
        if not (isinstance(self.delta, int | float) and self.delta >= 0):
            raise ValueError(f"IPMOptions.delta must be a number >= 0, got {self.delta!r}")
        for name in ("max_iter", "correctors", "certify_extra", "fixed_global_iter",
                     "fixed_global_patience", "penalty_raises"):
            v = getattr(self, name)
            if not (isinstance(v, int) and v >= 0):
                raise ValueError(f"IPMOptions.{name} must be an integer >= 0, got {v!r}")
        for name in ("primal_tol", "certificate_tol"):
            v = getattr(self, name)
            if v is not None and not (isinstance(v, int | float) and v > 0):
                raise ValueError(f"IPMOptions.{name} must be None or a number > 0, got {v!r}")
        for name in ("refine", "certificate_patience"):
            v = getattr(self, name)
            if v is not None and not (isinstance(v, int) and v >= 0):
                raise ValueError(f"IPMOptions.{name} must be None or an integer >= 0, got {v!r}")
        if not 0 < self.step_fraction < 1:
            raise ValueError(f"IPMOptions.step_fraction must be in (0, 1), got "
                             f"{self.step_fraction!r}")
        if not self.penalty_raise_factor > 1:
            raise ValueError(f"IPMOptions.penalty_raise_factor must be > 1, got "
                             f"{self.penalty_raise_factor!r}")
        if self.kernels not in KERNELS:
            raise ValueError(f"IPMOptions.kernels must be one of {KERNELS}, got "
                             f"{self.kernels!r}")
        ratios = tuple(self.purify_ratios)
        if not all(isinstance(r, int | float) and 0 < r < math.inf for r in ratios):
            raise ValueError(f"IPMOptions.purify_ratios must hold numbers > 0, got {ratios!r}")
        object.__setattr__(self, "purify_ratios", ratios)

    @property
    def primal_tolerance(self) -> float:
        """The primal residual at which the IPM's own test holds (``primal_tol``, else
        ``tol``)."""
        return self.tol if self.primal_tol is None else self.primal_tol

    @property
    def stop_certified_at(self) -> float:
        """The certified gap at which the solve stops (``certificate_tol``, else ``tol``)."""
        return self.tol if self.certificate_tol is None else self.certificate_tol

    def refinement(self, n_rows_total: int) -> tuple[int, float]:
        """``(refine, refine_gap)`` for an LP of ``T r = n_rows_total`` rows (``None`` fields
        take their size-dependent defaults)."""
        big = n_rows_total > self.refine_all_rows
        refine = (3 if big else 1) if self.refine is None else self.refine
        refine_gap = (math.inf if big else 1e-3) if self.refine_gap is None else self.refine_gap
        return refine, refine_gap

    def replace(self, **changes) -> IPMOptions:
        """A copy with ``changes`` (validated)."""
        return dataclasses.replace(self, **changes)
