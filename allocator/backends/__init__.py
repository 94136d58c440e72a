"""Solver backends: the banded interior-point method (:mod:`.banded_ipm`) for the block-banded
trajectory LPs, and the general LP backends (Clarabel, HiGHS, linprog) for any
:class:`~allocator.formulations.program.LinearProgram`.

Each general backend turns a program into a :class:`RawSolution` and maps its native status
to :class:`~allocator.result.Status`; :mod:`.registry` names them in a static table and imports
one on its first solve.
"""

from __future__ import annotations

from .raw import RawSolution
from .registry import available_lp_backends, register_lp_backend, solve_lp

__all__ = ["RawSolution", "available_lp_backends", "register_lp_backend", "solve_lp"]
