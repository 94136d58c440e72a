"""Memory estimates of the model and of the inverse dynamics, checked before they are built.

A layout or a trajectory that cannot fit in the machine's memory is refused with a
:class:`~dynamics.errors.ConfigError` that states the estimate, instead of letting the
process run out of memory. The estimates are upper estimates per leg and per leg-sample
(Python objects and arrays of the model, ``J`` and its temporaries).
"""

from __future__ import annotations

import os

from .errors import ConfigError

__all__ = ["physical_memory", "model_memory", "inverse_dynamics_memory", "check_memory",
           "format_bytes"]

MODEL_BYTES_PER_LEG = 8192.0
"""Upper estimate of the model's memory per leg (its arrays and their JSON form)."""
DYNAMICS_BYTES_PER_LEG_SAMPLE = 1024.0
"""Upper estimate of the inverse dynamics' memory per leg and sample (``J``, the leg
kinematics kept with it, and the chunk's temporaries)."""


def physical_memory() -> float | None:
    """Physical memory of the machine [bytes], or ``None`` where it is not reported."""
    try:
        return float(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))
    except (AttributeError, ValueError, OSError):  # not POSIX, or not reported
        return None


def format_bytes(size: float) -> str:
    """``size`` in B, kB, MB, GB, TB or PB (powers of 1000), three significant digits."""
    for unit in ("B", "kB", "MB", "GB", "TB"):
        if abs(size) < 1000.0:
            return f"{size:.3g} {unit}"
        size /= 1000.0
    return f"{size:.3g} PB"


def model_memory(n_legs: int) -> float:
    """Estimated memory [bytes] of a model with ``n_legs`` legs."""
    return MODEL_BYTES_PER_LEG * float(n_legs)


def inverse_dynamics_memory(n_legs: int, n_samples: int) -> float:
    """Estimated memory [bytes] of the inverse dynamics of ``n_samples`` samples."""
    return DYNAMICS_BYTES_PER_LEG_SAMPLE * float(n_legs) * float(n_samples)


def check_memory(estimate: float, what: str, key: str, limit: float | None = None) -> None:
    """Raise :class:`ConfigError` (``key``) if ``estimate`` [bytes] exceeds ``limit``
    (default: the machine's physical memory; no check where it is not reported)."""
    limit = physical_memory() if limit is None else float(limit)
    if limit is not None and estimate > limit:
        raise ConfigError(key, f"{what} needs an estimated {format_bytes(estimate)}, more "
                          f"than the {format_bytes(limit)} of memory allowed")
