r"""The geometric path of a trajectory, its dynamics along the path, and a re-timing.

A trajectory's path is ``q(s)``, ``s`` in ``[0, 1]``: its samples with their rates and
accelerations, a quintic Hermite in the normalised time ``s = (t - t_0) / (t_N - t_0)``
(``q_s = T qd``, ``q_ss = T^2 qdd``). Along it, with ``qd = q_s s'`` and
``qdd = q_s s'' + q_ss s'^2``, the inverse dynamics is exactly

.. math:: J(s) \tau = a(s) s'' + b(s) s'^2 + c(s)

(``b`` of :func:`dynamics.inverse_dynamics` is affine in the accelerations and quadratic in the
rates), so three evaluations give ``a``, ``b`` and ``c`` (:func:`path_dynamics`). A
parametrisation ``s(t)`` on a grid gives back a trajectory (:func:`retime`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.interpolate import BPoly

from .errors import TrajectoryError
from .inverse import inverse_dynamics
from .trajectory import Trajectory

__all__ = ["Path", "path_of", "path_dynamics", "retime"]


@dataclass(frozen=True)
class Path:
    """``q(s)`` and its first two derivatives in ``s`` (see the module docstring).

    Attributes
    ----------
    poly : scipy.interpolate.BPoly
    span : float [s]
        The trajectory's duration (``s = 1`` at its end).
    """

    poly: object
    span: float

    def __call__(self, s):
        """``(q, q_s, q_ss)`` at ``s`` (k,) -> three (k, 6)."""
        s = np.atleast_1d(np.asarray(s, dtype=float))
        return self.poly(s), self.poly(s, 1), self.poly(s, 2)


def path_of(traj: Trajectory) -> Path:
    """The path of ``traj`` (at least two samples)."""
    if len(traj) < 2:
        raise TrajectoryError("a path needs at least 2 samples")
    span = float(traj.t[-1] - traj.t[0])
    s = (traj.t - traj.t[0]) / span
    y = np.stack([traj.q, traj.qd * span, traj.qdd * span**2], axis=1)
    return Path(BPoly.from_derivatives(s, y), span)


def path_dynamics(model, path: Path, s):
    """``(J (N, 6, n), a, b, c (N, 6))`` along ``path`` at the grid ``s`` (N,)."""
    q, qs, qss = path(s)
    N = q.shape[0]
    zero = np.zeros_like(q)
    # three evaluations: at rest (c), unit acceleration at rest (a + c), unit rate (b + c)
    Q = np.concatenate([q, q, q])
    QD = np.concatenate([zero, zero, qs])
    QDD = np.concatenate([zero, qs, qss])
    dyn = inverse_dynamics(model, Trajectory(np.arange(3.0 * N), Q, QD, QDD))
    c = dyn.b[:N]
    return dyn.J[:N], dyn.b[N:2 * N] - c, dyn.b[2 * N:] - c, c


def retime(path: Path, s, x, u, t) -> Trajectory:
    """The trajectory of the parametrisation ``s'^2 = x`` at the grid ``s`` and times ``t``
    (N,), with ``s'' = u`` (N - 1,) over each interval (the last grid point takes the last
    interval's)."""
    q, qs, qss = path(s)
    sd = np.sqrt(np.maximum(np.asarray(x, float), 0.0))
    sdd = np.append(np.asarray(u, float), u[-1])
    return Trajectory(np.asarray(t, float), q, qs * sd[:, None],
                      qs * sdd[:, None] + qss * (sd**2)[:, None])
