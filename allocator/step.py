r"""Online step allocator: one sample at a time, solver kept warm between samples.

At each sample it solves the penalty LP of :mod:`allocator.formulations.sample`
(minimise :math:`V_t = H_t + w U_t` with the previous forces fixed; the first sample minimises
:math:`H_1`). The default backend, ``"active_set"``, is the compiled active-set method of
:mod:`allocator.backends.active_set`: its workspace is allocated once, each sample starts from
the previous sample's working set (no pivot on most samples of a smooth trajectory), and a
whole trajectory runs in one compiled loop (:meth:`StepAllocator.allocate_batch`). A sample it
cannot certify is solved by DAQP, and counted (:attr:`StepAllocator.fallbacks`).

Every step is checked after the fact: dynamics residual, bounds and mutation recomputed from the
returned forces, and a dual bound from the solver's multipliers gives the per-sample gap.
"""

from __future__ import annotations

import dataclasses
import logging
from dataclasses import dataclass

import numpy as np

from .backends import active_set as _aset
from .errors import InfeasibleError, InvalidProblemError, NotOptimalError, SolverError
from .formulations.sample import BIG, SampleLP
from .problem import _real, least_norm_solution

__all__ = ["StepAllocator", "StepResult", "StepBatch", "SAMPLE_BACKENDS"]

SAMPLE_BACKENDS = ("active_set", "daqp", "highs", "clarabel")
"""Per-sample LP backends; the first is the default (DAQP when numba is missing)."""
DEFAULT_SAMPLE_BACKEND = "active_set" if _aset.AVAILABLE else "daqp"

_DAQP_EQUALITY = 5  # DAQP's constraint sense for an equality row (active and immutable)
_CLARABEL_TOL = 1e-11  # Clarabel's gap and feasibility tolerances: its multipliers certify
#                        the sample at gap_tol once their residual is charged
_HIGHS_METHOD = "highs-ipm"  # HiGHS per sample: its IPM to 1e-12, then crossover to a vertex
_HIGHS_OPTIONS = {"primal_feasibility_tolerance": 1e-10, "dual_feasibility_tolerance": 1e-10,
                  "ipm_optimality_tolerance": 1e-12}
# At HiGHS's default tolerances (1e-7) a sample's value and dual bound can be 2.6e-5 apart
# (3 x 3 paper trajectory, +-3000 N, sample 518); its dual simplex at 1e-10 still leaves 4.3e-7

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
        Pivots (active set) or the backend's iterations.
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


@dataclass(frozen=True)
class StepBatch:
    """A trajectory allocated sample after sample (:meth:`StepAllocator.allocate_batch`).

    Attributes
    ----------
    forces : (T, n) [N]
    V, bound, gap : (T,)
        Each sample's ``V_t`` [N], its certified lower bound [N] and relative gap.
    iterations : (T,) int
        Pivots (active set) or backend iterations per sample.
    fallbacks : int
        Samples the active set could not certify, solved by DAQP (or HiGHS) instead.
    """

    forces: np.ndarray
    V: np.ndarray
    bound: np.ndarray
    gap: np.ndarray
    iterations: np.ndarray
    fallbacks: int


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
    backend : {"active_set", "daqp", "highs", "clarabel"}, optional
        ``"active_set"`` (default): the compiled active-set method, DAQP for a sample it
        cannot certify.
    tol : float
        Largest accepted relative gap and (scaled) residual.

    Notes
    -----
    With ``backend="active_set"`` a call of :meth:`step` allocates no array but its result
    (none with ``out=``): the solver's workspace is allocated here, once.

    Examples
    --------
    >>> alloc = StepAllocator(24, w=500.0)           # doctest: +SKIP
    >>> for J_t, b_t in stream:                      # doctest: +SKIP
    ...     tau = alloc.step(J_t, b_t).forces
    """

    def __init__(self, n, w=0.0, lower=None, upper=None, max_mutation=None,
                 force_scale=1000.0, backend=None, tol=1e-7):
        backend = DEFAULT_SAMPLE_BACKEND if backend is None else backend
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
        self._lp = SampleLP.allocate(self.n, self.w, normalised=backend in ("daqp", "active_set"))
        if backend == "active_set" and not _aset.AVAILABLE:
            raise InvalidProblemError("backend", "'active_set' needs numba; use 'daqp'")
        if backend == "active_set":
            self._ws = _Workspace(self.n, self._lower, self._upper, self._mm)
        self._cold = True  # the active set's next sample starts from its crash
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
        self._cold = True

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
        self._set_prev(f)
        self.samples = max(self.samples, 1)

    def _set_prev(self, forces: np.ndarray) -> None:
        if self.backend == "active_set":
            self._ws.prev[:] = forces
            self._prev = self._ws.prev
        else:
            self._prev = forces.copy()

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
             least_norm_peak: float | None = None, out: np.ndarray | None = None) -> StepResult:
        """Allocate one sample. ``J_t``: (6, n); ``b_t``: (6,) [N, N·m].

        ``lower``/``upper`` override the bounds for this sample only ((n,) [N]);
        ``least_norm_peak`` see :meth:`sample_scale` (the active set computes its own);
        ``out`` (n,) float array: the forces are written there and the result's ``forces`` is
        ``out`` (with the active set, its ``dynamics_dual`` is then the workspace's own
        array, overwritten by the next call).
        """
        if self.backend == "active_set":
            return self._step_active_set(J_t, b_t, lower, upper, out)
        return _into(self._step_lp(J_t, b_t, lower, upper, least_norm_peak), out)

    def _step_active_set(self, J_t, b_t, lower, upper, out) -> StepResult:
        ws = self._ws
        J_t = _as_float("J_t", J_t)
        b_t = _as_float("b_t", b_t)
        if J_t.shape != (6, self.n) or b_t.shape != (6,):
            raise InvalidProblemError("J_t", f"expected (6, {self.n}) and b_t (6,), got "
                                      f"{J_t.shape} and {b_t.shape}")
        lo = ws.lo if lower is None else ws.bound("lower", lower)
        hi = ws.hi if upper is None else ws.bound("upper", upper)
        st = _aset.allocate_sample(J_t, b_t, lo, hi, ws.K, ws.prev, self._prev is not None,
                                   self.w, self.scale, self.tol, ws.max_iter, self._cold,
                                   ws.fbuf, ws.ibuf, ws.sbuf, ws.x, ws.y, ws.stats)
        if st == _aset.NOT_FINITE:
            raise InvalidProblemError("J_t", f"NaN or inf in sample {self.samples + 1}")
        if st != _aset.OPTIMAL:
            return _into(self._fallback(J_t, b_t, lo, hi, st), out)
        self._cold = False
        st_ = ws.stats
        forces = ws.x.copy() if out is None else out
        if out is not None:
            out[:] = ws.x
        np.negative(ws.y, out=ws.dual)  # the sign convention of SampleLP's multipliers
        ws.prev[:] = ws.x
        self._prev = ws.prev
        self.samples += 1
        return StepResult(forces, float(st_[0]), float(st_[1]), float(st_[2]), float(st_[3]),
                          float(st_[4]), float(st_[5]), int(st_[6]),
                          ws.dual.copy() if out is None else ws.dual)

    def _fallback(self, J_t, b_t, lo, hi, status) -> StepResult:
        """A sample the active set did not certify: DAQP (HiGHS if DAQP fails) solves it;
        an infeasible sample raises there."""
        log.info("sample %d: active set status %d; solved by DAQP", self.samples + 1, status)
        self._cold = True
        self.fallbacks += 1
        return self._step_lp(J_t, b_t, lo, hi, None, "daqp")

    def allocate_batch(self, J, b, lower=None, upper=None) -> StepBatch:
        """Allocate a whole trajectory, sample after sample, from the current state.

        ``J``: (T, 6, n); ``b``: (T, 6) [N, N·m]; ``lower``/``upper``: (T, n) [N], or
        ``None`` for the allocator's own bounds. With the active set, one compiled loop runs
        the samples; a sample it cannot certify is solved by DAQP and the loop goes on.

        Raises
        ------
        InfeasibleError
            At the first sample with no feasible force (``sample`` counted from 0 of ``J``).
        """
        J = _as_float("J", J)
        b = _as_float("b", b)
        T = J.shape[0]
        if J.shape != (T, 6, self.n) or b.shape != (T, 6):
            raise InvalidProblemError("J", f"expected (T, 6, {self.n}) and b (T, 6), got "
                                      f"{J.shape} and {b.shape}")
        if self.backend != "active_set":
            return self._batch_lp(J, b, lower, upper)
        ws = self._ws
        lo = _stack_bounds(ws.lo, lower, T, "lower")
        hi = _stack_bounds(ws.hi, upper, T, "upper")
        F = np.empty((T, self.n))
        Y = np.empty((T, 6))
        S = np.empty((T, len(_aset.STATS)))
        base = self.samples
        t = 0
        fallbacks = self.fallbacks
        while t < T:
            stop = _aset.allocate_batch(J, b, lo, hi, ws.K, ws.prev, self._prev is not None,
                                        self.w, self.scale, self.tol, ws.max_iter, self._cold,
                                        t, ws.fbuf, ws.ibuf, ws.sbuf, F, Y, S)
            if stop > t:
                self._cold = False
                ws.prev[:] = F[stop - 1]
                self._prev = ws.prev
            if stop == T:
                break
            st = int(S[stop, 7])
            self.samples = base + stop
            if st == _aset.NOT_FINITE:
                raise InvalidProblemError("J", f"NaN or inf in sample {stop + 1}")
            try:
                r = self._fallback(J[stop], b[stop], lo[stop], hi[stop], st)
            except InfeasibleError as err:
                raise InfeasibleError(str(err), sample=stop, violation=err.violation) from err
            F[stop] = r.forces
            S[stop, :7] = (r.H, r.U, r.V, r.bound, r.gap, r.residual, r.iterations)
            ws.prev[:] = r.forces
            self._prev = ws.prev
            t = stop + 1
        self.samples = base + T
        return StepBatch(F, S[:, 2].copy(), S[:, 3].copy(), S[:, 4].copy(),
                         S[:, 6].astype(int), self.fallbacks - fallbacks)

    def _batch_lp(self, J, b, lower, upper) -> StepBatch:
        """:meth:`allocate_batch` by a general LP backend, one :meth:`step` per sample."""
        T = J.shape[0]
        F = np.empty((T, self.n))
        S = np.empty((T, 3))
        it = np.empty(T, dtype=int)
        fallbacks = self.fallbacks
        # every sample's least-norm peak force at once, for its own scale (sample_scale)
        peaks = np.abs(least_norm_solution(J, b)).max(axis=1)
        for t in range(T):
            try:
                r = self.step(J[t], b[t], None if lower is None else lower[t],
                              None if upper is None else upper[t], least_norm_peak=peaks[t])
            except InfeasibleError as err:
                raise InfeasibleError(str(err), sample=t, violation=err.violation) from err
            F[t] = r.forces
            S[t] = (r.V, r.bound, r.gap)
            it[t] = r.iterations
        return StepBatch(F, S[:, 0].copy(), S[:, 1].copy(), S[:, 2].copy(), it,
                         self.fallbacks - fallbacks)

    def _step_lp(self, J_t, b_t, lower, upper, least_norm_peak,
                 backend: str | None = None) -> StepResult:
        """One sample by a general LP backend (DAQP, HiGHS, Clarabel) on the dense form."""
        backend = backend or self.backend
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
        z, lam_z, lam_r, iters = self._solve(lp, backend)
        tau = z[: self.n]
        H = float(np.abs(tau).max())
        U = 0.0 if prev is None else float(np.abs(tau - prev).max())
        V = H + self.w * U
        # a valid bound whatever the multipliers' stationarity residual (charged at V)
        bound = lp.certified_bound(lam_z, lam_r, V)
        gap = (V - bound) / max(V, 1.0 / sc)  # relative above 1 N
        res = float(np.abs(J_t @ tau - b_t / sc).max())
        if not (gap <= self.tol and res <= self.tol * max(1.0, np.abs(b_t).max() / sc)):
            raise NotOptimalError(backend, f"sample {self.samples + 1}: gap {gap:.2e}, "
                                  f"residual {res:.2e} exceed tolerance {self.tol:g}")
        forces = tau * sc
        self._set_prev(forces)
        self.samples += 1
        return StepResult(forces, H * sc, U * sc, V * sc, bound * sc, max(gap, 0.0), res * sc,
                          iters, np.array(lam_r[:6], dtype=float))

    # ------------------------------------------------------------------ backends
    def _infeasible(self, detail: str):
        what = "bounds and the mutation bound" if self._prev is not None and self._mm is not None \
            else "bounds"
        return InfeasibleError(f"sample {self.samples + 1}: no force satisfies the dynamics and "
                               f"the {what} ({detail})", sample=self.samples)

    def _solve(self, lp: SampleLP, backend: str):
        if backend == "daqp":
            return self._solve_daqp(lp)
        if backend == "highs":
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
                      method=_HIGHS_METHOD, options=_HIGHS_OPTIONS)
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


class _Workspace:
    """The active set's arrays for ``n`` legs, allocated once per :class:`StepAllocator`."""

    def __init__(self, n, lower, upper, max_mutation):
        fs, is_ = _aset.workspace_sizes(n)
        self.n = n
        self.fbuf = np.zeros(fs)
        self.ibuf = np.zeros(is_, dtype=np.int64)
        self.sbuf = np.zeros(_aset.sample_workspace(n))
        self.x = np.zeros(n)
        self.y = np.zeros(6)
        self.dual = np.zeros(6)
        self.prev = np.zeros(n)
        self.stats = np.zeros(len(_aset.STATS))
        self.lo = np.full(n, -np.inf) if lower is None else lower.copy()
        self.hi = np.full(n, np.inf) if upper is None else upper.copy()
        self.K = np.full(n, np.inf) if max_mutation is None else max_mutation.copy()
        self.max_iter = 50 + 4 * n

    def bound(self, name, value) -> np.ndarray:
        """A per-call bound as a contiguous (n,) float array (a view when it is one)."""
        a = np.asarray(value, dtype=float)
        if a.shape != (self.n,):
            raise InvalidProblemError(name, f"expected ({self.n},), got {a.shape}")
        if np.isnan(a).any():
            raise InvalidProblemError(name, "NaN bound")
        return np.ascontiguousarray(a)


def _into(r: StepResult, out: np.ndarray | None) -> StepResult:
    """``r`` with its forces written into ``out`` (and ``out`` as its ``forces``)."""
    if out is None:
        return r
    out[:] = r.forces
    return dataclasses.replace(r, forces=out)


def _as_float(name, a) -> np.ndarray:
    """``a`` as a C-contiguous float64 array: itself when it is one (the control loop's case,
    no copy, no check), else checked by :func:`allocator.problem._real` and converted."""
    if type(a) is np.ndarray and a.dtype == np.float64 and a.flags.c_contiguous:
        return a
    return np.ascontiguousarray(_real(name, a))


def _stack_bounds(default, given, T, name) -> np.ndarray:
    n = default.size
    if given is None:
        return np.broadcast_to(default, (T, n)).copy()
    a = np.ascontiguousarray(given, dtype=float)
    if a.shape != (T, n):
        raise InvalidProblemError(name, f"expected ({T}, {n}), got {a.shape}")
    if np.isnan(a).any():
        raise InvalidProblemError(name, "NaN bound")
    return a
