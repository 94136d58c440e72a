"""Backend-neutral linear program container."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    import scipy.sparse as sp

__all__ = ["LinearProgram"]


@dataclass(frozen=True)
class LinearProgram:
    r"""A linear program in inequality form

    .. math::
        \min_z\; c^\top z \quad \text{s.t.}\quad A_{ub} z \le b_{ub},\;
        A_{eq} z = b_{eq},\; lb \le z \le ub .

    Attributes
    ----------
    c : (N,)
    A_ub : scipy.sparse.csc_matrix (m, N) or None
    b_ub : (m,)
    A_eq : scipy.sparse.csc_matrix (p, N) or None
    b_eq : (p,)
    lb, ub : (N,) or None
        Variable bounds (``±inf`` for none).
    objective_scale : float
        The LP objective times this is the physical objective [N].
    layout : dict
        How to decode ``z`` (formulation specific: slices, shapes, scales).
    """

    c: np.ndarray
    A_ub: sp.csc_matrix | None
    b_ub: np.ndarray | None
    A_eq: sp.csc_matrix | None = None
    b_eq: np.ndarray | None = None
    lb: np.ndarray | None = None
    ub: np.ndarray | None = None
    objective_scale: float = 1.0
    layout: dict = field(default_factory=dict)

    @property
    def n_variables(self) -> int:
        return self.c.shape[0]

    @property
    def n_inequalities(self) -> int:
        return 0 if self.A_ub is None else self.A_ub.shape[0]

    @property
    def n_equalities(self) -> int:
        return 0 if self.A_eq is None else self.A_eq.shape[0]

    @property
    def nnz(self) -> int:
        return sum(0 if A is None else A.nnz for A in (self.A_ub, self.A_eq))

    def stacked_inequalities(self):
        """All inequalities, variable bounds included, as one ``(A, rhs)`` with ``A z <= rhs``."""
        import scipy.sparse as sp

        blocks, rhs = [], []
        N = self.n_variables
        if self.A_ub is not None:
            blocks.append(self.A_ub)
            rhs.append(self.b_ub)
        for bnd, sign in ((self.ub, 1.0), (self.lb, -1.0)):
            if bnd is None:
                continue
            idx = np.flatnonzero(np.isfinite(bnd))
            if idx.size:
                blocks.append(sp.csc_matrix((np.full(idx.size, sign), (np.arange(idx.size), idx)),
                                            shape=(idx.size, N)))
                rhs.append(sign * bnd[idx])
        if not blocks:
            return sp.csc_matrix((0, N)), np.zeros(0)
        return sp.vstack(blocks, format="csc"), np.concatenate(rhs)
