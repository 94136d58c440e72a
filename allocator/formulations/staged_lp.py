r"""The block-banded ("staged") LP type of the whole-trajectory solves.

.. math::
    \min_{y, s}\; \sum_t c_t^\top y_t + c_{glob}\, s \quad\text{s.t.}\quad
    G_t y_t + F_t y_{t-1} + g_t s \le e_t \quad (t = 0, \dots, T-1,\; F_0 = 0).

A sample couples only to its predecessor and to one optional global scalar ``s``. The builders
are in :mod:`allocator.formulations.trajectory_lps`; :mod:`allocator.formulations.staged`
gathers both with the maps from a solution back to forces and bounds.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from .program import LinearProgram

__all__ = ["LegStructure", "TrajectoryForm", "StagedLP", "ROLES", "PAD_RHS"]

PAD_RHS = 1.0  # right-hand side of an all-zero padding row (always satisfied)

ROLES = {"force": 1, "mutation": 2, "limit": 3, "mutation_limit": 4}
"""What the multiplier of a leg row weighs (``TrajectoryForm.roles``, one code per row; 0 for rows
without a leg): the force charged at ``H_t``, its change charged at ``U_t``, the force at its
bound, its change at the per-leg mutation bound (``K`` in the constrained form)."""


@dataclass(frozen=True)
class LegStructure:
    r"""Optional hint that every row touches the null-space coordinates through one leg.

    For every row ``i`` with ``leg[i] = k >= 0``:
    ``G[t, i, :m] = a[t, i] * basis[t, k]`` and ``F[t, i, :m] = b[t, i] * basis[t-1, k]``
    (``basis[t, k]`` is row ``k`` of :math:`C_{1,t}`); rows with ``leg[i] = -1`` have zero
    ``x`` parts (``a = b = 0``). Solvers use it to form :math:`A^\top D A` from
    :math:`C_{1,t}^\top \operatorname{diag}(d_t) C_{1,t}` products (``n`` instead of ``r`` rows).

    Attributes
    ----------
    basis : (T, n, m)
    leg : (r,) int
    a, b : (T, r)
    """

    basis: np.ndarray
    leg: np.ndarray
    a: np.ndarray
    b: np.ndarray


@dataclass(frozen=True)
class TrajectoryForm:
    """Which whole-trajectory LP a :class:`StagedLP` is (set by the builders).

    Attributes
    ----------
    kind : {"penalty", "constrained"}
    stage : {1, 2}
    stage2 : {"weighted", "soft", "hard"} or None
        Stage-2 form (``None`` in stage 1).
    w : float
        Mutation weight of the penalty form (0 for the constrained form).
    K : float or None [N]
        Mutation bound of the constrained form.
    cap : float or None [N]
        Stage-2 cap on every ``V_t`` (``None`` in stage 1 and the weighted stage 2).
    h_col, u_col : int, int or None
        Columns of ``y_t`` that hold the epigraph variables ``h_t`` and ``u_t``.
    roles : (r,) int
        What the multiplier of each row weighs (:data:`ROLES`).
    """

    kind: str
    stage: int
    stage2: str | None
    w: float
    K: float | None
    cap: float | None
    h_col: int
    u_col: int | None
    roles: np.ndarray = field(compare=False, repr=False)

    @property
    def exact_penalty(self) -> bool:
        """Whether the global scalar is an exact-penalty slack that vanishes at the optimum
        (the soft-cap stage 2)."""
        return self.stage2 == "soft"


@dataclass(frozen=True)
class StagedLP:
    r"""A block-banded LP :math:`\min \sum_t c_t^\top y_t + c_{glob} s` s.t.
    :math:`G_t y_t + F_t y_{t-1} + g_t s \le e_t`.

    The blocks ``G``, ``F`` are stored compactly: with a :class:`LegStructure` their first
    ``n_null`` columns (the null-space coordinates ``x_t``) are implied by it and only the other
    columns are kept (``Gq``, ``Fq``); without one, ``Gq``, ``Fq`` are the whole blocks. The full
    blocks are built on demand (properties ``G``, ``F``; ``T r p`` floats each).

    Attributes
    ----------
    Gq, Fq : (T, r, p - n_null) or (T, r, p)
        Stored columns of the row blocks on ``y_t`` and ``y_(t-1)`` (``Fq[0] = 0``):
        the last ``p - n_null`` with a leg structure, all ``p`` without. Dimensionless.
    g : (T, r)
        Column of the global scalar ``s`` (zeros when there is none).
    e : (T, r)
        Right-hand sides (scaled force units). All-zero padding rows have ``e = 1``.
    c : (T, p)
        Objective on ``y_t``.
    c_glob : float or None
        Objective on ``s``; ``None`` means the LP has no global scalar.
    objective_scale : float
        LP objective times this is the physical objective [N].
    force_scale : float
        Force unit of the scaled variables [N].
    n_null : int
        ``m``: the first ``m`` entries of ``y_t`` are the null-space coordinates ``x_t``.
    form : TrajectoryForm or None
        Which trajectory LP this is (set by the builders; ``None`` for a bare LP).
    legs : LegStructure or None
        The rows' ``x`` parts (see :class:`LegStructure`), set by the builders.
    """

    Gq: np.ndarray
    Fq: np.ndarray
    g: np.ndarray
    e: np.ndarray
    c: np.ndarray
    c_glob: float | None
    objective_scale: float = 1.0
    force_scale: float = 1.0
    n_null: int = 0
    form: TrajectoryForm | None = field(default=None, compare=False)
    legs: LegStructure | None = field(default=None, compare=False)

    def __post_init__(self):
        T, r, k = self.Gq.shape
        if self.Fq.shape != (T, r, k):
            raise ValueError(f"Fq must have shape {(T, r, k)}, got {self.Fq.shape}")
        p = self.n_vars
        for name, shape in (("g", (T, r)), ("e", (T, r)), ("c", (T, p))):
            if getattr(self, name).shape != shape:
                raise ValueError(f"{name} must have shape {shape}, got {getattr(self, name).shape}")
        if self.legs is not None:
            legs = self.legs
            if legs.basis.shape[::2] != (T, self.n_null) or legs.leg.shape != (r,):
                raise ValueError("the leg structure does not match the blocks")
            if legs.a.shape != (T, r) or legs.b.shape != (T, r):
                raise ValueError(f"legs.a and legs.b must have shape {(T, r)}")
            if np.any(legs.b[0][legs.leg >= 0]):
                raise ValueError("legs.b[0] must be zero (no sample before the first)")
        if np.any(self.Fq[0]):
            raise ValueError("F[0] must be zero (no sample before the first)")

    @property
    def n_samples(self) -> int:
        """``T``."""
        return self.Gq.shape[0]

    @property
    def n_rows(self) -> int:
        """``r``: inequalities per sample."""
        return self.Gq.shape[1]

    @property
    def n_vars(self) -> int:
        """``p``: variables per sample."""
        return self.Gq.shape[2] + (self.n_null if self.legs is not None else 0)

    @property
    def G(self) -> np.ndarray:
        """Full row blocks on ``y_t``, ``(T, r, p)`` (built on demand)."""
        return self._full(self.Gq, previous=False)

    @property
    def F(self) -> np.ndarray:
        """Full row blocks on ``y_(t-1)``, ``(T, r, p)`` (built on demand; ``F[0] = 0``)."""
        return self._full(self.Fq, previous=True)

    def _full(self, q: np.ndarray, previous: bool) -> np.ndarray:
        if self.legs is None:
            return q
        legs = self.legs
        T, r, _ = q.shape
        m = self.n_null
        out = np.zeros((T, r, self.n_vars))
        out[:, :, m:] = q
        rows = np.flatnonzero(legs.leg >= 0)
        coef = legs.b if previous else legs.a
        basis = legs.basis[:, legs.leg[rows], :]  # (T, k, m)
        if previous:
            out[1:, rows, :m] = coef[1:, rows, None] * basis[:-1]
        else:
            out[:, rows, :m] = coef[:, rows, None] * basis
        return out

    def dense(self) -> StagedLP:
        """The same LP with full blocks and no leg structure (for generic solvers, tests)."""
        if self.legs is None:
            return self
        return dataclasses.replace(self, Gq=self.G, Fq=self.F, legs=None)

    @property
    def has_global(self) -> bool:
        """Whether the global scalar ``s`` exists."""
        return self.c_glob is not None

    def to_linear_program(self) -> LinearProgram:
        r"""The same LP as a sparse :class:`LinearProgram` in ``z = (y_0, ..., y_{T-1}[, s])``.

        All-zero padding rows are dropped. Assembly is vectorised (COO -> CSC).
        """
        G, F = self.G, self.F
        T, r, p = G.shape
        N = T * p + (1 if self.has_global else 0)
        rows = np.arange(T * r).reshape(T, r)
        cols = np.arange(T * p).reshape(T, p)
        parts_i, parts_j, parts_v = [], [], []
        ti, ri, pi = np.nonzero(G)
        parts_i.append(rows[ti, ri])
        parts_j.append(cols[ti, pi])
        parts_v.append(G[ti, ri, pi])
        ti, ri, pi = np.nonzero(F)
        parts_i.append(rows[ti, ri])
        parts_j.append(cols[ti - 1, pi])
        parts_v.append(F[ti, ri, pi])
        if self.has_global:
            ti, ri = np.nonzero(self.g)
            parts_i.append(rows[ti, ri])
            parts_j.append(np.full(ti.size, T * p))
            parts_v.append(self.g[ti, ri])
        import scipy.sparse as sp

        i = np.concatenate(parts_i)
        A = sp.coo_matrix(
            (np.concatenate(parts_v), (i, np.concatenate(parts_j))), shape=(T * r, N)
        ).tocsr()
        keep = np.diff(A.indptr) > 0
        b = self.e.reshape(-1)
        keep |= b < 0  # an empty row with negative rhs is infeasible: keep it visible
        A = A[keep].tocsc()
        c = self.c.reshape(-1)
        if self.has_global:
            c = np.concatenate([c, [self.c_glob]])
        layout = {"T": T, "p": p, "has_global": self.has_global, "n_null": self.n_null}
        return LinearProgram(
            c=np.ascontiguousarray(c, dtype=float),
            A_ub=A,
            b_ub=b[keep].copy(),
            objective_scale=self.objective_scale,
            layout=layout,
        )

    def split_solution(self, z: np.ndarray) -> tuple[np.ndarray, float]:
        """Split a stacked solution ``z`` of :meth:`to_linear_program` into ``(y (T, p), s)``."""
        T, p = self.n_samples, self.n_vars
        y = np.asarray(z[: T * p], dtype=float).reshape(T, p)
        s = float(z[T * p]) if self.has_global else 0.0
        return y, s


