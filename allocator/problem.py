"""The allocation problem: per-sample dynamics ``J_t tau_t = b_t`` plus optional limits.

The allocator knows nothing of the mechanism: it takes stacked arrays

* ``J``: ``(T, 6, n)`` [m/m for force rows, m for moment rows] -- column ``k`` of ``J_t`` is the
  unit wrench of leg ``k`` (force and moment about the reference point),
* ``b``: ``(T, 6)`` [N, N·m] -- the wrench the legs must supply,

and looks for forces ``tau``: ``(T, n)`` [N] with ``J_t tau_t = b_t`` for every sample.
An optional sample period ``dt`` [s] lets the mutation and the penalty weight be given and
reported per second as well as per sample (docs/conventions.md, "Per-sample values and
rates").
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from .errors import InfeasibleError, InvalidProblemError

__all__ = ["AllocationProblem", "least_norm_solution", "null_space_split",
           "uniform_sample_period", "PERIOD_RTOL"]

PERIOD_RTOL = 1e-6
"""Largest relative deviation of a sample spacing from the period for times to count as
uniformly sampled."""


def _real(name: str, value) -> np.ndarray:
    """``value`` as a float array; raises unless it holds real numbers (integers or floats)."""
    try:
        arr = np.asarray(value)
    except (TypeError, ValueError) as err:
        raise InvalidProblemError(name, f"not a numeric array ({err})") from err
    if arr.dtype.kind == "c":
        raise InvalidProblemError(name, "complex values; expected real numbers")
    if arr.dtype.kind not in "iuf":
        raise InvalidProblemError(name, f"expected real numbers, got values of dtype "
                                  f"{arr.dtype} ({arr.dtype.kind!r})")
    return arr.astype(float, copy=False)


def _as_finite(name: str, value, shape_desc: str, ndim: int) -> np.ndarray:
    arr = _real(name, value)
    if arr.ndim != ndim:
        raise InvalidProblemError(name, f"expected shape {shape_desc}, got {arr.shape}")
    bad = ~np.isfinite(arr)
    if bad.any():
        where = tuple(int(i) for i in np.argwhere(bad)[0])
        raise InvalidProblemError(name, f"NaN or inf at sample {where[0] + 1} (index {where})")
    return arr


def _leg_vector(name: str, value, T: int, n: int, allow_inf: bool) -> np.ndarray | None:
    """Normalise a per-leg quantity to ``(T, n)`` (accepts scalar, ``(n,)`` or ``(T, n)``)."""
    if value is None:
        return None
    arr = _real(name, value)
    if np.isnan(arr).any():
        raise InvalidProblemError(name, "contains NaN")
    if not allow_inf and not np.isfinite(arr).all():
        raise InvalidProblemError(name, "contains inf")
    try:
        arr = np.broadcast_to(arr, (T, n)) if arr.ndim < 2 else arr
    except ValueError as err:
        raise InvalidProblemError(name, f"expected scalar, ({n},) or ({T}, {n}), got "
                                  f"{np.shape(value)}") from err
    if arr.shape != (T, n):
        raise InvalidProblemError(name, f"expected scalar, ({n},) or ({T}, {n}), got {arr.shape}")
    return np.ascontiguousarray(arr)


def _spacing_report(t: np.ndarray, dt: float) -> str:
    """Where the spacing of ``t`` departs most from ``dt``, for messages."""
    d = np.diff(t)
    k = int(np.argmax(np.abs(d - dt)))
    return (f"the spacing ranges from {d.min():.10g} s to {d.max():.10g} s (sample {k + 2} "
            f"is {d[k]:.10g} s after sample {k + 1})")


def uniform_sample_period(t, rtol: float = PERIOD_RTOL) -> float:
    """The sample period [s] of uniformly spaced times ``t``: ``(t[-1] - t[0]) / (T - 1)``.

    Parameters
    ----------
    t : (T,) [s], ``T >= 2``
    rtol : float
        Largest relative deviation of a spacing ``t[k+1] - t[k]`` from the period.

    Raises
    ------
    InvalidProblemError
        (argument ``t``) Fewer than two samples, times that are not finite or not increasing,
        or a spacing further than ``rtol`` from the period; the message gives the range of
        the spacing and the sample where it departs most.
    """
    t = _as_finite("t", t, "(T,)", 1)
    if t.shape[0] < 2:
        raise InvalidProblemError("t", f"a sample period needs at least 2 samples, got "
                                  f"{t.shape[0]}")
    dt = float(t[-1] - t[0]) / (t.shape[0] - 1)
    if not dt > 0 or (np.diff(t) <= 0).any():
        raise InvalidProblemError("t", "the times are not increasing")
    if np.abs(np.diff(t) - dt).max() > rtol * dt:
        raise InvalidProblemError("t", f"not uniformly sampled: {_spacing_report(t, dt)}; "
                                  f"a sample period needs every spacing within {rtol:g} of "
                                  f"the mean {dt:.10g} s")
    return dt


def _check_period(value, t: np.ndarray | None) -> float | None:
    """``sample_period`` as a float (``None`` stays ``None``), checked against ``t``."""
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        raise InvalidProblemError("sample_period", f"must be a number [s], got {value!r}")
    dt = float(value)
    if not (np.isfinite(dt) and dt > 0):
        raise InvalidProblemError("sample_period", f"must be finite and > 0 [s], got {dt}")
    if t is not None and t.shape[0] > 1:
        if np.abs(np.diff(t) - dt).max() > PERIOD_RTOL * dt:
            raise InvalidProblemError("sample_period", f"{dt:.10g} s disagrees with the times "
                                      f"t: {_spacing_report(t, dt)}")
    return dt


def _check_rank(J: np.ndarray, rank_tol: float = 1e-10) -> None:
    """Raise unless every ``J_t`` has rank 6 (relative tolerance ``rank_tol``)."""
    s = np.linalg.svd(J, compute_uv=False)
    zero = np.flatnonzero(s[:, 0] == 0)
    if zero.size:
        raise InvalidProblemError("J", f"all zero at sample {int(zero[0]) + 1}: no leg acts "
                                  f"on the platform")
    rel = s[:, -1] / s[:, 0]
    bad = np.flatnonzero(rel < rank_tol)
    if bad.size:
        t = int(bad[0])
        raise InvalidProblemError("J", f"rank below 6 at sample {t + 1} (sigma_min/sigma_max "
                                  f"= {rel[t]:.3g}): the legs cannot supply every wrench")


def least_norm_solution(J: np.ndarray, r: np.ndarray) -> np.ndarray:
    r"""The least-norm :math:`x_t` with :math:`J_t x_t = r_t` for every sample,
    :math:`J_t^\top (J_t J_t^\top)^{-1} r_t`, by batched 6 x 6 solves (no SVD).

    Parameters
    ----------
    J : (T, 6, n)
    r : (T, 6)

    Returns
    -------
    (T, n)
    """
    JJt = np.einsum("tin,tjn->tij", J, J)
    return np.einsum("tin,ti->tn", J, np.linalg.solve(JJt, r[..., None])[..., 0])


def null_space_split(J: np.ndarray, b: np.ndarray, rank_tol: float = 1e-10):
    r"""Split every sample's solution set as :math:`\tau_t = C_{2,t} + C_{1,t} x_t` (Eq. 25).

    Parameters
    ----------
    J : (T, 6, n)
    b : (T, 6)

    Returns
    -------
    C2 : (T, n) [N]
        Least-norm (Moore--Penrose) solution :math:`J_t^+ b_t`.
    C1 : (T, n, n - 6)
        Orthonormal basis of :math:`\ker J_t` (columns).
    sigma_min : (T,)
        Smallest singular value of each ``J_t``.

    Raises
    ------
    InvalidProblemError
        If some ``J_t`` has rank below 6 (relative tolerance ``rank_tol``).
    """
    U, s, Vt = np.linalg.svd(J, full_matrices=True)
    with np.errstate(divide="ignore", invalid="ignore"):
        rel = np.where(s[:, 0] > 0, s[:, -1] / s[:, 0], 0.0)
    bad = np.flatnonzero(rel < rank_tol)
    if bad.size:
        raise InvalidProblemError("J", f"rank deficient at sample {int(bad[0]) + 1} "
                                  f"(sigma_min/sigma_max = {rel[bad[0]]:.3g})")
    coeff = np.einsum("tij,ti->tj", U, b) / s
    C2 = np.einsum("tjk,tj->tk", Vt[:, :6, :], coeff)
    C1 = np.transpose(Vt[:, 6:, :], (0, 2, 1))
    return C2, np.ascontiguousarray(C1), s[:, -1]


@dataclass(frozen=True)
class AllocationProblem:
    r"""Validated force-allocation problem.

    Parameters
    ----------
    J : (T, 6, n)
        Leg unit wrenches per sample (see module docstring).
    b : (T, 6) [N, N·m]
        Required wrench per sample.
    lower, upper : float, (n,) or (T, n) [N], optional
        Force bounds ``lower <= tau_t <= upper`` (may be asymmetric, ``±inf`` allowed).
    max_mutation : float, (n,) or (T, n) [N], optional
        Per-leg mutation bound ``|tau_tk - tau_(t-1)k| <= max_mutation_k`` for ``t >= 1``.
    t : (T,) [s], optional
        Sample times (only carried along, for output files).
    sample_period : float [s], optional
        Time between samples, ``None`` when unknown. It converts rates to per-sample values
        (``allocate(..., w_rate=..., max_rate=...)``) and the results' mutations to N/s. With
        ``t`` given, every spacing of ``t`` must be within :data:`PERIOD_RTOL` of it
        (:func:`uniform_sample_period` gives the period of uniform times).

    Notes
    -----
    Validation raises :class:`~allocator.errors.InvalidProblemError` naming the argument and,
    where there is one, the sample (counted from 1: sample ``k`` is index ``k - 1``). Every
    array must hold real numbers (integers or floats; complex values, strings and objects are
    rejected), ``J`` and ``b`` must be finite, and every ``J_t`` must have rank 6 (an all-zero
    or rank-deficient ``J_t`` cannot supply every wrench). Bounds that are inconsistent with
    each other (``lower > upper``) are rejected here, bounds that are inconsistent with the
    dynamics are detected by :meth:`check_bounds`.
    """

    J: np.ndarray
    b: np.ndarray
    lower: np.ndarray | None = None
    upper: np.ndarray | None = None
    max_mutation: np.ndarray | None = None
    t: np.ndarray | None = None
    sample_period: float | None = None
    _meta: dict = field(default_factory=dict, repr=False, compare=False)

    def __post_init__(self):
        J = _as_finite("J", self.J, "(T, 6, n)", 3)
        if J.shape[1] != 6 or J.shape[2] < 6 or J.shape[0] < 1:
            raise InvalidProblemError("J", f"expected shape (T, 6, n) with n >= 6, got {J.shape}")
        T, _, n = J.shape
        _check_rank(J)
        b = _as_finite("b", self.b, "(T, 6)", 2)
        if b.shape != (T, 6):
            raise InvalidProblemError("b", f"expected shape ({T}, 6) to match J, got {b.shape}")
        lower = _leg_vector("lower", self.lower, T, n, allow_inf=True)
        upper = _leg_vector("upper", self.upper, T, n, allow_inf=True)
        if lower is not None and upper is not None and (lower > upper).any():
            t0, k0 = (int(i) for i in np.argwhere(lower > upper)[0])
            raise InvalidProblemError("lower", f"lower > upper at sample {t0 + 1}, leg {k0 + 1}")
        if lower is not None and np.isposinf(lower).any():
            raise InvalidProblemError("lower", "contains +inf")
        if upper is not None and np.isneginf(upper).any():
            raise InvalidProblemError("upper", "contains -inf")
        mm = _leg_vector("max_mutation", self.max_mutation, T, n, allow_inf=True)
        if mm is not None and (mm <= 0).any():
            raise InvalidProblemError("max_mutation", "must be > 0")
        tt = None
        if self.t is not None:
            tt = _as_finite("t", self.t, "(T,)", 1)
            if tt.shape != (T,):
                raise InvalidProblemError("t", f"expected shape ({T},), got {tt.shape}")
        object.__setattr__(self, "J", np.ascontiguousarray(J))
        object.__setattr__(self, "b", np.ascontiguousarray(b))
        object.__setattr__(self, "lower", lower)
        object.__setattr__(self, "upper", upper)
        object.__setattr__(self, "max_mutation", mm)
        object.__setattr__(self, "t", tt)
        object.__setattr__(self, "sample_period", _check_period(self.sample_period, tt))

    # ------------------------------------------------------------------ sizes
    @property
    def n_samples(self) -> int:
        """Number of samples ``T``."""
        return self.J.shape[0]

    @property
    def n_forces(self) -> int:
        """Number of legs ``n``."""
        return self.J.shape[2]

    @property
    def n_redundant(self) -> int:
        """Degree of redundancy ``n - 6``."""
        return self.n_forces - 6

    @property
    def has_bounds(self) -> bool:
        """Whether any finite force bound is set."""
        lo = self.lower is not None and np.isfinite(self.lower).any()
        up = self.upper is not None and np.isfinite(self.upper).any()
        return bool(lo or up)

    # ------------------------------------------------------------ derived data
    @cached_property
    def _split(self):
        return null_space_split(self.J, self.b)

    @property
    def least_norm(self) -> np.ndarray:
        """Moore--Penrose forces ``C2``: ``(T, n)`` [N]."""
        return self._split[0]

    @property
    def null_basis(self) -> np.ndarray:
        """Orthonormal null-space bases ``C1``: ``(T, n, n - 6)``."""
        return self._split[1]

    @cached_property
    def force_scale(self) -> float:
        """A force unit for scaling solvers [N]: the peak least-norm force (at least 1 N).

        Computed from :math:`J_t^\top (J_t J_t^\top)^{-1} b_t` (batched 6 x 6 solves), so that
        asking for the scale does not pay for the null-space split (an SVD per sample), which a
        coarse solve of a long trajectory never needs on the fine grid.
        """
        return float(max(np.abs(least_norm_solution(self.J, self.b)).max(), 1.0))

    def sample(self, t: int) -> AllocationProblem:
        """The one-sample problem at index ``t`` (bounds kept, mutation bound dropped)."""
        return AllocationProblem(
            self.J[t : t + 1], self.b[t : t + 1],
            None if self.lower is None else self.lower[t : t + 1],
            None if self.upper is None else self.upper[t : t + 1],
        )

    # ------------------------------------------------------------ verification
    def dynamics_residual(self, forces: np.ndarray) -> np.ndarray:
        """``max_i |(J_t tau_t - b_t)_i|`` per sample, ``(T,)`` [N or N·m]."""
        r = np.einsum("tin,tn->ti", self.J, forces) - self.b
        return np.max(np.abs(r), axis=1)

    def bound_violation(self, forces: np.ndarray) -> float:
        """Largest violation of the force bounds [N] (0 when none is set or all hold)."""
        v = 0.0
        if self.lower is not None:
            v = max(v, float(np.max(self.lower - forces, initial=0.0)))
        if self.upper is not None:
            v = max(v, float(np.max(forces - self.upper, initial=0.0)))
        return v

    def mutation_violation(self, forces: np.ndarray) -> float:
        """Largest violation of the per-leg mutation bound [N] (0 when unset)."""
        if self.max_mutation is None or forces.shape[0] < 2:
            return 0.0
        d = np.abs(np.diff(forces, axis=0)) - self.max_mutation[1:]
        return float(max(d.max(), 0.0))

    def check_bounds(self) -> None:
        """Raise :class:`InfeasibleError` if some sample admits no force within the bounds.

        Each sample is checked alone by a small LP minimising the largest bound violation;
        the error names the first infeasible sample and its least violation [N].
        """
        if not self.has_bounds:
            return
        from .feasibility import least_bound_violation

        viol = least_bound_violation(self)
        tol = 1e-7 * self.force_scale
        bad = np.flatnonzero(viol > tol)
        if bad.size:
            t0 = int(bad[0])
            raise InfeasibleError(
                f"force bounds infeasible: first at sample {t0 + 1}, least violation "
                f"{viol[t0]:.6g} N ({bad.size} infeasible samples)", sample=t0,
                violation=float(viol[t0]))
