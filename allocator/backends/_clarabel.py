"""Clarabel (interior point) on the sparse LP, called directly."""

from __future__ import annotations

import time

import clarabel
import numpy as np
import scipy.sparse as sp

from ..errors import SolverError
from ..result import Status
from .raw import RawSolution

_STATUS = {
    "Solved": Status.OPTIMAL,
    "AlmostSolved": Status.INACCURATE,
    "PrimalInfeasible": Status.INFEASIBLE,
    "AlmostPrimalInfeasible": Status.INFEASIBLE,
    "DualInfeasible": Status.UNBOUNDED,
    "AlmostDualInfeasible": Status.UNBOUNDED,
    "MaxIterations": Status.MAX_ITER,
    "MaxTime": Status.MAX_ITER,
}


def solve_clarabel(lp, tol: float = 1e-9) -> RawSolution:
    r"""Solve with Clarabel: rows stacked as :math:`[A_{eq}; A_{ub}] z + s = [b_{eq}; b_{ub}]`,
    :math:`s \in \{0\}^p \times \mathbb{R}_+^m`.

    Clarabel sometimes ends "AlmostSolved" at tight tolerances on these badly scaled LPs; the
    solve is then repeated once with the tolerance relaxed tenfold (the caller certifies the
    answer by its own gap check, so a looser solver tolerance cannot pass unnoticed).
    """
    raw = _solve_clarabel(lp, tol)
    if raw.native_status == "AlmostSolved" and tol < 1e-8:
        retry = _solve_clarabel(lp, tol * 10)
        return RawSolution(retry.x, retry.objective, retry.dual_objective, retry.status,
                           f"{retry.native_status} (tol {tol * 10:g} after AlmostSolved at "
                           f"{tol:g})", raw.iterations + retry.iterations,
                           raw.solve_time + retry.solve_time, "clarabel")
    return raw


def _solve_clarabel(lp, tol: float) -> RawSolution:
    A_ub, b_ub = lp.stacked_inequalities()
    blocks, rhs, cones = [], [], []
    if lp.A_eq is not None and lp.A_eq.shape[0]:
        blocks.append(lp.A_eq)
        rhs.append(lp.b_eq)
        cones.append(clarabel.ZeroConeT(lp.A_eq.shape[0]))
    if A_ub.shape[0]:
        blocks.append(A_ub)
        rhs.append(b_ub)
        cones.append(clarabel.NonnegativeConeT(A_ub.shape[0]))
    A = sp.vstack(blocks, format="csc")
    N = lp.n_variables
    st = clarabel.DefaultSettings()
    st.verbose = False
    st.tol_gap_abs = tol
    st.tol_gap_rel = tol
    st.tol_feas = tol
    st.max_iter = 500
    t0 = time.perf_counter()
    try:
        solver = clarabel.DefaultSolver(sp.csc_matrix((N, N)), np.asarray(lp.c, float), A,
                                        np.concatenate(rhs), cones, st)
        sol = solver.solve()
    except Exception as err:  # Clarabel raises plain exceptions on bad data
        raise SolverError("clarabel", f"failed: {err}") from err
    elapsed = time.perf_counter() - t0
    name = str(sol.status).split(".")[-1]
    status = _STATUS.get(name, Status.ERROR)
    x = np.asarray(sol.x) if status in (Status.OPTIMAL, Status.INACCURATE) else None
    return RawSolution(x, float(sol.obj_val), float(sol.obj_val_dual), status, name,
                       int(sol.iterations), elapsed, "clarabel")
