"""Particle swarm optimisation (PSO) of the penalty allocation, as the paper runs it.

Jiang et al. (2023) minimise the per-sample penalty value of Eq. (26) with PSO over the
null-space coordinates ``X`` of Eq. (25), ``tau_t = C2_t + C1_t X`` (``C1_t`` an orthonormal
basis of ``ker J_t``, ``C2_t`` the least-norm forces), one sample after the other
(horizon ``step``, docs/conventions.md):

.. math::
    V_t(X) = \\max_k |\\tau_{tk}(X)| + w \\max_k |\\tau_{tk}(X) - \\tau_{t-1,k}|,
    \\qquad V_1 = H_1 .

This module follows the flow of the paper's Figure 3 -- initialise the swarm, evaluate,
update personal and global bests, update velocities and positions, stop at the iteration
limit or on stall -- with every parameter in :class:`PSOOptions`.

Design, in short (the measurements behind it: ``python benchmarks/bench_pso.py``, tables
in ``benchmarks/results/pso/``):

* *Search box.* Positions start uniformly in a box ``centre ± half_width`` per coordinate.
  The centre is the previous sample's choice projected onto the current null-space basis,
  ``X_c = C1_t^T (tau_(t-1) - C2_t)`` (``box_center="previous"``; the first sample uses the
  least-norm point ``X = 0``), planted as one particle (``include_center``), so a sample never
  does worse than keeping the previous forces as far as the dynamics allow. The half-width is
  ``box_scale = 0.1`` times the peak least-norm force, capped when ``w > 0`` by the bound
  ``(V(X_c) - ||C2||_2/sqrt(n)) / w`` on the optimal mutation. Positions are not confined to
  the box (``confine=False``).
* *Swarm.* Linear inertia schedule 0.9 -> 0.4, velocity clamp, stall test on the global
  best; every parameter is a field of :class:`PSOOptions`.
* *Library.* pyswarms reaches the same gaps at about twice the time and draws from NumPy's
  global state (no seed); pymoo's per-call overhead costs about a second per sample. So the
  minimiser below is written here (vectorised NumPy, seeded by a ``numpy.random.Generator``);
  both libraries are run side by side in the benchmark.

Nothing here is exact: results carry :attr:`~allocator.result.Status.HEURISTIC`. The exact
per-sample optimum is a small linear program (``allocator.allocate(..., method="penalty",
horizon="step")``); PSO's value is never below it.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass

import numpy as np

from .errors import InvalidProblemError
from .problem import AllocationProblem
from .progress import run_progress
from .result import Allocation, Status

__all__ = ["PSOOptions", "PSOResult", "pso_minimize", "pso_penalty_step", "step_objective"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class PSOOptions:
    """Parameters of the particle swarm (global-best topology).

    Attributes
    ----------
    swarm_size : int
        Number of particles ``P`` (default 40).
    max_iterations : int
        Iteration limit per optimisation (default 400).
    inertia_start, inertia_end : float
        Inertia weight, decreased linearly from ``inertia_start`` at the first iteration to
        ``inertia_end`` at ``max_iterations`` (Shi & Eberhart; default 0.9 -> 0.4). Equal
        values give a constant inertia.
    c1, c2 : float
        Cognitive (personal-best) and social (global-best) acceleration coefficients
        (default 1.5 each).
    velocity_clamp : float
        Largest speed per coordinate, as a fraction of the box width (default 0.2).
    stall_iterations : int
        Stop when the global best improved by no more than ``stall_tol`` (relative to its
        magnitude, at least 1) over this many iterations (default 60; 0 disables).
    stall_tol : float
        Relative improvement regarded as none (default 1e-9).
    box_center : {"previous", "least_norm"}
        Centre of the initial box in null-space coordinates: the previous sample's forces
        projected onto the current basis, or 0 (the least-norm forces). The first sample
        always uses 0.
    box_scale : float
        Box half-width per coordinate, in units of the sample's peak least-norm force
        ``max_k |C2_tk|`` (default 0.1).
    include_center : bool
        Plant the box centre as one of the initial particles (default True).
    confine : bool
        Clip positions to the box (absorbing walls: the velocity component is zeroed) instead
        of letting particles leave it (default False).
    constraint_penalty : float
        Exact-penalty factor on the violation of force bounds or of the problem's mutation
        bound, when the problem has any, per unit of ``1 + w`` (default 100).
    """

    swarm_size: int = 40
    max_iterations: int = 400
    inertia_start: float = 0.9
    inertia_end: float = 0.4
    c1: float = 1.5
    c2: float = 1.5
    velocity_clamp: float = 0.2
    stall_iterations: int = 60
    stall_tol: float = 1e-9
    box_center: str = "previous"
    box_scale: float = 0.1
    include_center: bool = True
    confine: bool = False
    constraint_penalty: float = 100.0

    def __post_init__(self):
        checks = [
            ("swarm_size", self.swarm_size >= 2),
            ("max_iterations", self.max_iterations >= 1),
            ("c1", self.c1 >= 0),
            ("c2", self.c2 >= 0),
            ("velocity_clamp", self.velocity_clamp > 0),
            ("stall_iterations", self.stall_iterations >= 0),
            ("stall_tol", self.stall_tol >= 0),
            ("box_center", self.box_center in ("previous", "least_norm")),
            ("box_scale", self.box_scale > 0),
            ("constraint_penalty", self.constraint_penalty >= 0),
        ]
        for name, ok in checks:
            if not ok:
                raise InvalidProblemError(name, f"invalid PSO option {getattr(self, name)!r}")

    def inertia(self, iteration: int) -> float:
        """Inertia weight at ``iteration`` (0-based) of the linear schedule."""
        frac = iteration / max(self.max_iterations - 1, 1)
        return self.inertia_start + (self.inertia_end - self.inertia_start) * frac


@dataclass(frozen=True)
class PSOResult:
    """Outcome of :func:`pso_minimize`.

    Attributes
    ----------
    x : (d,)
        Global best position.
    fun : float
        Objective at ``x``.
    iterations : int
        Velocity/position updates performed.
    evaluations : int
        Objective evaluations (particles times swarm evaluations).
    stalled : bool
        Whether the stall test, not the iteration limit, stopped the run.
    history : (iterations + 1,)
        Global best value after initialisation and after each iteration.
    """

    x: np.ndarray
    fun: float
    iterations: int
    evaluations: int
    stalled: bool
    history: np.ndarray


def _initial_swarm(lo, hi, options, rng, init):
    """Uniform positions in the box (``init`` rows planted first) and uniform velocities."""
    P, d = options.swarm_size, lo.shape[0]
    x = lo + (hi - lo) * rng.random((P, d))
    if init is not None:
        init = np.atleast_2d(np.asarray(init, dtype=float))[:P]
        x[: init.shape[0]] = init
    vmax = options.velocity_clamp * (hi - lo)
    v = vmax * (2.0 * rng.random((P, d)) - 1.0)
    return x, v, vmax


def _stalled(history: list[float], options: PSOOptions) -> bool:
    """Stall test: no relative improvement beyond ``stall_tol`` over ``stall_iterations``."""
    k = options.stall_iterations
    if k == 0 or len(history) <= k:
        return False
    old, new = history[-k - 1], history[-1]
    return old - new <= options.stall_tol * max(abs(new), 1.0)


def pso_minimize(
    f: Callable[[np.ndarray], np.ndarray],
    lo: np.ndarray,
    hi: np.ndarray,
    options: PSOOptions | None = None,
    rng: np.random.Generator | None = None,
    init: np.ndarray | None = None,
) -> PSOResult:
    """Minimise ``f`` with a global-best particle swarm (the flow of the paper's Fig. 3).

    Parameters
    ----------
    f : callable
        Maps positions ``(P, d)`` to values ``(P,)``; called once per iteration for the
        whole swarm.
    lo, hi : (d,)
        Initial box (and walls when ``options.confine``); ``lo < hi``.
    options : PSOOptions, optional
    rng : numpy.random.Generator, optional
        Source of all randomness (default ``default_rng(0)``); the same generator state gives
        the same result bit for bit.
    init : (k, d), optional
        Positions planted as the first ``k`` particles (e.g. a warm start).

    Returns
    -------
    PSOResult
    """
    options = options or PSOOptions()
    rng = np.random.default_rng(0) if rng is None else rng
    lo, hi = np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)
    if lo.shape != hi.shape or lo.ndim != 1 or not np.all(hi > lo):
        raise InvalidProblemError("lo", "need 1-D lo < hi of equal shape")
    x, v, vmax = _initial_swarm(lo, hi, options, rng, init)
    pbest, pval = x.copy(), np.asarray(f(x), dtype=float)
    g = int(np.argmin(pval))
    history = [float(pval[g])]
    stalled, it = False, 0
    P, d = x.shape
    while it < options.max_iterations:
        r = rng.random((2, P, d))
        v = (
            options.inertia(it) * v
            + options.c1 * r[0] * (pbest - x)
            + options.c2 * r[1] * (pbest[g] - x)
        )
        np.clip(v, -vmax, vmax, out=v)
        x = x + v
        if options.confine:
            out = (x < lo) | (x > hi)
            np.clip(x, lo, hi, out=x)
            v[out] = 0.0
        val = f(x)
        better = val < pval
        pbest[better], pval[better] = x[better], val[better]
        g = int(np.argmin(pval))
        history.append(float(pval[g]))
        it += 1
        if _stalled(history, options):
            stalled = True
            break
    return PSOResult(
        pbest[g].copy(), float(pval[g]), it, P * (it + 1), stalled, np.asarray(history)
    )


def step_objective(
    C2: np.ndarray,
    C1: np.ndarray,
    prev: np.ndarray | None,
    w: float,
    penalty: Callable[[np.ndarray], np.ndarray] | None = None,
) -> Callable[[np.ndarray], np.ndarray]:
    """The vectorised per-sample value ``V_t(X)`` for particles ``X`` of shape ``(P, d)``.

    Parameters
    ----------
    C2 : (n,)
        Least-norm forces of the sample [N].
    C1 : (n, d)
        Orthonormal null-space basis.
    prev : (n,) or None
        Forces chosen at the previous sample (None at the first sample: ``V = H``).
    w : float
        Penalty coefficient.
    penalty : callable, optional
        Maps forces ``(P, n)`` to an added penalty ``(P,)`` (constraint violations).
    """

    def f(X: np.ndarray) -> np.ndarray:
        tau = C2 + X @ C1.T
        val = np.max(np.abs(tau), axis=1)
        if prev is not None and w != 0.0:
            val = val + w * np.max(np.abs(tau - prev), axis=1)
        if penalty is not None:
            val = val + penalty(tau)
        return val

    return f


def _constraint_penalty(problem: AllocationProblem, t: int, prev, w: float, options):
    """Exact penalty on bound / mutation-bound violation at sample ``t`` (None if none)."""
    lo = None if problem.lower is None else problem.lower[t]
    up = None if problem.upper is None else problem.upper[t]
    mm = None if (problem.max_mutation is None or prev is None) else problem.max_mutation[t]
    if lo is None and up is None and mm is None:
        return None
    rho = options.constraint_penalty * (1.0 + w)

    def pen(tau: np.ndarray) -> np.ndarray:
        viol = np.zeros(tau.shape[0])
        if lo is not None:
            viol = np.maximum(viol, np.max(lo - tau, axis=1))
        if up is not None:
            viol = np.maximum(viol, np.max(tau - up, axis=1))
        if mm is not None:
            viol = np.maximum(viol, np.max(np.abs(tau - prev) - mm, axis=1))
        return rho * viol

    return pen


def _sample_box(C2, C1, prev, w, options):
    """Centre and half-width of the initial box at one sample (see module docstring).

    The half-width is ``box_scale`` times a force radius ``r``: the peak least-norm force,
    and, when a mutation penalty applies, at most the bound ``U_ub = (V(centre) - H_lb) / w``
    on the optimal mutation (``H_lb = ||C2||_2 / sqrt(n)`` bounds ``H`` from below because
    ``C1 X`` is orthogonal to ``C2``; any minimiser has ``V <= V(centre)``).
    """
    n, d = C1.shape
    center = np.zeros(d)
    if prev is not None and options.box_center == "previous":
        center = C1.T @ (prev - C2)
    radius = max(float(np.max(np.abs(C2))), 1.0)
    if prev is not None and w > 0:
        tau_c = C2 + C1 @ center
        v_c = np.max(np.abs(tau_c)) + w * np.max(np.abs(tau_c - prev))
        h_lb = float(np.linalg.norm(C2)) / np.sqrt(n)
        radius = min(radius, max((v_c - h_lb) / w, 1e-9 * radius))
    return center, np.full(d, options.box_scale * radius)


def pso_penalty_step(
    problem: AllocationProblem,
    w: float,
    options: PSOOptions | None = None,
    seed: int = 0,
    progress: bool | None = None,
) -> Allocation:
    """Penalty allocation, horizon ``step``, each sample minimised by PSO (the paper's method).

    Parameters
    ----------
    problem : AllocationProblem
    w : float
        Penalty coefficient, ``w >= 0``.
    options : PSOOptions, optional
    seed : int
        Seed of ``numpy.random.default_rng``; one generator serves all samples in order, so
        the same seed gives bit-identical forces.
    progress : bool, optional
        Progress over the samples (:func:`allocator.progress.run_progress`): ``None`` a bar
        on a usable terminal, otherwise a log record of ``allocator.progress`` at most every
        few seconds (none for a run shorter than that); ``True`` the bar; ``False`` nothing.

    Returns
    -------
    Allocation
        ``method="penalty"``, ``solver="pso"``, ``status=HEURISTIC``, ``horizon="step"``,
        ``objective = max_t V_t``. ``info`` holds ``iterations`` and ``stalled`` (per
        sample), ``evaluations`` (total), ``seed``, ``gbest`` (per-sample best ``V_t``,
        including any constraint penalty), ``options`` and ``constraint_violation``.
    """
    w = float(w)
    if not np.isfinite(w) or w < 0:
        raise InvalidProblemError("w", f"must be finite and >= 0, got {w}")
    options = options or PSOOptions()
    rng = np.random.default_rng(seed)
    T, n = problem.least_norm.shape
    forces = np.empty((T, n))
    iters, stalled, gbest = np.zeros(T, int), np.zeros(T, bool), np.empty(T)
    evaluations, prev = 0, None
    start = time.perf_counter()
    with run_progress(progress, f"pso w={w:g}", total=T, unit="samples") as shown:
        for t in range(T):
            forces[t], res = _solve_sample(problem, t, prev, w, options, rng)
            iters[t], stalled[t], gbest[t] = res.iterations, res.stalled, res.fun
            evaluations += res.evaluations
            prev = forces[t]
            shown.advance()
    elapsed = time.perf_counter() - start
    alloc = Allocation(
        forces,
        method="penalty",
        solver="pso",
        status=Status.HEURISTIC,
        w=w,
        horizon="step",
        solve_time=elapsed,
        info={
            "iterations": iters,
            "stalled": stalled,
            "evaluations": int(evaluations),
            "seed": seed,
            "gbest": gbest,
            "options": asdict(options),
        },
    )
    viol = max(problem.bound_violation(forces), problem.mutation_violation(forces))
    alloc.info["constraint_violation"] = viol
    log.info(
        "pso penalty w=%g: %d samples, %d evaluations, %.3f s, V=%.6g N",
        w,
        T,
        evaluations,
        elapsed,
        alloc.V,
    )
    return _with_objective(alloc)


def _solve_sample(problem, t, prev, w, options, rng):
    """PSO at sample ``t``; returns the forces ``(n,)`` and the :class:`PSOResult`."""
    C2, C1 = problem.least_norm[t], problem.null_basis[t]
    if C1.shape[1] == 0:  # no redundancy: the dynamics fix the forces
        res = PSOResult(np.zeros(0), float("nan"), 0, 0, False, np.zeros(0))
        return C2.copy(), res
    f = step_objective(C2, C1, prev, w, _constraint_penalty(problem, t, prev, w, options))
    center, half = _sample_box(C2, C1, prev, w, options)
    init = center[None, :] if options.include_center else None
    res = pso_minimize(f, center - half, center + half, options, rng, init=init)
    return C2 + C1 @ res.x, res


def _with_objective(alloc: Allocation) -> Allocation:
    """Fill ``objective`` with ``V = max_t V_t`` recomputed from the forces."""
    from dataclasses import replace

    return replace(alloc, objective=alloc.V)
