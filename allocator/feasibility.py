"""Least violation of the force bounds, sample by sample (for infeasibility reports)."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from .errors import SolverError

__all__ = ["least_bound_violation"]


def least_bound_violation(problem) -> np.ndarray:
    r"""For every sample, :math:`\min \delta` s.t. :math:`J_t\tau = b_t`,
    :math:`\ell - \delta \le \tau \le v + \delta`, :math:`\delta \ge 0`.

    Solved as one separable LP (sum of the per-sample deltas) with HiGHS.
    Returns ``(T,)`` [N]; zero where the bounds are feasible.
    """
    from scipy.optimize import linprog

    T, _, n = problem.J.shape
    fs = problem.force_scale
    lo = np.full((T, n), -np.inf) if problem.lower is None else problem.lower / fs
    hi = np.full((T, n), np.inf) if problem.upper is None else problem.upper / fs
    N = T * n + T
    # equality blocks
    ti, ri, ki = np.meshgrid(np.arange(T), np.arange(6), np.arange(n), indexing="ij")
    A_eq = sp.coo_matrix((problem.J.reshape(-1), ((ti * 6 + ri).ravel(), (ti * n + ki).ravel())),
                         shape=(6 * T, N)).tocsc()
    rows_i, rows_j, vals, rhs = [], [], [], []
    r0 = 0
    for side, bound in ((1.0, hi), (-1.0, lo)):
        t, k = np.nonzero(np.isfinite(bound))
        cnt = t.size
        idx = np.arange(r0, r0 + cnt)
        rows_i += [idx, idx]
        rows_j += [t * n + k, T * n + t]
        vals += [np.full(cnt, side), np.full(cnt, -1.0)]
        rhs.append(side * bound[t, k])
        r0 += cnt
    A_ub = sp.coo_matrix((np.concatenate(vals), (np.concatenate(rows_i),
                                                  np.concatenate(rows_j))), shape=(r0, N)).tocsc()
    c = np.concatenate([np.zeros(T * n), np.ones(T)])
    bounds = [(None, None)] * (T * n) + [(0, None)] * T
    res = linprog(c, A_ub=A_ub, b_ub=np.concatenate(rhs), A_eq=A_eq,
                  b_eq=problem.b.reshape(-1) / fs, bounds=bounds, method="highs")
    if res.status != 0:
        raise SolverError("highs", f"bound-violation LP failed: {res.message}", res.status)
    return res.x[T * n :] * fs
