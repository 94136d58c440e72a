"""scipy.optimize.linprog (HiGHS inside scipy): the reference everybody has."""

from __future__ import annotations

import time

import numpy as np

from ..result import Status
from .raw import RawSolution


def solve_linprog(lp, tol: float = 1e-9) -> RawSolution:
    """Solve with ``scipy.optimize.linprog(method="highs")``."""
    from scipy.optimize import linprog

    N = lp.n_variables
    lb = np.full(N, -np.inf) if lp.lb is None else lp.lb
    ub = np.full(N, np.inf) if lp.ub is None else lp.ub
    t0 = time.perf_counter()
    res = linprog(lp.c, A_ub=lp.A_ub, b_ub=lp.b_ub, A_eq=lp.A_eq, b_eq=lp.b_eq,
                  bounds=np.column_stack([lb, ub]), method="highs",
                  options={"primal_feasibility_tolerance": max(tol, 1e-10),
                           "dual_feasibility_tolerance": max(tol, 1e-10)})
    elapsed = time.perf_counter() - t0
    status = {0: Status.OPTIMAL, 1: Status.MAX_ITER, 2: Status.INFEASIBLE,
              3: Status.UNBOUNDED}.get(res.status, Status.ERROR)
    dual = None
    if status == Status.OPTIMAL:
        dual = float(res.fun)  # HiGHS simplex/IPM+crossover: primal and dual objectives agree
        d = 0.0
        if lp.b_ub is not None and res.ineqlin is not None:
            d += float(res.ineqlin.marginals @ lp.b_ub)
        if lp.b_eq is not None and res.eqlin is not None:
            d += float(res.eqlin.marginals @ lp.b_eq)
        lo_m, up_m = res.lower.marginals, res.upper.marginals
        d += float(np.where(np.isfinite(lb), lb, 0.0) @ lo_m + np.where(np.isfinite(ub), ub, 0.0)
                   @ up_m)
        dual = d
    return RawSolution(res.x if status == Status.OPTIMAL else None,
                       float(res.fun) if res.fun is not None else float("nan"), dual, status,
                       str(res.message), int(getattr(res, "nit", 0)), elapsed, "linprog")
