"""What the paper benchmark covers: the weights, layouts, PSO budgets, labels and
:class:`BenchmarkConfig` (:meth:`~BenchmarkConfig.full` for ``mcpm bench paper``,
:meth:`~BenchmarkConfig.quick` for the smoke test)."""

from __future__ import annotations

from dataclasses import dataclass, field

__all__ = [
    "W_VALUES",
    "LAYOUTS",
    "PSO_OPTIONS",
    "QUICK_PSO_OPTIONS",
    "METHOD_LABELS",
    "GROWTH_GAP_TOL",
    "BenchmarkConfig",
]

W_VALUES = (0.0, 30.0, 50.0, 100.0, 200.0, 300.0, 500.0, 800.0)
"""Penalty weights ``w`` of the paper's Figs. 12-13."""
LAYOUTS = ("1x2", "2x2")
"""Module layouts of the paper's Section 5.2."""

PSO_OPTIONS = dict(swarm_size=20, max_iterations=100, stall_iterations=20)
"""PSO budget of the full run (about 5 ms per sample on 2 x 2)."""
QUICK_PSO_OPTIONS = dict(swarm_size=10, max_iterations=30, stall_iterations=10)
"""PSO budget of the quick run."""

METHOD_LABELS = {
    "least_norm": "least norm (M-P)",
    "minmax": "min-max",
    "pso_step": "penalty, PSO, step",
    "exact_step": "penalty, exact, step",
    "exact_traj": "penalty, exact, trajectory",
    "front": "constrained front (exact)",
}
"""Table and legend label of each method key."""

GROWTH_GAP_TOL = 1e-7
"""Certified gap required of the trajectory rows of the growth study: the library default."""
FAST_GAP = 1e-3
"""Target gap of the growth study's ``fast`` rows (``allocate(..., gap=FAST_GAP)``)."""
COARSE_SAMPLES = 4000
"""Samples of the single coarse problem of the growth study's ``coarse`` rows."""


@dataclass(frozen=True)
class BenchmarkConfig:
    """What a run covers; :meth:`full` is ``mcpm bench paper``, :meth:`quick` the smoke test.

    Attributes
    ----------
    layouts, w_values : tuple
        Layouts and penalty weights of the per-layout runs.
    pso_options : dict
        Keyword arguments of :class:`allocator.pso.PSOOptions`.
    front_points : int
        Points of the exact mutation-constrained front, per layout.
    front_budget_s : float [s]
        Time for the front of one layout; points are taken coarse to fine.
    linprog_cases : tuple of (layout, T)
        Prefixes of the trajectory on which the banded IPM is timed against
        ``scipy.optimize.linprog``.
    linprog_timeout_s : float [s]
        Per linprog case (it runs in a spawned process).
    step_backend_layout : str
        Layout of the DAQP / HiGHS step-horizon comparison.
    growth_T_layout, growth_T, growth_layouts
        Growth study: lengths of ``growth_T_layout``, and layouts at T = 628.
    growth_budget_s, growth_case_timeout_s : float [s]
        Growth study: the whole study and one case.
    perf_w : float
        ``w`` of the performance comparisons and of the growth study.
    target_layout : str
        Layout of the trajectory-horizon target (T = 628, both stages).
    target_repeats : int
        Timed runs of each target variant (after one warm-up run).
    cosim_layouts : tuple
        Layouts co-simulated in MuJoCo (penalty ``perf_w``, step horizon, the last module
        driven by motion, as in the paper's Figs 5-7).
    cosim_samples : int or None
        Samples of Eq. (27) for the co-simulation (``None``: all 628, 62.8 s).
    closed_loop_layouts : tuple
        Layouts of the closed-loop comparison (:mod:`benchmarks.paper.closed_loop`).
    closed_loop_duration : float [s]
        Simulated time of each closed-loop run from the first sample (5 s hold the 2 x 2
        min-max allocation's first switch of its active set, at 4.04 s).
    closed_loop_spreads : tuple
        Spreads of the actuator lag in the sweep.
    """

    layouts: tuple = LAYOUTS
    w_values: tuple = W_VALUES
    pso_options: dict = field(default_factory=lambda: dict(PSO_OPTIONS))
    front_points: int = 25
    front_budget_s: float = 90.0
    linprog_cases: tuple = (("2x2", 100), ("2x2", 200), ("1x2", 628))
    linprog_timeout_s: float = 60.0
    step_backend_layout: str = "2x2"
    growth_T_layout: str = "2x2"
    growth_T: tuple = (628, 10_000, 30_000, 100_000)
    growth_layouts: tuple = ("1x2", "2x2", "3x3", "4x4", "6x6")
    growth_budget_s: float = 260.0
    growth_case_timeout_s: float = 150.0
    perf_w: float = 500.0
    target_layout: str = "2x2"
    target_repeats: int = 7
    cosim_layouts: tuple = LAYOUTS
    cosim_samples: int | None = None
    closed_loop_layouts: tuple = ("2x2",)
    closed_loop_duration: float = 5.0
    closed_loop_spreads: tuple = (0.0, 0.01, 0.03, 0.1, 0.3)

    @classmethod
    def full(cls) -> BenchmarkConfig:
        """Every layout, weight and case of ``mcpm bench paper``."""
        return cls()

    @classmethod
    def quick(cls) -> BenchmarkConfig:
        """1 x 2, w in {0, 500}, a small PSO, 5 front points and a tiny growth study."""
        return cls(layouts=("1x2",), w_values=(0.0, 500.0),
                   pso_options=dict(QUICK_PSO_OPTIONS), front_points=5, front_budget_s=15.0,
                   linprog_cases=(("1x2", 50),), linprog_timeout_s=20.0,
                   step_backend_layout="1x2", growth_T_layout="1x2", growth_T=(628, 2000),
                   growth_layouts=("1x2",), target_layout="1x2", target_repeats=2,
                   growth_budget_s=20.0, growth_case_timeout_s=15.0,
                   cosim_layouts=("1x2",), cosim_samples=60, closed_loop_layouts=("1x2",),
                   closed_loop_duration=1.5, closed_loop_spreads=(0.0, 0.1))
