"""HiGHS through highspy (interior point with crossover by default: vertex-exact)."""

from __future__ import annotations

import os
import sys
import time

import highspy
import numpy as np

from ..errors import SolverError
from ..result import Status
from .raw import RawSolution


def _new_highs():
    """A ``highspy.Highs`` instance without the banner its constructor prints on stdout
    (file descriptor 1 is pointed at ``os.devnull`` for the construction only)."""
    sys.stdout.flush()
    saved = os.dup(1)
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        h = highspy.Highs()
    finally:
        os.dup2(saved, 1)
        os.close(saved)
        os.close(devnull)
    return h


def solve_highs(lp, tol: float = 1e-9, method: str = "ipm") -> RawSolution:
    """Solve with HiGHS (``solver=ipm`` with crossover, or ``simplex``)."""
    A_ub, b_ub = (lp.A_ub, lp.b_ub) if lp.A_ub is not None else (None, None)
    import scipy.sparse as sp

    N = lp.n_variables
    rows, lo, hi = [], [], []
    if lp.A_eq is not None and lp.A_eq.shape[0]:
        rows.append(lp.A_eq)
        lo.append(lp.b_eq)
        hi.append(lp.b_eq)
    if A_ub is not None and A_ub.shape[0]:
        rows.append(A_ub)
        lo.append(np.full(A_ub.shape[0], -np.inf))
        hi.append(b_ub)
    A = sp.vstack(rows, format="csc") if rows else sp.csc_matrix((0, N))
    h = _new_highs()
    h.setOptionValue("output_flag", False)
    h.setOptionValue("solver", method)
    h.setOptionValue("primal_feasibility_tolerance", max(tol, 1e-10))
    h.setOptionValue("dual_feasibility_tolerance", max(tol, 1e-10))
    h.setOptionValue("ipm_optimality_tolerance", max(tol, 1e-12))
    inf = highspy.kHighsInf
    lb = np.full(N, -inf) if lp.lb is None else np.where(np.isfinite(lp.lb), lp.lb, -inf)
    ub = np.full(N, inf) if lp.ub is None else np.where(np.isfinite(lp.ub), lp.ub, inf)
    rlo = np.concatenate(lo) if lo else np.zeros(0)
    rhi = np.concatenate(hi) if hi else np.zeros(0)
    t0 = time.perf_counter()
    try:
        h.addVars(N, lb, ub)
        h.changeColsCost(N, np.arange(N, dtype=np.int32), np.asarray(lp.c, float))
        A = A.tocsr()
        h.addRows(A.shape[0], np.where(np.isfinite(rlo), rlo, -inf),
                  np.where(np.isfinite(rhi), rhi, inf), A.nnz,
                  A.indptr[:-1].astype(np.int32), A.indices.astype(np.int32), A.data)
        h.run()
    except Exception as err:
        raise SolverError("highs", f"failed: {err}") from err
    elapsed = time.perf_counter() - t0
    ms = h.getModelStatus()
    name = h.modelStatusToString(ms)
    K = highspy.HighsModelStatus
    if ms == K.kOptimal:
        status = Status.OPTIMAL
    elif ms == K.kInfeasible:
        status = Status.INFEASIBLE
    elif ms in (K.kUnbounded, K.kUnboundedOrInfeasible):
        status = Status.UNBOUNDED
    elif ms in (K.kIterationLimit, K.kTimeLimit):
        status = Status.MAX_ITER
    else:
        status = Status.ERROR
    info = h.getInfo()
    sol = h.getSolution()
    x = np.asarray(sol.col_value) if status == Status.OPTIMAL else None
    dual = None
    if status == Status.OPTIMAL:
        # dual objective: sum of row duals times the active side + reduced costs times bounds
        yr = np.asarray(sol.row_dual)
        yc = np.asarray(sol.col_dual)
        side = np.where(yr > 0, np.where(np.isfinite(rlo), rlo, 0.0),
                        np.where(np.isfinite(rhi), rhi, 0.0))
        cside = np.where(yc > 0, np.where(np.isfinite(lb) & (lb > -inf), lb, 0.0),
                         np.where(np.isfinite(ub) & (ub < inf), ub, 0.0))
        dual = float(yr @ side + yc @ cside)
    iters = int(getattr(info, "ipm_iteration_count", 0) + getattr(info, "simplex_iteration_count",
                                                                    0))
    return RawSolution(x, float(info.objective_function_value), dual, status, name, iters,
                       elapsed, "highs")
