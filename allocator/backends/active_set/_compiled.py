"""numba for the active-set kernels: available with the core install, compiled on first use and
cached on disk (about 10 s once, then loaded)."""

from __future__ import annotations

try:
    import numba
except ImportError:  # pragma: no cover - exercised only without numba
    numba = None

__all__ = ["AVAILABLE", "njit"]

AVAILABLE = numba is not None
"""Whether the compiled solver can run (otherwise the step allocator uses DAQP)."""

_OPTIONS = dict(nogil=True, cache=True, error_model="numpy", fastmath={"reassoc", "contract"})


def njit(fn):
    """Compile ``fn`` with the kernels' options (or leave it as Python without numba)."""
    return numba.njit(**_OPTIONS)(fn) if AVAILABLE else fn
