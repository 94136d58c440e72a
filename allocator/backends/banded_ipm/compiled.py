"""Whether the compiled (numba) kernels exist, how they are compiled, and whether they are cached.

numba is optional: without it the IPM runs its numpy/LAPACK twins of every kernel. The kernels
are compiled with ``cache=True`` on first use (about 10 s) and loaded from numba's on-disk
cache afterwards. Whether that cache is warm is told by a marker file of our own, written
beside numba's cache files once a solve has run the compiled kernels: its name carries a hash
of the kernels' source and of the numba and Python versions, so a change of either makes it
stale.
"""

from __future__ import annotations

import functools
import hashlib
import logging
import os
import platform
import sys
from pathlib import Path

__all__ = ["AVAILABLE", "JIT", "kernels_cached", "mark_compiled"]

log = logging.getLogger(__name__)

try:
    import numba
except ImportError:  # pragma: no cover - exercised only without numba
    numba = None

AVAILABLE = numba is not None
"""Whether numba is installed (the compiled kernels can be used)."""

JIT = dict(nogil=True, cache=True, fastmath={"reassoc", "contract"}, error_model="numpy")
"""Options of every compiled kernel: released GIL, on-disk cache, reductions that LLVM may
reassociate and contract to FMA (no finite-math assumptions: NaN tests stay exact)."""

_SOURCES = ("elementwise.py", "leg_kernels.py", "block_cholesky.py")
"""The modules whose compiled functions the marker vouches for."""


@functools.cache
def _digest() -> str:
    """Hash of the kernels' source and of the numba and Python versions (read once)."""
    here = Path(__file__).resolve().parent
    digest = hashlib.sha256()
    for name in _SOURCES:
        digest.update((here / name).read_bytes())
    digest.update(f"{numba.__version__} {sys.version} {platform.machine()}".encode())
    return digest.hexdigest()[:16]


def _marker() -> Path | None:
    """Path of the marker file (``None`` without numba)."""
    if numba is None:
        return None
    here = Path(__file__).resolve().parent
    cache_dir = os.environ.get("NUMBA_CACHE_DIR") or str(here / "__pycache__")
    return Path(cache_dir) / f"mcpm-kernels-{_digest()}.compiled"


def kernels_cached() -> bool:
    """Whether the compiled kernels are known to be in numba's on-disk cache (``False`` before
    their first use after an install or a change of their source: the first solve then
    compiles them, about 10 s). Without numba there is nothing to compile (``True``)."""
    marker = _marker()
    return marker is None or marker.exists()


def mark_compiled() -> None:
    """Record that the compiled kernels have run (and so are cached); a read-only install
    leaves no marker, which only costs a needless note on the next cold start."""
    marker = _marker()
    if marker is None or marker.exists():
        return
    try:
        marker.parent.mkdir(parents=True, exist_ok=True)
        marker.touch()
    except OSError as err:  # pragma: no cover - read-only install
        log.debug("cannot write the kernel-cache marker %s: %s", marker, err)
