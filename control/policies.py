r"""The allocation methods as policies of the closed loop (:class:`dynamics.closed_loop.Policy`).

At every control tick a policy gets ``J_t`` (6, n) and the controller's wrench command ``w``
(6,) and returns leg forces with ``J_t tau = w``:

============== ===========================================================================
``least_norm`` ``tau = J_t^+ w`` (Moore--Penrose)
``minmax``     :math:`\min \max_k |\tau_k|` within the force bounds, every tick on its own
``penalty``    the paper's step: :math:`\min H + w_h \sum_k |\tau_k - \tau_k^{prev}|` with the
               previous tick's forces fixed (the first tick min-max)
``mutation``   :math:`\min H` with :math:`|\tau_k - \tau_k^{prev}| \le K_h` per tick
``plan``       a whole-trajectory allocation (:func:`allocator.allocate`, horizon
               ``trajectory``) as feedforward, the rest of the wrench by the least change
               from it (:class:`dynamics.closed_loop.PlanPolicy`)
============== ===========================================================================

The optimising policies run :class:`allocator.StepAllocator` (the compiled active set), whose
every tick is certified. ``w`` and ``K`` are given per sample of the trajectory, as for
:func:`allocator.allocate`, and converted to the control tick at the same rates
(:func:`tick_weights`): the penalty means the same machine behaviour at any control rate.
After a leg is dropped its bounds are zero; the penalty step continues from the previous forces
with that leg at zero (the least change that takes up its load), the mutation-bounded step
restarts from min-max for one tick (taking up a leg's load is a jump no per-tick bound
admits). A tick at which the mutation bound cannot be met (the controller asks for a wrench
change faster than the bound allows, as after a failure) is solved without it, as min-max,
and counted (``relaxed`` in :meth:`StepPolicy.stats`).
"""

from __future__ import annotations

import numpy as np

from allocator import InfeasibleError, StepAllocator
from dynamics.closed_loop import LeastNormPolicy, PlanPolicy

__all__ = ["POLICIES", "StepPolicy", "make_policy", "tick_weights"]

POLICIES = ("least_norm", "minmax", "penalty", "mutation", "plan")
"""Allocation methods in the loop."""


def tick_weights(w: float, max_mutation: float | None, sample_period: float,
                 control_period: float) -> tuple[float, float | None]:
    """``(w_h, K_h)``: the penalty and the mutation bound per control tick from their values
    per trajectory sample, at equal rates (``w_h = w dt / h``, ``K_h = K h / dt``)."""
    r = sample_period / control_period
    return w * r, None if max_mutation is None else max_mutation / r


class StepPolicy:
    """A per-tick LP of :class:`allocator.StepAllocator` as a closed-loop policy.

    Parameters
    ----------
    name : str
    n : int
    w : float
        Penalty per tick (``0``: min-max).
    lower, upper : float or (n,) [N]
        Force bounds.
    max_mutation : float [N], optional
        Per-tick bound on each force's change.
    backend : str, optional
        :data:`allocator.step.SAMPLE_BACKENDS`; default the active set.
    """

    def __init__(self, name: str, n: int, w: float = 0.0, lower=-np.inf, upper=np.inf,
                 max_mutation=None, backend=None):
        self.name = name
        self.n = n
        self._lo = np.broadcast_to(np.asarray(lower, float), (n,)).copy()
        self._hi = np.broadcast_to(np.asarray(upper, float), (n,)).copy()
        self._alloc = StepAllocator(n, w=w, lower=self._lo, upper=self._hi,
                                    max_mutation=max_mutation, backend=backend)
        self._bounded = max_mutation is not None
        self._bounds: tuple | None = None  # per-call bounds once a leg is dropped
        self.relaxed = 0
        """Ticks solved without the mutation bound (it could not be met)."""
        self._refuted = 0  # infeasible attempts, which the allocator counts as fallbacks

    @property
    def fallbacks(self) -> int:
        """Ticks the active set could not certify (solved by DAQP)."""
        return self._alloc.fallbacks - self._refuted

    def stats(self) -> dict:
        """Counts of the run: ticks solved by the fallback backend, and without the
        mutation bound."""
        return {"fallbacks": self.fallbacks, "relaxed": self.relaxed}

    def __call__(self, k, t, J, w, out):
        lo, hi = (None, None) if self._bounds is None else self._bounds
        before = self._alloc.fallbacks
        try:
            self._alloc.step(J, w, lower=lo, upper=hi, out=out)
        except InfeasibleError:
            if not self._bounded:
                raise
            self._refuted += self._alloc.fallbacks - before
            self._alloc.reset()  # the bound cannot be met: min-max for this tick
            self._alloc.step(J, w, lower=lo, upper=hi, out=out)
            self.relaxed += 1

    def drop(self, leg: int) -> None:
        lo = self._lo if self._bounds is None else self._bounds[0]
        hi = self._hi if self._bounds is None else self._bounds[1]
        lo, hi = lo.copy(), hi.copy()
        lo[leg] = hi[leg] = 0.0
        self._bounds = (lo, hi)
        prev = self._alloc.previous
        if self._bounded or prev is None:
            self._alloc.reset()
        else:
            prev[leg] = 0.0
            self._alloc.set_previous(prev)


def make_policy(method: str, n: int, *, w: float = 500.0, max_mutation: float | None = None,
                lower=-np.inf, upper=np.inf, sample_period: float = 0.1,
                control_period: float = 1e-3, plan=None, backend=None):
    """The policy of ``method`` (:data:`POLICIES`).

    Parameters
    ----------
    method : str
    n : int
        Number of legs.
    w : float
        The paper's penalty per trajectory sample (``penalty``).
    max_mutation : float [N], optional
        Mutation bound per trajectory sample (``mutation``; required there).
    lower, upper : float or (n,) [N]
        Force bounds of the optimising policies.
    sample_period, control_period : float [s]
        The trajectory's sample period and the control period (to convert ``w`` and ``K``).
    plan : (t (T,), forces (T, n)), optional
        The whole-trajectory allocation (``plan``; required there).
    backend : str, optional
        Per-sample LP backend of the optimising policies.
    """
    w_h, k_h = tick_weights(w, max_mutation, sample_period, control_period)
    if method == "least_norm":
        return LeastNormPolicy(n)
    if method == "minmax":
        return StepPolicy("minmax", n, 0.0, lower, upper, backend=backend)
    if method == "penalty":
        return StepPolicy("penalty", n, w_h, lower, upper, backend=backend)
    if method == "mutation":
        if max_mutation is None:
            raise ValueError("the mutation-bounded step needs max_mutation")
        return StepPolicy("mutation", n, 0.0, lower, upper, max_mutation=k_h,
                          backend=backend)
    if method == "plan":
        if plan is None:
            raise ValueError("the plan policy needs a plan (t, forces)")
        t, forces = plan
        return PlanPolicy(t, forces)
    raise ValueError(f"unknown method {method!r}; one of {POLICIES}")
