r"""The one-sample penalty LP of the step horizon, in the dense form every per-sample backend uses.

Variables ``z = (tau / sigma, h, u)`` (``sigma`` = force scale, so that the solver sees O(1)
numbers):

.. math::
    \min_z\ h + w u \quad\text{s.t.}\quad J_t \tau = b_t,\ -h \le \tau_k \le h,\
    -u \le \tau_k - \tau_{t-1,k} \le u,\ \ell_k \le \tau_k \le v_k,\
    |\tau_k - \tau_{t-1,k}| \le K_k .

At the first sample (no ``tau_prev``) the mutation rows are dropped and ``u`` is fixed to 0,
so the LP minimises ``H_1`` alone (docs/conventions.md).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["SampleLP", "sample_rows"]

BIG = 1e30  # "infinity" for two-sided row bounds


@dataclass
class SampleLP:
    """Two-sided dense form ``lo <= A z <= hi`` (``eq`` marks equality rows) with cost ``c``.

    Rows: 6 dynamics equalities, then ``n`` rows ``tau - h``, ``n`` rows ``tau + h``, ``n`` rows
    ``tau - u``, ``n`` rows ``tau + u``. Variable bounds ``zlo <= z <= zhi``.
    """

    A: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    zlo: np.ndarray
    zhi: np.ndarray
    c: np.ndarray
    n: int

    @classmethod
    def allocate(cls, n: int, w: float, normalised: bool = False) -> SampleLP:
        """Preallocate the structure for ``n`` legs (data filled by :meth:`set_sample`).

        ``normalised`` divides the objective by ``1 + w``: O(1) costs at any weight, which a
        solver with absolute dual tolerances (DAQP) needs at large ``w``; a solver with
        relative tolerances is more accurate on the plain costs ``(1, w)``."""
        A = np.zeros((6 + 4 * n, n + 2))
        eye = np.eye(n)
        for blk, (col, sign) in enumerate(((n, -1.0), (n, 1.0), (n + 1, -1.0), (n + 1, 1.0))):
            rows = slice(6 + blk * n, 6 + (blk + 1) * n)
            A[rows, :n] = eye
            A[rows, col] = sign
        lo = np.full(6 + 4 * n, -BIG)
        hi = np.full(6 + 4 * n, BIG)
        hi[6 : 6 + n] = 0.0  # tau - h <= 0
        lo[6 + n : 6 + 2 * n] = 0.0  # tau + h >= 0
        c = np.zeros(n + 2)
        unit = 1.0 + w if normalised else 1.0
        c[n] = 1.0 / unit
        c[n + 1] = w / unit
        zlo = np.concatenate([np.full(n, -BIG), [0.0, 0.0]])
        zhi = np.full(n + 2, BIG)
        return cls(A, lo, hi, zlo, zhi, c, n)

    def set_sample(self, J_t, b_t, tau_prev, lower=None, upper=None, max_mutation=None):
        """Fill in one sample's data (all scaled: forces divided by the force scale)."""
        n = self.n
        self.A[:6, :n] = J_t
        self.lo[:6] = b_t
        self.hi[:6] = b_t
        zlo = np.full(n, -BIG) if lower is None else np.maximum(lower, -BIG)
        zhi = np.full(n, BIG) if upper is None else np.minimum(upper, BIG)
        if tau_prev is None:
            self.hi[6 + 2 * n : 6 + 3 * n] = BIG
            self.lo[6 + 3 * n :] = -BIG
            self.zhi[n + 1] = 0.0
        else:
            self.hi[6 + 2 * n : 6 + 3 * n] = tau_prev
            self.lo[6 + 3 * n :] = tau_prev
            self.zhi[n + 1] = BIG
            if max_mutation is not None:
                zlo = np.maximum(zlo, tau_prev - max_mutation)
                zhi = np.minimum(zhi, tau_prev + max_mutation)
        self.zlo[:n] = zlo
        self.zhi[:n] = zhi

    def certified_bound(self, lam_bounds: np.ndarray, lam_rows: np.ndarray,
                        V: float) -> float:
        r"""A valid lower bound on the sample's optimal ``V`` from any multipliers, given a
        feasible ``V`` (the value of the returned forces, scaled).

        The bound is returned for :math:`V = h + w u` itself, also when the LP's objective is
        normalised.

        Multipliers are positive where the upper side is active, negative where the lower
        is. For any feasible ``z``, :math:`c^\top z = r^\top z - \lambda^\top(\text{rows})
        \ge r^\top z + d` with :math:`r = c + A^\top\lambda_A + \lambda_z` and
        :math:`d = -\sum_i \lambda_i\,(\text{hi}_i \text{ if } \lambda_i > 0 \text{ else
        lo}_i)`.
        An optimal ``z*`` has :math:`|\tau^*_k| \le h^* \le V` and :math:`u^* \le V / w`
        (``u* = 0`` at a first sample; with ``w = 0``, ``u*`` may be taken as
        :math:`\max_k |\tau^*_k - \tau_{t-1,k}| \le V + \max_k |\tau_{t-1,k}|`), so
        :math:`r^\top z^*` is at least its least value over that box (the force bounds
        included), and the bound holds whatever the multipliers' stationarity residual ``r``.
        """
        n = self.n
        r = self.c + self.A.T @ lam_rows + lam_bounds
        pick_rows = np.where(lam_rows > 0, self.hi, self.lo)
        pick_z = np.where(lam_bounds > 0, self.zhi, self.zlo)
        d = float(-(lam_rows @ pick_rows) - (lam_bounds @ pick_z))
        w = self.c[n + 1] / self.c[n]
        if self.zhi[n + 1] <= 0.0:  # first sample: u is fixed at 0
            u_max = 0.0
        elif w > 0:
            u_max = V / w
        else:
            prev = self.hi[6 + 2 * n : 6 + 3 * n]
            u_max = V + float(np.abs(prev).max())
        # the least r^T z over the box that holds the optimum
        lo = np.concatenate([np.maximum(-V, self.zlo[:n]), [0.0, 0.0]])
        hi = np.concatenate([np.minimum(V, self.zhi[:n]), [V, u_max]])
        charge = float(np.minimum(r * lo, r * hi).sum())
        return (d + charge) / self.c[n]  # the LP's objective is V / unit


def sample_rows(n: int) -> dict[str, slice]:
    """Row slices of :class:`SampleLP` by block name."""
    return {"dynamics": slice(0, 6), "h_upper": slice(6, 6 + n), "h_lower": slice(6 + n, 6 + 2 * n),
            "u_upper": slice(6 + 2 * n, 6 + 3 * n), "u_lower": slice(6 + 3 * n, 6 + 4 * n)}
