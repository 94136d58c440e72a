r"""The general family behind every method, through cvxpy (LP, SOCP or QP).

Per sample, with :math:`\Delta\tau_t = \tau_t - \tau_{t-1}` (none at the first sample),

.. math::
    V_t = \phi(\tau_t) + w\,\psi(\Delta\tau_t), \qquad
    \phi, \psi \in \{\|\cdot\|_\infty,\ \|\cdot\|_2,\ \|\cdot\|_2^2\},

aggregated over the trajectory by ``max`` (:math:`\max_t V_t`) or ``sum``
(:math:`\sum_t V_t`), subject to :math:`J_t\tau_t = b_t` and the problem's bounds.

* ``force_norm="sq2", mutation_norm="sq2", aggregate="sum"`` is a QP; with ``w = 0`` it is
  separable and reproduces least norm (Moore--Penrose) exactly.
* ``force_norm="inf", aggregate="sum"`` with ``w = 0`` is the per-sample min-max (an LP).
* ``force_norm="inf", mutation_norm="inf", aggregate="max"`` is the penalty trajectory LP.

The ``sq2``/``sum`` QP can also be solved without cvxpy (``solver="osqp"`` or any qpsolvers
backend) on matrices assembled directly.
"""

from __future__ import annotations

import time

import numpy as np
import scipy.sparse as sp

from ..errors import InfeasibleError, InvalidProblemError, NotOptimalError, SolverError
from ..result import Allocation, Certificate, Status

__all__ = ["solve_family", "family_value", "NORMS", "AGGREGATES"]

NORMS = ("inf", "2", "sq2")
AGGREGATES = ("max", "sum")


def family_value(F: np.ndarray, w: float, force_norm: str, mutation_norm: str,
                 aggregate: str) -> float:
    """The family objective evaluated on forces ``F`` (T, n) [N or N²]."""
    def norm(X, kind):
        if kind == "inf":
            return np.abs(X).max(axis=1)
        if kind == "2":
            return np.linalg.norm(X, axis=1)
        return (X**2).sum(axis=1)

    V = norm(F, force_norm)
    V[1:] += w * norm(np.diff(F, axis=0), mutation_norm)
    return float(V.max() if aggregate == "max" else V.sum())


def _block_diag_J(problem) -> sp.csr_matrix:
    T, _, n = problem.J.shape
    ti, ri, ki = np.meshgrid(np.arange(T), np.arange(6), np.arange(n), indexing="ij")
    return sp.coo_matrix((problem.J.reshape(-1), ((ti * 6 + ri).ravel(), (ti * n + ki).ravel())),
                         shape=(6 * T, T * n)).tocsr()


def _difference(T: int, n: int) -> sp.csr_matrix:
    """``D`` with ``D vec(tau) = vec(tau_t - tau_(t-1))``, ``((T-1) n, T n)``."""
    m = (T - 1) * n
    rows = np.arange(m)
    return sp.coo_matrix((np.concatenate([np.ones(m), -np.ones(m)]),
                          (np.concatenate([rows, rows]), np.concatenate([rows + n, rows]))),
                         shape=(m, T * n)).tocsr()


def solve_family(problem, w: float = 0.0, solver: str | None = None,
                 force_norm: str = "inf", mutation_norm: str = "inf", aggregate: str = "max",
                 gap_tol: float = 1e-7) -> Allocation:
    """Solve one member of the family over the whole trajectory.

    Parameters
    ----------
    problem : AllocationProblem
    w : float >= 0
    solver : str, optional
        cvxpy solver name (``"CLARABEL"``, ``"OSQP"``, ``"HIGHS"``, ...); for the QP member
        also ``"osqp"``/``"clarabel"``/``"daqp"``... through qpsolvers (lower case).
    force_norm, mutation_norm : {"inf", "2", "sq2"}
    aggregate : {"max", "sum"}
    """
    if force_norm not in NORMS:
        raise InvalidProblemError("force_norm", f"one of {NORMS}, got {force_norm!r}")
    if mutation_norm not in NORMS:
        raise InvalidProblemError("mutation_norm", f"one of {NORMS}, got {mutation_norm!r}")
    if aggregate not in AGGREGATES:
        raise InvalidProblemError("aggregate", f"one of {AGGREGATES}, got {aggregate!r}")
    qp = force_norm == "sq2" and mutation_norm == "sq2" and aggregate == "sum"
    if solver is not None and solver.islower() and qp:
        return _solve_qp(problem, w, solver, gap_tol)
    return _solve_cvxpy(problem, w, solver or "CLARABEL", force_norm, mutation_norm, aggregate,
                        gap_tol)


def _bounds_rows(problem):
    T, n = problem.n_samples, problem.n_forces
    lo = None if problem.lower is None else problem.lower.reshape(-1)
    hi = None if problem.upper is None else problem.upper.reshape(-1)
    mm = None if problem.max_mutation is None else problem.max_mutation[1:].reshape(-1)
    return lo, hi, mm, T, n


def _finish(problem, F, w, solver, force_norm, mutation_norm, aggregate, bound, t_solve,
            t_build, gap_tol, info, source=None) -> Allocation:
    from ..exact import verify

    verify(problem, F, solver, gap_tol)
    obj = family_value(F, w, force_norm, mutation_norm, aggregate)
    fs = problem.force_scale
    unit = fs**2 if "sq2" in (force_norm, mutation_norm) else fs
    gap = (obj - bound) / max(abs(obj), unit * 1e-6)
    # an interior-point optimum is accurate to the solver tolerance only: accept a gap of
    # the order of gap_tol (relative), report it
    if gap > gap_tol * 10:
        raise NotOptimalError(solver, f"relative gap {gap:.2e} (objective {obj:.10g}, bound "
                              f"{bound:.10g})")
    cert = Certificate(obj, float(bound), max(float(gap), 0.0), source or f"{solver} dual")
    info = {**info, "force_norm": force_norm, "mutation_norm": mutation_norm,
            "aggregate": aggregate}
    return Allocation(F, "family", solver, Status.OPTIMAL, w, "trajectory", obj, cert, t_solve,
                      t_build, info)


def _solve_cvxpy(problem, w, solver, force_norm, mutation_norm, aggregate, gap_tol):
    import cvxpy as cp

    t0 = time.perf_counter()
    fs = problem.force_scale
    lo, hi, mm, T, n = _bounds_rows(problem)
    tau = cp.Variable((T, n))
    x = cp.vec(tau, order="C")
    cons = [_block_diag_J(problem) @ x == problem.b.reshape(-1) / fs]
    if lo is not None:
        fin = np.isfinite(lo)
        cons.append(x[np.flatnonzero(fin)] >= lo[fin] / fs)
    if hi is not None:
        fin = np.isfinite(hi)
        cons.append(x[np.flatnonzero(fin)] <= hi[fin] / fs)
    dtau = tau[1:] - tau[:-1] if T > 1 else None
    if mm is not None and dtau is not None:
        fin = np.isfinite(mm)
        dv = cp.vec(dtau, order="C")
        cons += [dv[np.flatnonzero(fin)] <= mm[fin] / fs, -dv[np.flatnonzero(fin)] <= mm[fin] / fs]

    def norm(X, kind):
        if kind == "inf":
            return cp.max(cp.abs(X), axis=1)
        if kind == "2":
            return cp.norm(X, 2, axis=1)
        return cp.sum(cp.square(X), axis=1)

    V = norm(tau, force_norm)
    if dtau is not None and w > 0:
        V = cp.hstack([V[:1], V[1:] + w * norm(dtau, mutation_norm)])
    obj = cp.max(V) if aggregate == "max" else cp.sum(V)
    prob = cp.Problem(cp.Minimize(obj), cons)
    t_build = time.perf_counter() - t0
    t1 = time.perf_counter()
    raw_dual, status = _solve_cvxpy_raw(prob, solver)
    t_solve = time.perf_counter() - t1
    if status in ("infeasible", "infeasible_inaccurate"):
        raise InfeasibleError(f"{solver}: the family problem is infeasible (bounds or mutation "
                              "bound)")
    if status != "optimal":
        raise NotOptimalError(solver, f"cvxpy status {status}", status)
    F = np.asarray(tau.value) * fs
    source = f"{solver} dual"
    if raw_dual is None:  # this backend exposes no dual objective: ask Clarabel for the bound
        raw_dual, _ = _solve_cvxpy_raw(cp.Problem(prob.objective, prob.constraints), "CLARABEL")
        source = "CLARABEL dual (second backend)"
        if raw_dual is None:
            raise NotOptimalError(solver, "no dual bound available (Clarabel failed)")
    sq = "sq2" in (force_norm, mutation_norm)
    bound = raw_dual * (fs**2 if sq else fs)
    return _finish(problem, F, w, solver, force_norm, mutation_norm, aggregate, bound, t_solve,
                   t_build, gap_tol, {"cvxpy_status": status}, source)


def _solve_cvxpy_raw(prob, solver: str):
    """Solve a cvxpy problem and return ``(dual objective or None, status)``.

    With Clarabel the problem is compiled by cvxpy and solved through the chain so that the
    raw solution (with ``obj_val_dual``) is kept; cvxpy's constant offset is carried over.
    """
    import cvxpy as cp

    solver = solver.upper()
    if solver != "CLARABEL":
        opts = {"OSQP": {"eps_abs": 1e-10, "eps_rel": 1e-10, "max_iter": 200000,
                         "polishing": True}}.get(solver, {})
        try:
            prob.solve(solver=solver, **opts)
        except cp.error.SolverError as err:
            raise SolverError(solver, f"cvxpy: {err}") from err
        return None, prob.status
    data, chain, inverse = prob.get_problem_data(cp.CLARABEL)
    opts = {"tol_gap_abs": 1e-9, "tol_gap_rel": 1e-9, "tol_feas": 1e-9, "max_iter": 500}
    try:
        raw = chain.solver.solve_via_data(data, False, False, opts)
    except Exception as err:
        raise SolverError("CLARABEL", f"failed: {err}") from err
    for inv in inverse:  # cvxpy's Clarabel inverter reads the options it was called with
        if hasattr(inv, "solver_options") and inv.solver_options is None:
            inv.solver_options = {}
    prob.unpack_results(raw, chain, inverse)
    if prob.status != "optimal":
        return None, prob.status
    offset = prob.value - raw.obj_val
    return float(raw.obj_val_dual + offset), prob.status


def _solve_qp(problem, w, solver, gap_tol):
    r"""The ``sq2``/``sum`` member on directly assembled matrices:
    :math:`\min \tfrac12 x^\top P x` with :math:`P = 2(I + w D^\top D)`,
    :math:`\mathrm{blkdiag}(J_t) x = b`, bounds."""
    import qpsolvers

    t0 = time.perf_counter()
    fs = problem.force_scale
    lo, hi, mm, T, n = _bounds_rows(problem)
    N = T * n
    P = sp.identity(N, format="csc")
    G = h = None
    if T > 1:
        D = _difference(T, n)
        P = P + w * (D.T @ D)
        if mm is not None:
            fin = np.isfinite(mm)
            G = sp.vstack([D[fin], -D[fin]]).tocsc()
            h = np.concatenate([mm[fin], mm[fin]]) / fs
    P = (2.0 * P).tocsc()
    A = _block_diag_J(problem).tocsc()
    beq = problem.b.reshape(-1) / fs
    lb = None if lo is None else lo / fs
    ub = None if hi is None else hi / fs
    t_build = time.perf_counter() - t0
    t1 = time.perf_counter()
    kw = {"eps_abs": 1e-10, "eps_rel": 1e-10, "max_iter": 400000, "polishing": True} \
        if solver == "osqp" else {}
    try:
        sol = qpsolvers.solve_problem(qpsolvers.Problem(P, np.zeros(N), G, h, A, beq, lb, ub),
                                      solver=solver, **kw)
    except Exception as err:
        raise SolverError(solver, f"qpsolvers: {err}") from err
    t_solve = time.perf_counter() - t1
    if not sol.found or sol.x is None:
        raise NotOptimalError(solver, "no solution found (infeasible or not converged)")
    x = sol.x
    # dual bound from the Lagrangian dual: g(y) = min_x 1/2 x'Px + y'(Ax - b) + ...
    def dual(v, size):
        return np.zeros(size) if v is None or np.size(v) != size else np.asarray(v)

    y = dual(sol.y, A.shape[0])
    zb = dual(sol.z_box, N)
    z = dual(sol.z, 0 if G is None else G.shape[0])
    grad_lin = A.T @ y + zb + (G.T @ z if G is not None else 0.0)
    # min_x 1/2 x'Px + grad_lin'x - (...) -> x* solves P x = -grad_lin
    from scipy.sparse.linalg import spsolve

    xs = spsolve(P.tocsc(), -grad_lin)
    bnd_terms = -y @ beq
    if G is not None:
        bnd_terms -= z @ h
    if lb is not None or ub is not None:
        lbv = np.where(np.isfinite(lb), lb, 0.0) if lb is not None else np.zeros(N)
        ubv = np.where(np.isfinite(ub), ub, 0.0) if ub is not None else np.zeros(N)
        bnd_terms -= zb.clip(min=0) @ ubv - (-zb).clip(min=0) @ lbv
    dual = 0.5 * xs @ (P @ xs) + grad_lin @ xs + bnd_terms
    F = x.reshape(T, n) * fs
    return _finish(problem, F, w, solver, "sq2", "sq2", "sum", dual * fs**2, t_solve, t_build,
                   gap_tol, {"qpsolvers": solver})
