"""Solver backends for :class:`~allocator.formulations.program.LinearProgram`.

Each backend module turns a program into a :class:`RawSolution` and maps its native status to
:class:`~allocator.result.Status`. A backend is registered only when its package imports. The
built-in backends (Clarabel, HiGHS, linprog) are imported on the first call of
:func:`solve_lp` or :func:`available_lp_backends`, so that a process that never solves a
general LP does not pay for their imports.
"""

from __future__ import annotations

from ._base import RawSolution, available_lp_backends, register_lp_backend, solve_lp

__all__ = ["RawSolution", "available_lp_backends", "register_lp_backend", "solve_lp"]
