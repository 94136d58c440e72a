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

This module builds the programs: :func:`build_family_cvxpy` (any member, as a cvxpy problem)
and :func:`build_family_qp` (the ``sq2``/``sum`` QP as plain matrices, for qpsolvers).
:mod:`allocator.family_solve` solves them and certifies the result.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from ..errors import InvalidProblemError

__all__ = ["NORMS", "AGGREGATES", "FamilyCvxpy", "FamilyQP", "build_family_cvxpy",
           "build_family_qp", "check_family", "family_value", "is_qp"]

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


def check_family(force_norm: str, mutation_norm: str, aggregate: str) -> None:
    """Raise :class:`InvalidProblemError` naming the first invalid option."""
    if force_norm not in NORMS:
        raise InvalidProblemError("force_norm", f"one of {NORMS}, got {force_norm!r}")
    if mutation_norm not in NORMS:
        raise InvalidProblemError("mutation_norm", f"one of {NORMS}, got {mutation_norm!r}")
    if aggregate not in AGGREGATES:
        raise InvalidProblemError("aggregate", f"one of {AGGREGATES}, got {aggregate!r}")


def is_qp(force_norm: str, mutation_norm: str, aggregate: str) -> bool:
    """Whether the member is the ``sq2``/``sum`` QP (least norm plus squared mutation)."""
    return force_norm == "sq2" and mutation_norm == "sq2" and aggregate == "sum"


def _bounds_rows(problem):
    T, n = problem.n_samples, problem.n_forces
    lo = None if problem.lower is None else problem.lower.reshape(-1)
    hi = None if problem.upper is None else problem.upper.reshape(-1)
    mm = None if problem.max_mutation is None else problem.max_mutation[1:].reshape(-1)
    return lo, hi, mm, T, n


@dataclass(frozen=True)
class FamilyCvxpy:
    """A family member as a cvxpy problem in scaled units (forces divided by ``scale``).

    Attributes
    ----------
    problem : cvxpy.Problem
    tau : cvxpy.Variable (T, n)
        Scaled forces.
    scale : float [N]
        Force scale; the objective is in ``scale`` (or ``scale**2`` for ``sq2`` norms).
    squared : bool
        Whether a norm is ``sq2`` (objective in N²).
    """

    problem: object
    tau: object
    scale: float
    squared: bool


def build_family_cvxpy(problem, w: float, force_norm: str, mutation_norm: str,
                       aggregate: str) -> FamilyCvxpy:
    """Build any member of the family over the whole trajectory as a cvxpy problem."""
    import cvxpy as cp

    check_family(force_norm, mutation_norm, aggregate)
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
    return FamilyCvxpy(cp.Problem(cp.Minimize(obj), cons), tau, fs,
                       "sq2" in (force_norm, mutation_norm))


@dataclass(frozen=True)
class FamilyQP:
    r"""The ``sq2``/``sum`` member as :math:`\min \tfrac12 x^\top P x` subject to
    :math:`G x \le h`, :math:`A x = b`, :math:`lb \le x \le ub` (scaled units, ``x = vec(tau)
    / scale``); ``None`` for an absent block. ``P = 2(I + w D^T D)``, ``D`` the sample
    difference, ``A = blkdiag(J_t)``."""

    P: sp.csc_matrix
    G: sp.csc_matrix | None
    h: np.ndarray | None
    A: sp.csc_matrix
    b: np.ndarray
    lb: np.ndarray | None
    ub: np.ndarray | None
    shape: tuple[int, int]
    scale: float


def build_family_qp(problem, w: float) -> FamilyQP:
    """Assemble the ``sq2``/``sum`` QP directly (no cvxpy)."""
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
    return FamilyQP(P, G, h, A, beq, lb, ub, (T, n), fs)
