"""The stages a paper run reports and the work each stands for.

A stage's work is its expected duration in seconds on the reference machine of
``benchmarks/results/paper`` (2 cores), from the kind of stage, the layout and the
configuration. Only the ratios matter: the progress display divides the remaining work by the
rate measured on the stages already done (:class:`allocator.progress.ProgressMeter`), so the
ETA follows the machine it runs on. :func:`stage_count` and :func:`stage_work` are the totals
the run announces; every stage the run reports or skips carries the work these functions count.
"""

from __future__ import annotations

import math

from .config import BenchmarkConfig

__all__ = [
    "LEAST_NORM_MINMAX_WORK",
    "EXACT_STEP_WORK",
    "FIGURES_WORK",
    "closed_loop_work",
    "cosim_work",
    "exact_trajectory_work",
    "front_point_work",
    "front_search_work",
    "growth_case_work",
    "growth_cases",
    "growth_works",
    "linprog_work",
    "pso_work",
    "stage_count",
    "stage_work",
    "step_backends_work",
    "target_work",
]

LEAST_NORM_MINMAX_WORK = 0.1
"""Least norm and min-max of one layout."""
EXACT_STEP_WORK = 0.05
"""The exact step-horizon penalty allocation of one layout and ``w``."""
FIGURES_WORK = 5.0
"""The figures and tables at the end of the run."""
_SPAWN_S = 2.5
"""A fresh spawned process: start, imports, loading the compiled kernels."""


def _n(layout: str) -> int:
    """Legs of ``"MxN"``."""
    m, n = (int(s) for s in layout.split("x"))
    return 6 * m * n


def pso_work(cfg: BenchmarkConfig) -> float:
    """PSO over 628 samples: about 2 s at 20 particles and up to 100 iterations, of which
    0.4 s do not depend on the swarm."""
    o = cfg.pso_options
    return 0.4 + 1.6 * o.get("swarm_size", 40) * o.get("max_iterations", 400) / 2000.0


def exact_trajectory_work(layout: str) -> float:
    """The certified trajectory-horizon penalty allocation and PSO's gap to the exact step."""
    return 0.03 * _n(layout) + 0.05


def front_search_work(layout: str) -> float:
    """The search for the smallest feasible ``K`` of the front (up to three solves)."""
    return 0.05 * _n(layout)


def front_point_work(layout: str) -> float:
    """One point of the exact mutation-constrained front."""
    return 0.017 * _n(layout)


def linprog_work(cfg: BenchmarkConfig, layout: str, T: int) -> float:
    """One linprog comparison: the banded IPM, then ``linprog`` in a spawned process, until
    its timeout at most (0.3 s on 1 x 2 at T = 50, 15 s at T = 628, 19 s on 2 x 2 at
    T = 100)."""
    linprog = 0.3 * (T / 50) ** 1.54 * (_n(layout) / 12) ** 4.4
    return min(linprog, cfg.linprog_timeout_s) + _SPAWN_S + 0.1


def target_work(cfg: BenchmarkConfig) -> float:
    """The trajectory target: three IPM variants, ``target_repeats + 1`` runs each, and
    Clarabel once."""
    scale = _n(cfg.target_layout) / 24
    return (cfg.target_repeats + 1) * 3.0 * scale + 1.5 * scale


def step_backends_work(cfg: BenchmarkConfig) -> float:
    """The active set, DAQP and HiGHS over the step horizon, step() timed call by call with
    HiGHS's reference per sample, and building the problem."""
    return 2.0 + 0.15 * _n(cfg.step_backend_layout)


def cosim_work(cfg: BenchmarkConfig, layout: str) -> float:
    """The co-simulation of one layout, its open loop and their files."""
    samples = 628 if cfg.cosim_samples is None else cfg.cosim_samples
    return samples / 628 * 0.45 * _n(layout) + 3.0


def closed_loop_work(cfg: BenchmarkConfig, layout: str) -> float:
    """The closed-loop comparison of one layout: five methods under four conditions and the
    sweep's other spreads for three methods, about 0.15 ms per tick and 12 legs on 2 cores,
    and the whole-trajectory plan."""
    runs = 20 + 3 * len([s for s in cfg.closed_loop_spreads if s not in (0.0, 0.1)])
    return runs * cfg.closed_loop_duration * 1000 * (0.2e-3 + 0.15e-3 * _n(layout) / 12) \
        + 0.05 * _n(layout)


def growth_case_work(cfg: BenchmarkConfig, layout: str, T: int, horizon: str) -> float:
    """One growth case in its spawned process (capped by the case timeout): the process,
    the warm-up, building the problem and the solve, from the scaling the study measures."""
    n = _n(layout)
    ratio, p = T / 628, max(n - 4, 1) / 20
    if horizon == "step":
        solve = 0.045 * ratio * (n / 24) ** 2
    elif horizon == "trajectory":
        solve = 0.55 * ratio ** 1.4 * p ** 2.5
    else:  # fast, coarse
        solve = 0.6 * ratio ** 0.6 * p ** 2.2
    build = 0.025 * ratio * n / 24
    return min(_SPAWN_S + 0.4 + build + solve, cfg.growth_case_timeout_s)


def growth_cases(cfg: BenchmarkConfig) -> list[tuple[str, int, str]]:
    """``(layout, T, horizon)`` of every growth case of ``cfg``, in the order they are run:
    the lengths of ``cfg.growth_T_layout``, then the layouts at T = 628. Horizons: ``step``,
    ``trajectory`` (exact, both stages), ``fast`` (``allocate(..., gap=FAST_GAP)``) and, for
    the lengths, ``coarse`` (one coarse problem of ``COARSE_SAMPLES`` samples, certified)."""
    tl = cfg.growth_T_layout
    hzs = ("step", "trajectory", "fast")
    cases = [(tl, T, hz) for T in cfg.growth_T for hz in hzs + ("coarse",)]
    cases += [(lay, 628, hz) for lay in cfg.growth_layouts for hz in hzs
              if lay != tl or 628 not in cfg.growth_T]
    return cases


def growth_works(cfg: BenchmarkConfig, budget_s: float | None = None) -> dict:
    """``{(layout, T, horizon): work}`` of every growth case; scaled down to sum to
    ``budget_s`` (the study's budget) when they exceed it."""
    works = {c: growth_case_work(cfg, *c) for c in growth_cases(cfg)}
    total = sum(works.values())
    if budget_s is not None and math.isfinite(budget_s) and total > budget_s > 0:
        works = {c: w * budget_s / total for c, w in works.items()}
    return works


def _layout_stages(cfg: BenchmarkConfig, layout: str) -> list[float]:
    per_w = [EXACT_STEP_WORK, pso_work(cfg), exact_trajectory_work(layout)]
    return ([LEAST_NORM_MINMAX_WORK] + per_w * len(cfg.w_values)
            + [front_search_work(layout)] + [front_point_work(layout)] * cfg.front_points)


def _stages(cfg: BenchmarkConfig, skip_growth: bool) -> list[float]:
    """The work of every stage a full run of ``cfg`` reports, in order."""
    out = []
    for layout in cfg.layouts:
        out += _layout_stages(cfg, layout)
    out += [linprog_work(cfg, layout, T) for layout, T in cfg.linprog_cases]
    out += [target_work(cfg), step_backends_work(cfg)]
    out += [cosim_work(cfg, layout) for layout in cfg.cosim_layouts]
    out += [closed_loop_work(cfg, layout) for layout in cfg.closed_loop_layouts]
    if not skip_growth:
        out += list(growth_works(cfg, cfg.growth_budget_s).values())
    return out + [FIGURES_WORK]


def stage_count(cfg: BenchmarkConfig, skip_growth: bool = False) -> int:
    """Number of stages a run of ``cfg`` reports (its progress total): per layout least
    norm and min-max, three per weight, the front's search and points; the performance
    comparisons, the co-simulations, the closed-loop comparisons, the growth cases and the
    figures."""
    return len(_stages(cfg, skip_growth))


def stage_work(cfg: BenchmarkConfig, skip_growth: bool = False) -> float:
    """Total work of the stages of :func:`stage_count`."""
    return sum(_stages(cfg, skip_growth))
