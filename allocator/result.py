"""Allocation results and the status enum shared by every backend."""

from __future__ import annotations

import enum
from dataclasses import dataclass, field

import numpy as np

from .metrics import mutation, peak_force

__all__ = ["Status", "Allocation", "Certificate", "StageReport", "TrajectoryReport"]


class Status(enum.Enum):
    """Outcome of an allocation, mapped from each backend's native codes."""

    OPTIMAL = "optimal"
    """Certified: relative gap and residuals within tolerance."""
    INACCURATE = "inaccurate"
    """The backend stopped near, but not certifiably at, the optimum."""
    HEURISTIC = "heuristic"
    """Feasible answer from a heuristic (PSO): no optimality claim."""
    INFEASIBLE = "infeasible"
    UNBOUNDED = "unbounded"
    MAX_ITER = "max_iter"
    NUMERICAL_ERROR = "numerical_error"
    """The backend's linear algebra broke down (non-finite values, failed factorisation)."""
    ERROR = "error"


@dataclass(frozen=True)
class Certificate:
    """Evidence of optimality.

    Attributes
    ----------
    objective : float
        Objective recomputed from the returned forces [N].
    bound : float
        Lower bound on the optimal objective (a dual objective) [N].
    gap : float
        ``(objective - bound) / max(|objective|, 1)``.
    source : str
        Where the bound comes from (e.g. ``"clarabel dual"``).
    """

    objective: float
    bound: float
    gap: float
    source: str


@dataclass(frozen=True)
class StageReport:
    """How one stage of a whole-trajectory solve went.

    Attributes
    ----------
    stage : int
        1 (the certified optimum of ``V`` or ``H``) or 2 (the tie-break, ``min sum_t V_t``).
    objective : float [N]
        Stage 1: ``max_t V_t`` (or ``H``) of its forces; stage 2: ``sum_t V_t`` of the returned
        forces.
    bound : float or None [N]
        Valid lower bound on that objective (stage 2: under the stage-1 cap).
    gap : float
        ``(objective - bound) / max(|objective|, 1)`` (``nan`` without a bound).
    iterations : int
        Backend iterations, summed over every attempt.
    status : Status
        The backend's status of the attempt that was kept.
    solve_time, build_time : float [s]
        Summed over every attempt.
    global_value : float or None [N]
        The LP's own global scalar: stage 1 the value ``S``, stage 2 the capped ``S``.
    delta : float or None
        Stage 1, banded IPM: the dual regularisation of the attempt kept (``None``: default).
    penalty : float or None
        Stage 2: the weight ``M`` of the cap slack in the solve kept.
    tries : tuple of (float, int)
        Stage 2: ``(M, iterations)`` of every solve, in order.
    cap_excess : float
        Stage 2: relative excess of the returned forces' ``V`` over the stage-1 cap (>= 0).
    tight_primal : bool
        Stage 2, banded IPM: run to the primal tolerance ``ipm_tol / w``.
    """

    stage: int
    objective: float
    bound: float | None
    gap: float
    iterations: int
    status: Status
    solve_time: float
    build_time: float
    global_value: float | None = None
    delta: float | None = None
    penalty: float | None = None
    tries: tuple[tuple[float, int], ...] = ()
    cap_excess: float = 0.0
    tight_primal: bool = False


@dataclass(frozen=True)
class TrajectoryReport:
    """The two stages of a whole-trajectory solve (:class:`Allocation.trajectory`).

    Attributes
    ----------
    stage1, stage2 : StageReport
    parallel_stages : bool
        Whether stage 2 ran in a second thread while stage 1 ran.
    max_mutation : float or None [N]
        ``K`` of the constrained form.
    """

    stage1: StageReport
    stage2: StageReport
    parallel_stages: bool = False
    max_mutation: float | None = None

    @property
    def iterations(self) -> int:
        """Iterations of both stages."""
        return self.stage1.iterations + self.stage2.iterations


@dataclass(frozen=True)
class Allocation:
    r"""Forces allocated along a trajectory.

    Attributes
    ----------
    forces : (T, n) [N]
        Leg forces, positive when extending.
    method : str
        ``"least_norm"``, ``"minmax"``, ``"penalty"``, ``"constrained"``, ``"family"``.
    solver : str
        Backend that produced the forces.
    status : Status
    w : float
        Penalty coefficient (0 where it does not apply).
    horizon : str
        ``"step"`` or ``"trajectory"``.
    objective : float
        The method's objective evaluated on ``forces`` [N].
    certificate : Certificate or None
        Dual bound and gap for exact methods; for horizon ``step`` the gap is the worst over
        samples of the per-sample gaps.
    solve_time, build_time : float [s]
        Two phases that do not overlap: building the programs, and solving them (with the
        certification and verification); for the trajectory horizon their sum is the wall
        clock of the call (a stage 2 built while stage 1 runs counts in ``solve_time``).
    info : dict
        Backend specifics of the per-sample and family methods (iterations, per-sample gaps,
        PSO history, ...).
    trajectory : TrajectoryReport or None
        The two stages of a whole-trajectory solve (``penalty`` or ``constrained`` with
        horizon ``trajectory``).
    sample_period : float or None [s]
        The problem's ``sample_period`` (``None`` when unknown).
    w_rate : float or None [N per N/s, i.e. s]
        The penalty weight per second, ``w * sample_period`` (``penalty``, ``family``;
        ``None`` without a sample period): ``V_t = H_t + w_rate U_t / sample_period``.
    max_mutation : float or None [N]
        ``K`` per sample of ``constrained`` (``U_t <= K``).
    max_rate : float or None [N/s]
        ``K / sample_period`` (``constrained``; ``None`` without a sample period).

    Notes
    -----
    ``w`` and ``max_mutation`` are what the solvers used, whether the call gave them or their
    rates (docs/conventions.md, "Per-sample values and rates").
    """

    forces: np.ndarray
    method: str
    solver: str
    status: Status
    w: float = 0.0
    horizon: str = "step"
    objective: float = float("nan")
    certificate: Certificate | None = None
    solve_time: float = 0.0
    build_time: float = 0.0
    info: dict = field(default_factory=dict)
    trajectory: TrajectoryReport | None = None
    sample_period: float | None = None
    w_rate: float | None = None
    max_mutation: float | None = None
    max_rate: float | None = None

    # ---- per-sample figures (docs/conventions.md)
    @property
    def H_t(self) -> np.ndarray:
        """Largest leg force per sample, ``(T,)`` [N]."""
        return peak_force(self.forces)

    @property
    def U_t(self) -> np.ndarray:
        """Force mutation per sample, ``(T,)`` [N] (``U_0 = 0``)."""
        return mutation(self.forces)

    def V_t(self, w: float | None = None) -> np.ndarray:
        """Per-sample penalty value ``H_t + w U_t`` (``w`` defaults to the result's own)."""
        return self.H_t + (self.w if w is None else w) * self.U_t

    @property
    def H(self) -> float:
        """``max_t H_t`` [N]."""
        return float(self.H_t.max())

    @property
    def U(self) -> float:
        """``max_t U_t`` [N]."""
        return float(self.U_t.max())

    @property
    def V(self) -> float:
        """``max_t V_t`` with the result's ``w`` [N]."""
        return float(self.V_t().max())

    @property
    def mutation_rate(self) -> float | None:
        """``U / sample_period`` [N/s]: the largest rate of change of a leg force between
        samples (``None`` without a sample period)."""
        return None if self.sample_period is None else self.U / self.sample_period

    @property
    def gap(self) -> float | None:
        """Relative optimality gap, or ``None`` for heuristics."""
        return None if self.certificate is None else self.certificate.gap

    def residuals(self, problem) -> dict[str, float]:
        """Recompute feasibility from the forces.

        Returns ``dynamics`` (max ``|J_t tau_t - b_t|`` [N, N·m]), ``dynamics_relative``
        (divided by ``max |b|``), ``bounds`` and ``mutation`` (largest violations [N]).
        """
        r = problem.dynamics_residual(self.forces)
        scale = max(float(np.abs(problem.b).max()), 1.0)
        return {
            "dynamics": float(r.max()),
            "dynamics_relative": float(r.max()) / scale,
            "bounds": problem.bound_violation(self.forces),
            "mutation": problem.mutation_violation(self.forces),
        }

    def summary(self) -> str:
        """One-screen text summary."""
        gap = "n/a" if self.gap is None else f"{self.gap:.2e}"
        dt = self.sample_period
        at = "" if dt is None else f" (sample period {dt:.6g} s)"
        lines = [f"method   {self.method} (horizon {self.horizon}, w = {self.w:g})"]
        if self.w_rate is not None:
            lines.append(f"w        {self.w:.6g} per sample = w_rate {self.w_rate:.6g} N per "
                         f"N/s{at}")
        if self.max_mutation is not None:
            rate = "" if self.max_rate is None else f" = max_rate {self.max_rate:.6g} N/s"
            lines.append(f"K        {self.max_mutation:.6g} N per sample{rate}{at}")
        rate = "" if dt is None else f" per sample = {self.mutation_rate:.4f} N/s"
        lines += [
            f"solver   {self.solver}  status {self.status.value}",
            f"H        {self.H:.4f} N",
            f"U        {self.U:.4f} N{rate}",
            f"V        {self.V:.4f} N",
            f"gap      {gap}",
            f"time     solve {self.solve_time:.4f} s, build {self.build_time:.4f} s",
        ]
        return "\n".join(lines)
