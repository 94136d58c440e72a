"""Elementwise steps of the interior-point iteration: compiled (numba) and their numpy twins.

Each public helper below is the compiled kernel when numba is installed and its numpy twin
(``numpy_<name>``, the same formula in array notation) otherwise; the twins are also what the
tests compare the kernels against. The compiled versions fuse a step into one pass over the
rows instead of several numpy temporaries.
"""

from __future__ import annotations

import numpy as np

from .compiled import AVAILABLE
from .compiled import JIT as _JIT

__all__ = ["step_lengths", "direction_rhs", "direction_duals", "residual_stats", "affine_mu",
           "combined_target", "corrector_target", "advance", "step_to_boundary",
           "numpy_step_lengths", "numpy_direction_rhs", "numpy_direction_duals",
           "numpy_residual_stats", "numpy_affine_mu", "numpy_combined_target",
           "numpy_corrector_target", "numpy_advance"]

_CENTRING_BAND = (0.1, 10.0)
"""Gondzio's corrector pulls each complementarity product into this band around the target
(and its correction is floored at minus the upper end)."""


# ---------------------------------------------------------------------------- numpy twins
def step_to_boundary(v: np.ndarray, dv: np.ndarray) -> float:
    """Largest ``a`` with ``v + a dv >= 0`` (``inf`` if none bounds it)."""
    ratio = np.divide(-v, dv, out=np.full_like(v, np.inf), where=dv < 0)
    return float(ratio.min())


def numpy_step_lengths(w, dw, lam, dl) -> tuple[float, float]:
    """Largest ``a_p``, ``a_d`` with ``w + a_p dw >= 0``, ``lam + a_d dl >= 0``."""
    return step_to_boundary(w, dw), step_to_boundary(lam, dl)


def numpy_direction_rhs(D, rc, lam, rp):
    """``q = D (rc / lam - rp)``."""
    return D * (rc / lam - rp)


def numpy_direction_duals(D, Adz, q, rc, w, lam):
    """``dl = D A dz - q`` and ``dw = (-rc - w dl) / lam``."""
    dl = D * Adz - q
    return dl, (-rc - w * dl) / lam


def numpy_residual_stats(Az, w, e, lam):
    """``rp = A z + w - e`` and ``(max |rp|, e . lam, w . lam)``."""
    rp = Az + w - e
    return rp, float(np.max(np.abs(rp))), float(np.sum(e * lam)), float(np.sum(w * lam))


def numpy_affine_mu(w, dw, lam, dl, ap, ad) -> float:
    """``sum((w + ap dw) (lam + ad dl))``."""
    return float(np.sum((w + ap * dw) * (lam + ad * dl)))


def numpy_combined_target(w, lam, dw, dl, shift):
    """Mehrotra's complementarity target ``w lam + dw dl - shift``."""
    return w * lam + dw * dl - shift


def numpy_corrector_target(w, dw, lam, dl, at, target, rc):
    """Gondzio's corrected target (see :data:`_CENTRING_BAND`)."""
    lo, hi = _CENTRING_BAND
    v = (w + at * dw) * (lam + at * dl)
    return rc - np.maximum(np.clip(v, lo * target, hi * target) - v, -hi * target)


def numpy_advance(v, dv, a, floor=1e-300):
    """``max(v + a dv, floor)`` (a fresh array); ``None`` if not finite."""
    v = v + a * dv
    return np.maximum(v, floor) if np.isfinite(v).all() else None


# ------------------------------------------------------------------------------ compiled
if AVAILABLE:
    import numba as nb

    @nb.njit(**_JIT)
    def _step_lengths(w, dw, lam, dl):  # pragma: no cover - compiled
        ap = np.inf
        ad = np.inf
        for i in range(w.size):
            if dw[i] < 0.0:
                r = -w[i] / dw[i]
                if r < ap:
                    ap = r
            if dl[i] < 0.0:
                r = -lam[i] / dl[i]
                if r < ad:
                    ad = r
        return ap, ad


    @nb.njit(**_JIT)
    def _direction_rhs(D, rc, lam, rp, q):  # pragma: no cover - compiled
        for i in range(D.size):
            q[i] = D[i] * (rc[i] / lam[i] - rp[i])


    @nb.njit(**_JIT)
    def _direction_duals(D, Adz, q, rc, w, lam, dl, dw):  # pragma: no cover - compiled
        for i in range(D.size):
            v = D[i] * Adz[i] - q[i]
            dl[i] = v
            dw[i] = (-rc[i] - w[i] * v) / lam[i]


    def step_lengths(w, dw, lam, dl) -> tuple[float, float]:
        """Largest ``a_p``, ``a_d`` with ``w + a_p dw >= 0``, ``lam + a_d dl >= 0`` (``inf`` if
        unbounded)."""
        ap, ad = _step_lengths(w.ravel(), dw.ravel(), lam.ravel(), dl.ravel())
        return float(ap), float(ad)


    def direction_rhs(D, rc, lam, rp):
        """``q = D (rc / lam - rp)``."""
        q = np.empty_like(D)
        _direction_rhs(D.ravel(), rc.ravel(), lam.ravel(), rp.ravel(), q.ravel())
        return q


    def direction_duals(D, Adz, q, rc, w, lam):
        """``dl = D A dz - q`` and ``dw = (-rc - w dl) / lam``."""
        dl = np.empty_like(D)
        dw = np.empty_like(D)
        _direction_duals(
            D.ravel(),
            Adz.ravel(),
            q.ravel(),
            rc.ravel(),
            w.ravel(),
            lam.ravel(),
            dl.ravel(),
            dw.ravel(),
        )
        return dl, dw


    @nb.njit(**_JIT)
    def _residual_stats(Az, w, e, lam, rp):  # pragma: no cover - compiled
        pmax = 0.0
        el = 0.0
        wl = 0.0
        for i in range(Az.size):
            v = Az[i] + w[i] - e[i]
            rp[i] = v
            if abs(v) > pmax:
                pmax = abs(v)
            el += e[i] * lam[i]
            wl += w[i] * lam[i]
        return pmax, el, wl


    @nb.njit(**_JIT)
    def _affine_mu(w, dw, lam, dl, ap, ad):  # pragma: no cover - compiled
        acc = 0.0
        for i in range(w.size):
            acc += (w[i] + ap * dw[i]) * (lam[i] + ad * dl[i])
        return acc


    @nb.njit(**_JIT)
    def _combined_target(w, lam, dw, dl, shift, rc):  # pragma: no cover - compiled
        for i in range(w.size):
            rc[i] = w[i] * lam[i] + dw[i] * dl[i] - shift


    @nb.njit(**_JIT)
    def _corrector_target(w, dw, lam, dl, at, target, rc, out):  # pragma: no cover - compiled
        lo = _CENTRING_BAND[0] * target
        hi = _CENTRING_BAND[1] * target
        for i in range(w.size):
            v = (w[i] + at * dw[i]) * (lam[i] + at * dl[i])
            c = min(max(v, lo), hi) - v
            if c < -hi:
                c = -hi
            out[i] = rc[i] - c


    @nb.njit(**_JIT)
    def _advance(v, dv, a, floor):  # pragma: no cover - compiled
        ok = True
        for i in range(v.size):
            x = v[i] + a * dv[i]
            if not np.isfinite(x):
                ok = False
            v[i] = max(x, floor)
        return ok


    def residual_stats(Az, w, e, lam):
        """``rp = A z + w - e`` and ``(max |rp|, e . lam, w . lam)`` in one pass."""
        rp = np.empty_like(Az)
        pmax, el, wl = _residual_stats(Az.ravel(), w.ravel(), e.ravel(), lam.ravel(), rp.ravel())
        return rp, float(pmax), float(el), float(wl)


    def affine_mu(w, dw, lam, dl, ap, ad) -> float:
        """``sum((w + ap dw) (lam + ad dl))``."""
        return float(_affine_mu(w.ravel(), dw.ravel(), lam.ravel(), dl.ravel(), ap, ad))


    def combined_target(w, lam, dw, dl, shift):
        """Mehrotra's complementarity target ``w lam + dw dl - shift``."""
        rc = np.empty_like(w)
        _combined_target(w.ravel(), lam.ravel(), dw.ravel(), dl.ravel(), shift, rc.ravel())
        return rc


    def corrector_target(w, dw, lam, dl, at, target, rc):
        """Gondzio's corrected target: ``rc - (clip(v, 0.1 t, 10 t) - v)`` (the correction floored
        at ``-10 t``) with ``v = (w + at dw)(lam + at dl)`` (:data:`_CENTRING_BAND`)."""
        out = np.empty_like(rc)
        _corrector_target(
            w.ravel(), dw.ravel(), lam.ravel(), dl.ravel(), at, target, rc.ravel(), out.ravel()
        )
        return out


    def advance(v, dv, a, floor=1e-300):
        """``max(v + a dv, floor)`` in place (a fresh copy of ``v``); ``None`` if not finite."""
        v = np.array(v, copy=True)
        return v if _advance(v.ravel(), dv.ravel(), a, floor) else None
else:  # pragma: no cover - exercised only without numba
    step_lengths = numpy_step_lengths
    direction_rhs = numpy_direction_rhs
    direction_duals = numpy_direction_duals
    residual_stats = numpy_residual_stats
    affine_mu = numpy_affine_mu
    combined_target = numpy_combined_target
    corrector_target = numpy_corrector_target
    advance = numpy_advance
