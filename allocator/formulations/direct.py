r"""Whole-trajectory LPs in direct sparse form, for general-purpose LP backends.

Variables (scaled: forces divided by ``sigma = problem.force_scale``)
``z = (tau_0, ..., tau_{T-1}, h_0..h_{T-1}, v_0..v_{T-1}, s)`` with ``v_t = w u_t`` the
mutation term in "V units" (absent when ``w = 0`` or for the constrained form) and one global
scalar ``s``. Rows (``k`` = leg):

.. math::
    J_t \tau_t = b_t/\sigma, \quad \pm\tau_{tk} - h_t \le 0, \quad
    \pm(\tau_{tk} - \tau_{t-1,k}) - v_t / w \le 0 \ (t \ge 1), \quad v_0 = 0,

plus the problem's bounds (variable bounds on ``tau``) and per-leg mutation bounds (rows).

* penalty, stage 1: :math:`\min s` s.t. :math:`h_t + v_t \le s`.
* penalty, stage 2: exact-penalty form of "keep :math:`V \le V^*` and minimise the sum":
  :math:`\min M s + \frac1T\sum_t (h_t + v_t)` s.t. the stage-1 rows (:math:`h_t + v_t \le s`,
  ``s`` free). For ``M`` above the multiplier of the cap, every minimiser has :math:`s = V^*`
  (LP exact-penalty theorem; the caller checks it and raises ``M`` if not). A hard cap at the
  stage-1 optimum instead leaves an interior of relative thickness 1e-8 against which
  interior-point solvers stall. A dual bound ``d`` of this LP bounds the sum under a cap by
  ``T (d - M cap)`` (scaled units).
* constrained: the same with :math:`H_t = h_t` and rows
  :math:`|\tau_{tk} - \tau_{t-1,k}| \le K`.

Sparse: about ``6n + 10n + 3`` nonzeros per sample (against ``~ 4 n (n - 6)`` in the
null-space form of :mod:`allocator.formulations.staged`).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from .program import LinearProgram

__all__ = ["build_direct_trajectory", "direct_forces"]


def build_direct_trajectory(problem, kind: str, *, w: float = 0.0,
                            max_mutation: float | None = None, stage: int = 1,
                            cap: float | None = None,
                            penalty: float = 1000.0) -> LinearProgram:
    """Build the direct-form LP.

    Parameters
    ----------
    problem : AllocationProblem
    kind : {"penalty", "constrained"}
    w : float
        Penalty coefficient (penalty form).
    max_mutation : float [N]
        ``K`` of the constrained form.
    stage : {1, 2}
    cap : float [N]
        Stage 2: the stage-1 value to hold (``V`` or ``H``); only recorded (the exact penalty
        holds it), the caller checks the result against it.
    penalty : float
        ``M`` of the stage-2 exact penalty.
    """
    J, b = problem.J, problem.b
    T, _, n = J.shape
    fs = problem.force_scale
    if kind not in ("penalty", "constrained"):
        raise ValueError(f"kind must be 'penalty' or 'constrained', got {kind!r}")
    if kind == "constrained" and max_mutation is None:
        raise ValueError("the constrained form needs max_mutation")
    w = float(w) if kind == "penalty" else 0.0
    K = float(max_mutation) if kind == "constrained" else None
    has_v = w > 0
    nt = T * n
    ih = nt  # h_t columns
    iv = nt + T  # v_t columns (if any)
    isg = nt + T + (T if has_v else 0)  # the global scalar
    N = isg + 1
    tau = np.arange(nt).reshape(T, n)
    t_idx = np.repeat(np.arange(T), n).reshape(T, n)

    # equalities J_t tau_t = b_t
    ti, ri, ki = np.meshgrid(np.arange(T), np.arange(6), np.arange(n), indexing="ij")
    A_eq = sp.coo_matrix((J.reshape(-1), ((ti * 6 + ri).ravel(), (ti * n + ki).ravel())),
                         shape=(6 * T, N)).tocsc()
    b_eq = b.reshape(-1) / fs

    I, Jc, V, rhs = [], [], [], []
    nrow = 0

    def add(cols_vals, r_rhs):
        """Add a block of rows: list of (cols (R,), vals (R,)) sharing the row index."""
        nonlocal nrow
        R = r_rhs.size
        rows = np.arange(nrow, nrow + R)
        for cols, vals in cols_vals:
            I.append(rows)
            Jc.append(cols)
            V.append(np.broadcast_to(vals, (R,)).astype(float))
        rhs.append(r_rhs)
        nrow += R

    flat_tau = tau.ravel()
    flat_h = (ih + t_idx).ravel()
    for sgn in (1.0, -1.0):
        add([(flat_tau, sgn), (flat_h, -1.0)], np.zeros(nt))
    if T > 1:
        cur = tau[1:].ravel()
        prev = tau[:-1].ravel()
        tt = t_idx[1:].ravel()
        if has_v:
            for sgn in (1.0, -1.0):
                add([(cur, sgn), (prev, -sgn), (iv + tt, -1.0 / w)], np.zeros(cur.size))
        mm = None
        if problem.max_mutation is not None:
            mm = problem.max_mutation[1:].ravel() / fs
        if K is not None:
            kk = np.full(cur.size, K / fs)
            mm = kk if mm is None else np.minimum(mm, kk)
        if mm is not None:
            fin = np.isfinite(mm)
            for sgn in (1.0, -1.0):
                add([(cur[fin], sgn), (prev[fin], -sgn)], mm[fin])
    # the coupling row  h_t (+ v_t) - s <= 0
    cols = [(ih + np.arange(T), 1.0), (np.full(T, isg), -1.0)]
    if has_v:
        cols.insert(1, (iv + np.arange(T), 1.0))
    add(cols, np.zeros(T))

    A_ub = sp.coo_matrix((np.concatenate(V), (np.concatenate(I), np.concatenate(Jc))),
                         shape=(nrow, N)).tocsc()
    b_ub = np.concatenate(rhs)
    lb = np.full(N, -np.inf)
    ub = np.full(N, np.inf)
    if problem.lower is not None:
        lb[:nt] = problem.lower.ravel() / fs
    if problem.upper is not None:
        ub[:nt] = problem.upper.ravel() / fs
    lb[ih : ih + T] = 0.0
    if has_v:
        lb[iv : iv + T] = 0.0
        ub[iv] = 0.0  # no mutation at the first sample
    c = np.zeros(N)
    if stage == 1:
        c[isg] = 1.0
        obj_scale = fs
    else:
        c[ih : ih + T] = 1.0 / T
        if has_v:
            c[iv : iv + T] = 1.0 / T
        c[isg] = penalty
        obj_scale = fs * T
    layout = {"kind": kind, "stage": stage, "T": T, "n": n, "w": w, "K": K, "cap": cap,
              "force_scale": fs, "global": isg, "penalty": penalty if stage == 2 else None}
    return LinearProgram(c, A_ub, b_ub, A_eq, b_eq, lb, ub, obj_scale, layout)


def direct_forces(lp: LinearProgram, z: np.ndarray) -> tuple[np.ndarray, float]:
    """Forces ``(T, n)`` [N] and the global scalar [N] from a solution of the direct LP."""
    L = lp.layout
    T, n, fs = L["T"], L["n"], L["force_scale"]
    return z[: T * n].reshape(T, n) * fs, float(z[L["global"]]) * fs
