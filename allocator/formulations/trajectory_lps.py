r"""Builders of the whole-trajectory LPs as :class:`~allocator.formulations.staged_lp.StagedLP`.

With the null-space split :math:`\tau_t = C_{2,t} + C_{1,t} x_t` (``problem.least_norm``,
``problem.null_basis``) the dynamics hold exactly; the rows bound the peak force, the mutation
and the limits leg by leg (docs/methods.md). Everything is in scaled units: forces are
divided by ``problem.force_scale``. Per-sample variables ``y_t = (x_t, h_t[, u_t])`` with
``x_t`` in :math:`R^m` (``m = n - 6``), ``h_t`` the peak-force epigraph and ``u_t`` the
mutation epigraph (penalty form, ``w > 0``).
"""

from __future__ import annotations

import numpy as np

from ..problem import AllocationProblem
from ..settings import Settings
from .staged_lp import PAD_RHS as _PAD_RHS
from .staged_lp import ROLES, LegStructure, StagedLP, TrajectoryForm

__all__ = ["build_penalty_trajectory", "build_constrained_trajectory"]


class _Rows:
    """Accumulates row groups: stored columns ``(Gq, Fq)`` of shape ``(T, k, nq)``, ``(g, e)`` of
    shape ``(T, k)`` and their ``x`` parts (``leg``, ``a``, ``b``; see :class:`LegStructure`)."""

    def __init__(self, T: int, nq: int):
        self.T, self.nq = T, nq
        self.G: list[np.ndarray] = []
        self.F: list[np.ndarray] = []
        self.g: list[np.ndarray] = []
        self.e: list[np.ndarray] = []
        self.leg: list[np.ndarray] = []
        self.a: list[np.ndarray] = []
        self.b: list[np.ndarray] = []
        self.role: list[np.ndarray] = []

    def add(self, Gq, e, Fq=None, g=None, leg=None, a=None, b=None, role: int = 0) -> None:
        """Add rows; ``leg``/``a``/``b`` describe their ``x`` parts (see LegStructure),
        ``role`` what their multipliers weigh (see :data:`ROLES`)."""
        k = e.shape[1]
        self.role.append(np.full(k, role))
        self.G.append(Gq)
        self.F.append(np.zeros((self.T, k, self.nq)) if Fq is None else Fq)
        self.g.append(np.zeros((self.T, k)) if g is None else g)
        self.e.append(e)
        self.leg.append(np.full(k, -1) if leg is None else np.asarray(leg))
        self.a.append(np.zeros((self.T, k)) if a is None else a)
        self.b.append(np.zeros((self.T, k)) if b is None else b)

    def stack(self, basis: np.ndarray):
        cat = [np.concatenate(getattr(self, name), axis=1) for name in ("G", "F", "g", "e")]
        legs = LegStructure(
            basis,
            np.concatenate(self.leg),
            np.concatenate(self.a, axis=1),
            np.concatenate(self.b, axis=1),
        )
        return (*cat, legs, np.concatenate(self.role))


def _pad(rows: np.ndarray, Gq: np.ndarray, e: np.ndarray, a, b=None):
    """Turn the rows where ``rows`` (T, k) is true into all-zero padding rows (``e = 1``)."""
    if rows.any():
        Gq[rows] = 0.0
        a[rows] = 0.0
        if b is not None:
            b[rows] = 0.0
        e = np.where(rows, _PAD_RHS, e)
    return e


def _scaled_split(problem: AllocationProblem):
    fs = problem.force_scale
    return problem.least_norm / fs, problem.null_basis, fs


def _force_rows(rows: _Rows, c2, C1, nq: int, col: int) -> None:
    r"""``±(c2 + C1 x) - h <= 0`` (``col`` = stored column of ``h``)."""
    T, n, _ = C1.shape
    for sign in (1.0, -1.0):
        Gq = np.zeros((T, n, nq))
        Gq[:, :, col] = -1.0
        rows.add(Gq, -sign * c2, leg=np.arange(n), a=np.full((T, n), sign),
                 role=ROLES["force"])


def _difference_rows(
    rows: _Rows, c2, C1, nq: int, bound: np.ndarray | None, u_col: int | None
) -> None:
    r"""``±(tau_t - tau_(t-1)) - u_t <= bound_t`` for ``t >= 1``; padding at ``t = 0``.

    ``bound``: ``(T, n)`` scaled (may be ``inf``) or ``None`` for zero; ``u_col`` the stored
    column of ``u_t`` (or ``None``).
    """
    T, n, _ = C1.shape
    dc2 = np.zeros((T, n))
    dc2[1:] = c2[1:] - c2[:-1]
    for sign in (1.0, -1.0):
        Gq = np.zeros((T, n, nq))
        e = -sign * dc2 + (0.0 if bound is None else bound)
        if u_col is not None:
            Gq[1:, :, u_col] = -1.0
        a = np.full((T, n), sign)
        b = np.full((T, n), -sign)
        pad = ~np.isfinite(e)
        pad[0] = True
        e = _pad(pad, Gq, e, a, b)
        role = ROLES["mutation"] if u_col is not None else ROLES["mutation_limit"]
        rows.add(Gq, e, leg=np.arange(n), a=a, b=b, role=role)


def _bound_rows(rows: _Rows, problem: AllocationProblem, c2, C1, nq: int, fs: float) -> None:
    """``lower <= tau <= upper`` where finite (only leg columns with some finite bound)."""
    T, n, _ = C1.shape
    for lim, sign in ((problem.upper, 1.0), (problem.lower, -1.0)):
        if lim is None:
            continue
        legs = np.flatnonzero(np.isfinite(lim).any(axis=0))
        if legs.size == 0:
            continue
        Gq = np.zeros((T, legs.size, nq))
        e = sign * (lim[:, legs] / fs - c2[:, legs])
        a = np.full((T, legs.size), sign)
        e = _pad(~np.isfinite(e), Gq, e, a)
        rows.add(Gq, e, leg=legs, a=a, role=ROLES["limit"])


def _mutation_bound(problem: AllocationProblem, K: float | None, fs: float):
    """Scaled per-leg mutation bound ``min(K, max_mutation)``, ``(T, n)`` or ``None``."""
    T, n = problem.n_samples, problem.n_forces
    bound = None if K is None else np.full((T, n), K / fs)
    if problem.max_mutation is not None:
        mm = problem.max_mutation / fs
        bound = mm if bound is None else np.minimum(bound, mm)
    return bound


def _soft_cap_rows(rows: _Rows, G: np.ndarray, cap_scaled: float, M: float) -> None:
    r"""Stage-2 cap as an exact penalty: ``V_t - sigma <= cap`` and ``-M sigma <= 0``.

    ``G`` (T, 1, nq) holds ``V_t`` (stored columns); ``sigma`` is the LP's global scalar. The
    sign row is scaled by ``M`` so that its multiplier is O(1).
    """
    T = G.shape[0]
    rows.add(G, np.full((T, 1), cap_scaled), g=np.full((T, 1), -1.0))
    Gs = np.zeros((T, 1, G.shape[2]))
    gs = np.zeros((T, 1))
    gs[0, 0] = -M
    es = np.full((T, 1), _PAD_RHS)
    es[0, 0] = 0.0
    rows.add(Gs, es, g=gs)


def _coupling_rows(rows: _Rows, G: np.ndarray, form: str | None, cap, M, fs: float):
    """The rows that tie ``V_t`` (``G``, (T, 1, nq), stored columns) to the global scalar or to
    the cap.

    ``form`` is ``None`` (stage 1: ``V_t <= S``), ``"weighted"`` (the same rows, ``S`` weighed
    by ``M``), ``"soft"`` or ``"hard"`` (see the builders). Returns ``(c_glob, objective_scale)``.

    The rows are not normalised (e.g. by ``1 + w``): the interior-point method measures its
    primal residual in the rows' own units, and a residual ``r`` of a row divided by ``1 + w``
    is a violation ``(1 + w) r`` of ``V_t <= S``, which at ``w = 500`` spoils ``V`` at the
    gap tolerance.
    """
    T = G.shape[0]
    if form is None:
        rows.add(G, np.zeros((T, 1)), g=np.full((T, 1), -1.0))
        return 1.0, fs
    if form == "hard":
        rows.add(G, np.full((T, 1), cap / fs))
        return None, fs * T
    if form == "soft":
        _soft_cap_rows(rows, G, cap / fs, M)
    else:
        rows.add(G, np.zeros((T, 1)), g=np.full((T, 1), -1.0))
    return float(M), fs * T


def _stage2_form(stage: int, stage2: str, cap_penalty: float | None) -> str | None:
    if stage == 1:
        return None
    if stage2 not in ("weighted", "soft", "hard"):
        raise ValueError(f"stage2 must be 'weighted', 'soft' or 'hard', got {stage2!r}")
    return "hard" if cap_penalty is None else stage2


def _check_stage(stage: int, cap: float | None, form: str | None = None) -> None:
    if stage not in (1, 2):
        raise ValueError(f"stage must be 1 or 2, got {stage}")
    if stage == 2 and form == "weighted" and cap is None:
        return  # the weighted form does not use the cap (it is only checked afterwards)
    if stage == 2 and (cap is None or not np.isfinite(cap)):
        raise ValueError("stage 2 needs a finite cap (the stage-1 optimum) [N]")


def build_penalty_trajectory(
    problem: AllocationProblem,
    w: float,
    stage: int = 1,
    cap: float | None = None,
    cap_penalty: float | None = Settings.stage2_penalty,
    stage2: str = "weighted",
) -> StagedLP:
    r"""Penalty form over the whole trajectory (docs/conventions.md), as a :class:`StagedLP`.

    Stage 1: :math:`\min S` s.t. :math:`-h_t \le \tau_{tk} \le h_t`,
    :math:`-u_t \le \tau_{tk} - \tau_{t-1,k} \le u_t` (``t >= 1``), :math:`h_t + w u_t \le S`.
    Stage 2: :math:`\min \sum_t (h_t + w u_t)` s.t. the same rows with ``S`` replaced by
    ``cap``. Problem limits (``lower``, ``upper``, ``max_mutation``) are added as rows.

    The stage-2 cap is imposed as an *exact penalty* (unless ``cap_penalty is None``): a
    global slack :math:`\sigma \ge 0` (the LP's ``s``) with rows
    :math:`h_t + w u_t - \sigma \le cap` and objective
    :math:`\frac1T \sum_t (h_t + w u_t) + M \sigma`, ``M = cap_penalty`` (per unit of the
    mean). A hard cap ``cap = V1 (1 + 1e-8)`` leaves a feasible set of relative thickness
    ``1e-8`` around the stage-1 optimum, which strangles an interior-point method; with the
    penalty the set has an interior and, once ``M`` exceeds the cap's multiplier,
    :math:`\sigma = 0` at the optimum (the solver checks and raises ``M`` if not), so the
    optimum is the same. Its dual bound is a valid lower bound on the hard-cap stage 2.

    ``stage2="weighted"`` (the default) goes one step further and drops the cap: stage 2
    keeps the stage-1 rows, ``S`` free, and minimises :math:`M S + \frac1T\sum_t V_t`. By the
    exact-penalty theorem for linear programs, once ``M`` exceeds the multiplier of the cap in
    the hard-cap stage 2, every minimiser has ``S = S*`` and minimises :math:`\sum_t V_t` on the
    stage-1 optimal face; unlike a cap at ``S*(1 + 1e-8)`` (hard, or soft with
    :math:`\sigma \ge 0`) the optimum is not pinned against a sliver of the feasible set, so an
    interior-point method converges about as fast as in stage 1 (a capped stage 2 may not
    converge at all; ``docs/methods.md``). The caller checks ``S`` against the
    stage-1 value and raises ``M`` if needed; a dual bound ``d`` of this LP bounds the hard-cap
    stage 2 by ``T (d - M cap)`` (scaled units).

    Parameters
    ----------
    problem : AllocationProblem
    w : float >= 0 [-]
        Mutation weight. With ``w = 0`` the variables ``u_t`` are omitted (``p = m + 1``).
    stage : {1, 2}
    cap : float [N]
        Stage 2 only: the bound on every ``V_t`` (e.g. stage-1 ``V`` times ``1 + 1e-8``).
        Not used by the LP of the ``"weighted"`` form (may be ``None``): the caller checks
        the solution against it.
    cap_penalty : float or None
        Stage 2 only: ``M`` (weight of ``S`` for ``"weighted"``, of the cap slack for
        ``"soft"``); ``None`` means a hard cap.
    stage2 : {"weighted", "soft", "hard"}
        Stage-2 form (see above); ``cap_penalty=None`` forces ``"hard"``.

    Returns
    -------
    StagedLP
        ``y_t = (x_t, h_t[, u_t])`` in scaled units; stage 1 has the global ``s = S``,
        stage 2 ``s = sigma`` (scaled force units; ``~0`` at the optimum). The objective is
        ``S`` [N] (stage 1) or ``sum_t V_t (+ T M sigma)`` [N] (stage 2) after
        multiplication by ``objective_scale``.
    """
    if not np.isfinite(w) or w < 0:
        raise ValueError(f"w must be finite and >= 0, got {w}")
    _check_stage(stage, cap, _stage2_form(stage, stage2, cap_penalty))
    c2, C1, fs = _scaled_split(problem)
    T, n, m = C1.shape
    has_u = w > 0
    h_col, u_col = m, (m + 1 if has_u else None)
    p = m + 2 if has_u else m + 1
    nq, hq, uq = p - m, 0, 1  # stored columns (h_t, u_t) and their indices there
    rows = _Rows(T, nq)
    _force_rows(rows, c2, C1, nq, hq)
    if has_u:
        _difference_rows(rows, c2, C1, nq, None, uq)
        # u_0 has no difference rows: keep it >= 0 (it is bounded above by the V_0 row)
        G = np.zeros((T, 1, nq))
        G[0, 0, uq] = -1.0
        e = np.full((T, 1), _PAD_RHS)
        e[0] = 0.0
        rows.add(G, e)
    mb = _mutation_bound(problem, None, fs)
    if mb is not None:
        _difference_rows(rows, c2, C1, nq, mb, None)
    _bound_rows(rows, problem, c2, C1, nq, fs)
    # the coupling row h_t + w u_t <= S (or cap)
    G = np.zeros((T, 1, nq))
    G[:, 0, hq] = 1.0
    if has_u:
        G[:, 0, uq] = w
    c = np.zeros((T, p))
    form = _stage2_form(stage, stage2, cap_penalty)
    if stage == 2:
        c[:, h_col] = 1.0 / T
        if has_u:
            c[:, u_col] = w / T
    c_glob, obj_scale = _coupling_rows(rows, G, form, cap, cap_penalty, fs)
    Gq, Fq, g, e, legs, roles = rows.stack(C1)
    info = TrajectoryForm("penalty", stage, form, float(w), None, cap, h_col, u_col, roles)
    return StagedLP(Gq, Fq, g, e, c, c_glob, obj_scale, fs, m, info, legs)


def build_constrained_trajectory(
    problem: AllocationProblem,
    K: float,
    stage: int = 1,
    cap: float | None = None,
    cap_penalty: float | None = Settings.stage2_penalty,
    stage2: str = "weighted",
) -> StagedLP:
    r"""Mutation-constrained form over the whole trajectory, as a :class:`StagedLP`.

    Stage 1: :math:`\min S` s.t. :math:`-h_t \le \tau_{tk} \le h_t`, :math:`h_t \le S`,
    :math:`|\tau_{tk} - \tau_{t-1,k}| \le K` (``t >= 1``; combined with
    ``problem.max_mutation`` by the minimum). Stage 2: :math:`\min \sum_t h_t` with
    :math:`h_t \le` ``cap``, imposed as an exact penalty like in
    :func:`build_penalty_trajectory` (rows :math:`h_t - \sigma \le cap`, objective
    :math:`\frac1T\sum_t h_t + M\sigma`, :math:`\sigma \ge 0`) unless ``cap_penalty`` is
    ``None``.

    Parameters
    ----------
    problem : AllocationProblem
    K : float > 0 [N]
        Mutation bound (``inf`` allowed: then only ``problem.max_mutation`` applies).
    stage : {1, 2}
    cap : float [N]
        Stage 2 only: the bound on every ``H_t``.
    cap_penalty : float or None
        Stage 2 only: exact-penalty weight of the cap slack (``None``: hard cap).

    Returns
    -------
    StagedLP
        ``y_t = (x_t, h_t)`` in scaled units; stage 1 has the global ``s = S = H``, stage 2
        ``s = sigma``.
    """
    if not K > 0:
        raise ValueError(f"K must be > 0, got {K}")
    _check_stage(stage, cap, _stage2_form(stage, stage2, cap_penalty))
    c2, C1, fs = _scaled_split(problem)
    T, n, m = C1.shape
    p, h_col = m + 1, m
    rows = _Rows(T, 1)
    _force_rows(rows, c2, C1, 1, 0)
    mb = _mutation_bound(problem, None if np.isinf(K) else K, fs)
    if mb is not None:
        _difference_rows(rows, c2, C1, 1, mb, None)
    _bound_rows(rows, problem, c2, C1, 1, fs)
    G = np.zeros((T, 1, 1))
    G[:, 0, 0] = 1.0
    c = np.zeros((T, p))
    form = _stage2_form(stage, stage2, cap_penalty)
    if stage == 2:
        c[:, h_col] = 1.0 / T
    c_glob, obj_scale = _coupling_rows(rows, G, form, cap, cap_penalty, fs)
    Gq, Fq, g, e, legs, roles = rows.stack(C1)
    info = TrajectoryForm("constrained", stage, form, 0.0, float(K), cap, h_col, None, roles)
    return StagedLP(Gq, Fq, g, e, c, c_glob, obj_scale, fs, m, info, legs)


