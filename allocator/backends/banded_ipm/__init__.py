r"""Primal-dual interior-point method for block-banded ("staged") LPs.

Solves the :class:`~allocator.formulations.staged.StagedLP`

.. math::
    \min_{z}\; c^\top z \quad\text{s.t.}\quad A z + w = e,\; w \ge 0,
    \qquad z = (y_0, \dots, y_{T-1}, s),

whose rows of sample ``t`` read :math:`G_t y_t + F_t y_{t-1} + g_t s`. Its dual is
:math:`\max_\lambda -e^\top\lambda` s.t. :math:`A^\top\lambda + c = 0,\ \lambda \ge 0`.

Each Mehrotra predictor-corrector iteration solves the normal equations :math:`A^\top D A\, \Delta z
= r` with :math:`D = \Lambda W^{-1}`. Without the column of ``s`` the matrix is block-tridiagonal
(blocks ``p x p``); it is factored by a block Cholesky (compiled kernels, or LAPACK/BLAS per block
for large blocks; the numpy path assembles LAPACK banded storage, bandwidth ``2p - 1``, for
``dpbtrf``). The column of ``s`` (an arrow) is eliminated by a Schur complement: one extra
right-hand side per factorisation. The factor is not regularised beyond rounding
(``Settings.ipm_factor_reg``); it preconditions an iterative refinement of every late Newton
direction against the unreduced system (:func:`.directions.kkt_refine`), which keeps the dual
residual near 1e-14 however long the trajectory. Cost per iteration is :math:`O(T (r p^2 + p^3))`.

The reported ``dual_objective`` is the dual objective of a multiplier made exactly dual
feasible (to rounding) by a final weighted projection when that succeeds (``certified``);
callers with a leg structure build a valid bound from the multipliers themselves
(:func:`~allocator.formulations.staged.trajectory_dual_bound`).

The package is laid out by concern, each module importing only those below it:

======================  ===========================================================
``solve``               :func:`solve_staged`: penalty re-solves, then the continuation
``continuation``        the continuation with the global scalar fixed
``mehrotra``            one interior-point solve: measure, keep, stop, step
``directions``          Newton directions, correctors, KKT refinement, the start
``endgame``             projected and purified multipliers, the certified dual
``operators``           numpy products with ``A``, ``A^T``, ``A^T D A``; operator choice
``factor``              banded LAPACK Cholesky (numpy path), solves with a factor
``leg_kernels``         compiled products for leg-structured LPs
``block_cholesky``      compiled (or per-block LAPACK) block Cholesky
``elementwise``         compiled elementwise steps beside their numpy twins
``compiled``            numba availability, compile options, the kernel-cache marker
``solution``            :class:`StagedSolution`, :class:`Certificate`, iterate records
======================  ===========================================================
"""

from __future__ import annotations

from .compiled import kernels_cached
from .solution import Certificate, StagedSolution
from .solve import solve_staged

__all__ = ["Certificate", "StagedSolution", "kernels_cached", "solve_staged"]
