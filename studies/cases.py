"""The content key of a case: what changes the answer, and nothing else.

A case's key is the SHA-256 of the canonical JSON of every input that changes its answer: the
model (all its parameters), the trajectory (a digest of its arrays), the bounds, the methods
and their parameters, the solver settings, the version of ``mcpm-alloc`` and the version of
the study's own row format (:data:`SCHEMA`). Two runs that agree on all of them share the
cached answer; a change of any one of them computes the case again.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
from functools import cache
from importlib import metadata

import numpy as np

__all__ = ["SCHEMA", "canonical_json", "case_key", "array_digest", "package_version",
           "settings_dict"]

SCHEMA = 1
"""Version of the rows the studies compute; raised when a row's meaning changes."""


@cache
def package_version() -> str:
    """The installed version of ``mcpm-alloc`` (``"unknown"`` when not installed)."""
    try:
        return metadata.version("mcpm-alloc")
    except metadata.PackageNotFoundError:
        return "unknown"


def _plain(value):
    """``value`` as JSON data: numpy scalars and arrays as Python values, dataclasses and
    tuples as their fields and lists, non-finite floats as strings."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: _plain(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, np.ndarray):
        return _plain(value.tolist())
    if isinstance(value, np.generic):
        return _plain(value.item())
    if isinstance(value, float) and not math.isfinite(value):
        return repr(value)
    return value


def canonical_json(data) -> str:
    """Sorted keys, no spaces, floats by ``repr`` (exact), non-finite floats as strings."""
    return json.dumps(_plain(data), sort_keys=True, separators=(",", ":"), allow_nan=False)


def case_key(data) -> str:
    """SHA-256 (hex) of :func:`canonical_json` of ``data`` with :data:`SCHEMA` and the package
    version added."""
    full = {"data": data, "schema": SCHEMA, "mcpm_alloc": package_version()}
    return hashlib.sha256(canonical_json(full).encode()).hexdigest()


def array_digest(*arrays) -> str:
    """SHA-256 (hex) of the shapes and float64 bytes of ``arrays``."""
    h = hashlib.sha256()
    for a in arrays:
        a = np.ascontiguousarray(np.asarray(a, dtype=float))
        h.update(repr(a.shape).encode())
        h.update(a.tobytes())
    return h.hexdigest()


def settings_dict(settings) -> dict:
    """Every field of an :class:`allocator.Settings` as JSON data."""
    return _plain(settings)
