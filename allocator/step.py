r"""Online step allocator: one sample at a time, solver kept warm between samples.

At each sample it solves the penalty LP of :mod:`allocator.formulations.sample`
(minimise :math:`V_t = H_t + w U_t` with the previous forces fixed; the first sample minimises
:math:`H_1`). With DAQP (the default) the workspace is set up once and only updated, so
consecutive samples start from the previous active set (typically 1--3 iterations).

Every step is checked after the fact: dynamics residual, bounds and mutation recomputed from the
returned forces, and a dual bound from the solver's multipliers gives the per-sample gap.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from .errors import InfeasibleError, InvalidProblemError, NotOptimalError, SolverError
from .formulations.sample import BIG, SampleLP
from .problem import _real

__all__ = ["StepAllocator", "StepResult", "SAMPLE_BACKENDS"]

SAMPLE_BACKENDS = ("daqp", "highs", "clarabel")

_DAQP_EQUALITY = 5  # DAQP's constraint sense for an equality row (active and immutable)
_CLARABEL_TOL = 1e-11  # Clarabel's gap and feasibility tolerances: its multipliers certify
#                        the sample at gap_tol once their residual is charged

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class StepResult:
    """One sample's allocation.

    Attributes
    ----------
    forces : (n,) [N]
    H, U, V : float [N]
        Recomputed from ``forces`` (``U = 0`` at the first sample).
    bound : float [N]
        Dual lower bound on the sample's optimal ``V``.
    gap : float
        ``(V - bound) / max(V, 1 N)``.
    residual : float [N]
        ``max |J_t tau_t - b_t|``.
    iterations : int
    dynamics_dual : (6,) or None
        Multipliers of :math:`J_t \tau_t = b_t` (scaled units; only their direction matters):
        by weak duality they bound the peak force of any sample whose dynamics they are
        applied to (:func:`allocator.coarse.peak_lower_bounds`).
    """

    forces: np.ndarray
    H: float
    U: float
    V: float
    bound: float
    gap: float
    residual: float
    iterations: int
    dynamics_dual: np.ndarray | None = None


class StepAllocator:
    r"""Sequential (step-horizon) penalty allocator.

    Parameters
    ----------
    n : int
        Number of legs.
    w : float
        Penalty coefficient, ``>= 0``.
    lower, upper : float or (n,) [N], optional
        Force bounds.
    max_mutation : float or (n,) [N], optional
        Per-leg bound on ``|tau_t - tau_(t-1)|``.
    force_scale : float [N]
        Force unit of a sample whose least-norm forces and previous forces all vanish (every
        other sample is scaled by its own peak force, :meth:`sample_scale`).
    backend : {"daqp", "highs", "clarabel"}
    tol : float
        Largest accepted relative gap and (scaled) residual.

    Examples
    --------
    >>> alloc = StepAllocator(24, w=500.0)           # doctest: +SKIP
    >>> for J_t, b_t in stream:                      # doctest: +SKIP
    ...     tau = alloc.step(J_t, b_t).forces
    """

    def __init__(self, n, w=0.0, lower=None, upper=None, max_mutation=None,
                 force_scale=1000.0, backend="daqp", tol=1e-7):
        if not np.isfinite(w) or w < 0:
            raise InvalidProblemError("w", f"must be finite and >= 0, got {w}")
        if backend not in SAMPLE_BACKENDS:
            raise InvalidProblemError("backend", f"unknown {backend!r}; one of {SAMPLE_BACKENDS}")
        if max_mutation is not None and np.any(np.asarray(max_mutation) <= 0):
            raise InvalidProblemError("max_mutation", "must be > 0")
        if not (np.isfinite(force_scale) and force_scale > 0):
            raise InvalidProblemError("force_scale", f"must be finite and > 0, got {force_scale}")
        self.n = int(n)
        self.w = float(w)
        self.scale = float(force_scale)
        self.backend = backend
        self.tol = tol
        self._lower = None if lower is None else np.broadcast_to(lower, (n,)).astype(float)
        self._upper = None if upper is None else np.broadcast_to(upper, (n,)).astype(float)
        self._mm = None if max_mutation is None else np.broadcast_to(max_mutation,
                                                                     (n,)).astype(float)
        self._lp = SampleLP.allocate(self.n, self.w, normalised=backend == "daqp")
        self._model = None
        self._fixed: np.ndarray | None = None  # variables DAQP's model holds as equalities
        self._prev: np.ndarray | None = None  # [N]
        self.samples = 0
        self.fallbacks = 0
        """Samples DAQP could not solve (even cold) and HiGHS solved instead."""

    def reset(self) -> None:
        """Forget the previous forces (the next sample is a first sample)."""
        self._prev = None
        self.samples = 0

    def set_previous(self, forces) -> None:
        """Set the forces of the previous sample [N] (``None``: the next sample is a first).

        Lets the allocator continue from forces chosen elsewhere (a controller, a heuristic).
        """
        if forces is None:
            self.reset()
            return
        f = np.asarray(forces, dtype=float)
        if f.shape != (self.n,) or not np.isfinite(f).all():
            raise InvalidProblemError("forces", f"expected {self.n} finite values, got {f.shape}")
        self._prev = f.copy()
        self.samples = max(self.samples, 1)

    @property
    def previous(self) -> np.ndarray | None:
        """Forces chosen at the previous sample [N], or ``None``."""
        return None if self._prev is None else self._prev.copy()

    def sample_scale(self, J_t: np.ndarray, b_t: np.ndarray,
                     least_norm_peak: float | None = None) -> float:
        """The force unit [N] of one sample's LP: the larger of its least-norm peak force and
        the previous sample's peak force (``force_scale`` when both vanish).

        Each sample is scaled on its own, so that the solver's absolute tolerances mean the
        same relative accuracy on a sample whose wrench is far above or below the others'.
        ``least_norm_peak`` [N]: ``max |J_t^+ b_t|`` when the caller has it (a batch computes
        it for every sample at once).
        """
        if least_norm_peak is None:
            try:
                ln = J_t.T @ np.linalg.solve(J_t @ J_t.T, b_t)
            except np.linalg.LinAlgError:  # rank-deficient J_t: the least-squares minimum norm
                ln = np.linalg.lstsq(J_t, b_t, rcond=None)[0]
            least_norm_peak = float(np.abs(ln).max()) if ln.size else 0.0
        s = float(least_norm_peak)
        if self._prev is not None:
            s = max(s, float(np.abs(self._prev).max()))
        return s if np.isfinite(s) and s > 0 else self.scale

    def step(self, J_t, b_t, lower=None, upper=None,
             least_norm_peak: float | None = None) -> StepResult:
        """Allocate one sample. ``J_t``: (6, n); ``b_t``: (6,) [N, N·m].

        ``lower``/``upper`` override the bounds for this sample only ((n,) [N]);
        ``least_norm_peak`` see :meth:`sample_scale`.
        """
        J_t = _real("J_t", J_t)
        b_t = _real("b_t", b_t)
        if J_t.shape != (6, self.n) or b_t.shape != (6,):
            raise InvalidProblemError("J_t", f"expected (6, {self.n}) and b_t (6,), got "
                                      f"{J_t.shape} and {b_t.shape}")
        if not (np.isfinite(J_t).all() and np.isfinite(b_t).all()):
            raise InvalidProblemError("J_t", f"NaN or inf in sample {self.samples + 1}")
        sc = self.sample_scale(J_t, b_t, least_norm_peak)
        lo = self._lower if lower is None else np.asarray(lower, float)
        hi = self._upper if upper is None else np.asarray(upper, float)
        prev = None if self._prev is None else self._prev / sc
        lp = self._lp
        lp.set_sample(J_t, b_t / sc, prev, None if lo is None else lo / sc,
                      None if hi is None else hi / sc, None if self._mm is None else self._mm / sc)
        z, lam_z, lam_r, iters = self._solve(lp)
        tau = z[: self.n]
        H = float(np.abs(tau).max())
        U = 0.0 if prev is None else float(np.abs(tau - prev).max())
        V = H + self.w * U
        # a valid bound whatever the multipliers' stationarity residual (charged at V)
        bound = lp.certified_bound(lam_z, lam_r, V)
        gap = (V - bound) / max(V, 1.0 / sc)  # relative above 1 N
        res = float(np.abs(J_t @ tau - b_t / sc).max())
        if not (gap <= self.tol and res <= self.tol * max(1.0, np.abs(b_t).max() / sc)):
            raise NotOptimalError(self.backend, f"sample {self.samples + 1}: gap {gap:.2e}, "
                                  f"residual {res:.2e} exceed tolerance {self.tol:g}")
        forces = tau * sc
        self._prev = forces.copy()
        self.samples += 1
        return StepResult(forces, H * sc, U * sc, V * sc, bound * sc, max(gap, 0.0), res * sc,
                          iters, np.array(lam_r[:6], dtype=float))

    # ------------------------------------------------------------------ backends
    def _infeasible(self, detail: str):
        what = "bounds and the mutation bound" if self._prev is not None and self._mm is not None \
            else "bounds"
        return InfeasibleError(f"sample {self.samples + 1}: no force satisfies the dynamics and "
                               f"the {what} ({detail})", sample=self.samples)

    def _solve(self, lp: SampleLP):
        if self.backend == "daqp":
            return self._solve_daqp(lp)
        if self.backend == "highs":
            return self._solve_highs(lp)
        return self._solve_clarabel(lp)

    def _solve_daqp(self, lp: SampleLP):
        nz = lp.n + 2
        bu = np.concatenate([lp.zhi, lp.hi])
        bl = np.concatenate([lp.zlo, lp.lo])
        fixed = lp.zlo >= lp.zhi  # a passive leg, or equal force bounds: an equality for DAQP
        if self._model is not None and not np.array_equal(fixed, self._fixed):
            self._model = None
        warm = self._model is not None
        try:
            if warm:
                flag = self._model.update(A=lp.A, bupper=bu, blower=bl)
                if flag < 0:
                    raise SolverError("daqp", f"update failed (exit flag {flag})", flag)
            else:
                self._setup_daqp(lp, bu, bl)
        except SolverError as err:
            log.info("sample %d: %s; solved by HiGHS", self.samples + 1, err)
            self._model = None
            self.fallbacks += 1
            return self._solve_highs(lp)
        x, _, flag, info = self._model.solve()
        if flag < 1 and flag != -1 and warm:
            # warm start from a far active set can cycle (exit flag -2): start cold once
            self._setup_daqp(lp, bu, bl)
            x, _, flag, info = self._model.solve()
        if flag == -1:
            raise self._infeasible("DAQP exit flag -1")
        if flag < 1:
            # DAQP could not solve this sample: HiGHS does it (slower), the model is reset
            self._model = None
            self.fallbacks += 1
            return self._solve_highs(lp)
        lam = np.asarray(info["lam"])
        return np.asarray(x), lam[:nz], lam[nz:], int(info["iterations"])

    def _setup_daqp(self, lp: SampleLP, bu, bl) -> None:
        import daqp

        nz = lp.n + 2
        self._model = daqp.Model()
        self._model.settings = {"eps_prox": 1e-2, "eta_prox": 1e-12, "primal_tol": 1e-10,
                                "dual_tol": 1e-12, "iter_limit": 10000}
        sense = np.zeros(bu.size, dtype=np.int32)
        sense[nz : nz + 6] = _DAQP_EQUALITY
        self._fixed = lp.zlo >= lp.zhi
        sense[:nz][self._fixed] = _DAQP_EQUALITY
        flag, _ = self._model.setup(np.zeros((nz, nz)), lp.c, lp.A, bu, bl, sense)
        if flag < 0:
            self._model = None
            raise SolverError("daqp", f"setup failed (exit flag {flag})", flag)

    def _split_rows(self, lp: SampleLP):
        """Rows as A_eq z = b_eq and A_ub z <= b_ub (finite sides only)."""
        eq = slice(0, 6)
        up = np.flatnonzero(lp.hi[6:] < BIG) + 6
        dn = np.flatnonzero(lp.lo[6:] > -BIG) + 6
        A_ub = np.vstack([lp.A[up], -lp.A[dn]])
        b_ub = np.concatenate([lp.hi[up], -lp.lo[dn]])
        return lp.A[eq], lp.lo[eq], A_ub, b_ub, up, dn

    def _lam_from_ub(self, lp, y_eq, y_ub, y_lo_z, y_hi_z, up, dn):
        """Multipliers in this module's sign convention from ``<=``-form duals (>= 0)."""
        lam_r = np.zeros(lp.A.shape[0])
        lam_r[:6] = y_eq
        lam_r[up] += y_ub[: up.size]
        lam_r[dn] -= y_ub[up.size :]
        return y_hi_z - y_lo_z, lam_r

    def _solve_highs(self, lp: SampleLP):
        from scipy.optimize import linprog

        A_eq, b_eq, A_ub, b_ub, up, dn = self._split_rows(lp)
        bounds = np.column_stack([np.where(lp.zlo > -BIG, lp.zlo, -np.inf),
                                  np.where(lp.zhi < BIG, lp.zhi, np.inf)])
        res = linprog(lp.c, A_ub=A_ub, b_ub=b_ub, A_eq=A_eq, b_eq=b_eq, bounds=bounds,
                      method="highs")
        if res.status == 2:
            raise self._infeasible("HiGHS: infeasible")
        if res.status != 0:
            raise SolverError("highs", f"sample {self.samples + 1}: {res.message}", res.status)
        # scipy's marginals are d(obj)/d(rhs): <= 0 for active <= rows
        lam_z, lam_r = self._lam_from_ub(lp, -res.eqlin.marginals, -res.ineqlin.marginals,
                                         res.lower.marginals, -res.upper.marginals, up, dn)
        return res.x, lam_z, lam_r, int(res.nit)

    def _solve_clarabel(self, lp: SampleLP):
        import clarabel
        import scipy.sparse as sp

        A_eq, b_eq, A_ub, b_ub, up, dn = self._split_rows(lp)
        nz = lp.n + 2
        zu = np.flatnonzero(lp.zhi < BIG)
        zl = np.flatnonzero(lp.zlo > -BIG)
        I = np.eye(nz)
        A = np.vstack([A_eq, A_ub, I[zu], -I[zl]])
        rhs = np.concatenate([b_eq, b_ub, lp.zhi[zu], -lp.zlo[zl]])
        st = clarabel.DefaultSettings()
        st.verbose = False
        st.tol_gap_abs = st.tol_gap_rel = st.tol_feas = _CLARABEL_TOL
        solver = clarabel.DefaultSolver(sp.csc_matrix((nz, nz)), lp.c, sp.csc_matrix(A), rhs,
                                        [clarabel.ZeroConeT(6),
                                         clarabel.NonnegativeConeT(A.shape[0] - 6)], st)
        sol = solver.solve()
        name = str(sol.status)
        if "PrimalInfeasible" in name:
            raise self._infeasible("Clarabel: primal infeasible")
        if not name.endswith("Solved") or "Almost" in name:
            raise SolverError("clarabel", f"sample {self.samples + 1}: status {name}", name)
        y = np.asarray(sol.z)
        ny = A_ub.shape[0]
        yz_hi = np.zeros(nz)
        yz_lo = np.zeros(nz)
        yz_hi[zu] = y[6 + ny : 6 + ny + zu.size]
        yz_lo[zl] = y[6 + ny + zu.size :]
        lam_z, lam_r = self._lam_from_ub(lp, y[:6], y[6 : 6 + ny], yz_lo, yz_hi, up, dn)
        return np.asarray(sol.x), lam_z, lam_r, int(sol.iterations)
