"""Solve a member of the cvxpy family and certify it (see :mod:`allocator.formulations.family`).

Any member goes through cvxpy (Clarabel by default, with its dual objective kept as the bound);
the ``sq2``/``sum`` QP can also go through qpsolvers (``solver="osqp"``, ``"clarabel"``, ...:
lower-case names) on directly assembled matrices, with a Lagrangian dual bound.
"""

from __future__ import annotations

import logging
import time
import warnings
from contextlib import contextmanager

import numpy as np

from .errors import InfeasibleError, InvalidProblemError, NotOptimalError, SolverError
from .formulations.family import (
    build_family_cvxpy,
    build_family_qp,
    check_family,
    family_value,
    is_qp,
)
from .result import Allocation, Certificate, Status
from .settings import Settings
from .verification import verify

__all__ = ["solve_family", "family_solvers", "check_solver"]

_log = logging.getLogger(__name__)


def solve_family(problem, w: float = 0.0, solver: str | None = None,
                 force_norm: str = "inf", mutation_norm: str = "inf", aggregate: str = "max",
                 settings: Settings | None = None) -> Allocation:
    """Solve one member of the family over the whole trajectory.

    Parameters
    ----------
    problem : AllocationProblem
    w : float >= 0
    solver : str, optional
        cvxpy solver name (``"CLARABEL"``, the default, ``"OSQP"``, ``"HIGHS"``, ...; any
        case); for the QP member a lower-case name goes through qpsolvers (``"osqp"``,
        ``"clarabel"``, ``"daqp"``, ...). :func:`family_solvers` lists them; another name
        raises :class:`~allocator.errors.InvalidProblemError`.
    force_norm, mutation_norm : {"inf", "2", "sq2"}
    aggregate : {"max", "sum"}
    settings : Settings, optional
        ``gap_tol`` is the accepted residual; the accepted gap is ``10 gap_tol`` (an
        interior-point optimum is accurate to its tolerance only).

    Warnings of the solver libraries are logged (``logging``, INFO), not shown.

    Raises
    ------
    InfeasibleError
        The solver reports the member infeasible (naming the first sample when the bounds
        alone fail).
    """
    settings = Settings() if settings is None else settings
    check_family(force_norm, mutation_norm, aggregate)
    qp = is_qp(force_norm, mutation_norm, aggregate)
    route = "cvxpy" if solver is None else check_solver(solver, qp)
    if route == "qpsolvers":
        return _solve_qp(problem, w, solver, settings.gap_tol)
    return _solve_cvxpy(problem, w, (solver or "CLARABEL").upper(), force_norm, mutation_norm,
                        aggregate, settings.gap_tol)


def family_solvers(qp: bool) -> tuple[str, ...]:
    """Solver names :func:`solve_family` accepts: the installed cvxpy solvers (upper case,
    any case accepted) and, for the ``sq2``/``sum`` QP, the qpsolvers ones (lower case)."""
    import cvxpy as cp

    names = list(cp.installed_solvers())
    if qp:
        import qpsolvers

        names += list(qpsolvers.available_solvers)
    return tuple(names)


def check_solver(solver, qp: bool) -> str:
    """``"qpsolvers"`` or ``"cvxpy"``: where ``solver`` goes; raises
    :class:`InvalidProblemError` listing the valid names if it is none of them."""
    import cvxpy as cp

    if isinstance(solver, str):
        if qp and solver.islower():
            import qpsolvers

            if solver in qpsolvers.available_solvers:
                return "qpsolvers"
        if solver.upper() in cp.installed_solvers():
            return "cvxpy"
    raise InvalidProblemError("solver", f"unknown solver {solver!r}; one of "
                              f"{', '.join(family_solvers(qp))}")


@contextmanager
def _solver_warnings(solver: str):
    """Collect the warnings a solver library emits and log them (``logging``, INFO), so they
    do not reach the terminal; yields the list of caught warnings."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        yield caught
    for item in caught:
        _log.info("%s: %s: %s", solver, item.category.__name__, item.message)


def _reports_infeasible(*texts) -> bool:
    """Whether a solver's status or warnings say the problem is (primal) infeasible."""
    text = " ".join(str(t) for t in texts).lower().replace("_", " ")
    return "primal infeasible" in text or "primalinfeasible" in text


def _infeasible(problem, solver: str) -> InfeasibleError:
    """The error of an infeasible member: the first infeasible sample if the bounds alone
    fail, else the per-leg mutation bound."""
    problem.check_bounds()
    return InfeasibleError(f"{solver}: infeasible: the force bounds hold at every sample alone "
                           f"but not together with the per-leg mutation bound")


def _finish(problem, F, w, solver, force_norm, mutation_norm, aggregate, bound, t_solve,
            t_build, gap_tol, info, source=None) -> Allocation:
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
    fam = build_family_cvxpy(problem, w, force_norm, mutation_norm, aggregate)
    prob, fs = fam.problem, fam.scale
    t_build = time.perf_counter() - t0
    t1 = time.perf_counter()
    raw_dual, status = _solve_cvxpy_raw(prob, solver)
    t_solve = time.perf_counter() - t1
    if status in ("infeasible", "infeasible_inaccurate"):
        raise _infeasible(problem, solver)
    if status != "optimal":
        raise NotOptimalError(solver, f"cvxpy status {status}", status)
    F = np.asarray(fam.tau.value) * fs
    source = f"{solver} dual"
    if raw_dual is None:  # this backend exposes no dual objective: ask Clarabel for the bound
        raw_dual, _ = _solve_cvxpy_raw(cp.Problem(prob.objective, prob.constraints), "CLARABEL")
        source = "CLARABEL dual (second backend)"
        if raw_dual is None:
            raise NotOptimalError(solver, "no dual bound available (Clarabel failed)")
    bound = raw_dual * (fs**2 if fam.squared else fs)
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
            with _solver_warnings(solver):
                prob.solve(solver=solver, **opts)
        except cp.error.SolverError as err:
            raise SolverError(solver, f"cvxpy: {err}") from err
        return None, prob.status
    data, chain, inverse = prob.get_problem_data(cp.CLARABEL)
    opts = {"tol_gap_abs": 1e-9, "tol_gap_rel": 1e-9, "tol_feas": 1e-9, "max_iter": 500}
    try:
        with _solver_warnings("CLARABEL"):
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
    r"""The ``sq2``/``sum`` member through qpsolvers, with the Lagrangian dual bound
    :math:`g(y, z) = \min_x \tfrac12 x^\top P x + y^\top(Ax - b) + \dots`."""
    import qpsolvers
    from scipy.sparse.linalg import spsolve

    t0 = time.perf_counter()
    qp = build_family_qp(problem, w)
    P, G, h, A, beq, lb, ub = qp.P, qp.G, qp.h, qp.A, qp.b, qp.lb, qp.ub
    (T, n), fs = qp.shape, qp.scale
    N = T * n
    t_build = time.perf_counter() - t0
    t1 = time.perf_counter()
    kw = {"eps_abs": 1e-10, "eps_rel": 1e-10, "max_iter": 400000, "polishing": True,
          "raise_error": False} if solver == "osqp" else {}
    try:
        with _solver_warnings(solver) as caught:
            sol = qpsolvers.solve_problem(
                qpsolvers.Problem(P, np.zeros(N), G, h, A, beq, lb, ub), solver=solver, **kw)
    except Exception as err:
        raise SolverError(solver, f"qpsolvers: {err}") from err
    t_solve = time.perf_counter() - t1
    if not sol.found or sol.x is None:
        if _reports_infeasible(sol.extras, *(c.message for c in caught)):
            raise _infeasible(problem, solver)
        raise NotOptimalError(solver, "no solution found (not converged)")
    x = sol.x

    def multiplier(v, size):
        return np.zeros(size) if v is None or np.size(v) != size else np.asarray(v)

    y = multiplier(sol.y, A.shape[0])
    zb = multiplier(sol.z_box, N)
    z = multiplier(sol.z, 0 if G is None else G.shape[0])
    grad_lin = A.T @ y + zb + (G.T @ z if G is not None else 0.0)
    # min_x 1/2 x'Px + grad_lin'x - (...) -> x* solves P x = -grad_lin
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
