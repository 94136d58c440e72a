"""Figures of merit of a force history (docs/conventions.md).

All functions take forces ``F`` of shape ``(T, n)`` [N], one row per sample.
"""

from __future__ import annotations

import numpy as np

__all__ = ["peak_force", "mutation", "penalty_values", "trajectory_metrics"]


def peak_force(F: np.ndarray) -> np.ndarray:
    r"""Largest leg force per sample, :math:`H_t = \max_k |F_{tk}|`.

    Returns ``(T,)`` [N].
    """
    F = np.asarray(F, dtype=float)
    return np.max(np.abs(F), axis=1)


def mutation(F: np.ndarray) -> np.ndarray:
    r"""Force mutation per sample, :math:`U_t = \max_k |F_{tk} - F_{t-1,k}|`.

    Returns ``(T,)`` [N]; ``U_0`` is not defined and is returned as 0 (it never enters a
    maximum, all mutations being non-negative).
    """
    F = np.asarray(F, dtype=float)
    U = np.zeros(F.shape[0])
    if F.shape[0] > 1:
        U[1:] = np.max(np.abs(np.diff(F, axis=0)), axis=1)
    return U


def penalty_values(F: np.ndarray, w: float) -> np.ndarray:
    r"""Per-sample penalty value :math:`V_t = H_t + w U_t` (:math:`V_0 = H_0`). ``(T,)`` [N]."""
    return peak_force(F) + w * mutation(F)


def trajectory_metrics(F: np.ndarray, w: float = 0.0) -> dict[str, float]:
    """``H = max_t H_t``, ``U = max_t U_t``, ``V = max_t V_t`` and ``sum_V = sum_t V_t`` [N]."""
    H_t = peak_force(F)
    U_t = mutation(F)
    V_t = H_t + w * U_t
    return {"H": float(H_t.max()), "U": float(U_t.max()), "V": float(V_t.max()),
            "sum_V": float(V_t.sum())}
