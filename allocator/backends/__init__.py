"""Solver backends for :class:`~allocator.formulations.program.LinearProgram`.

Each backend module turns a program into a :class:`RawSolution` and maps its native status to
:class:`~allocator.result.Status`. A backend is registered only when its package imports.
"""

from __future__ import annotations

from ._base import RawSolution, available_lp_backends, register_lp_backend, solve_lp

__all__ = ["RawSolution", "available_lp_backends", "register_lp_backend", "solve_lp"]

from . import _clarabel, _highs, _scipy  # noqa: E402,F401  (registration side effects)
