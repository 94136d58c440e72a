r"""A factor of the banded IPM's normal matrix in leg space, cost :math:`O(T n^2 b)` instead of
:math:`O(T n^3)`: a route measured for large layouts (``python -m benchmarks.bench_routes``),
not used by the allocator, because it loses accuracy as the interior-point method converges
(below).

The normal matrix of a leg-structured :class:`~allocator.formulations.staged_lp.StagedLP`
(every row touches one leg ``k`` of sample ``t`` and ``t - 1``, the sample's ``q`` columns
``h_t, u_t`` and the global scalar ``s``) is :math:`N = \hat C^\top H \hat C` with
:math:`\hat C = \operatorname{blkdiag}_t(C_{1,t})`, :math:`H = \sum_i d_i \rho_i \rho_i^\top`
the Hessian in leg coordinates :math:`\xi_t = C_{1,t} x_t`. Solving :math:`N \Delta y = r` is
the equality-constrained system

.. math::
    H (\xi, q) + (Z \lambda, 0) = (C_1 r_x, r_q), \qquad Z_t^\top \xi_t = 0,
    \qquad \Delta x_t = C_{1,t}^\top \xi_t,

with :math:`Z_t` an orthonormal basis of the complement of :math:`C_{1,t}` (six columns). In
``H`` each leg's forces are coupled only to themselves along time: one tridiagonal
``T x T`` matrix :math:`Q_k` per leg. Eliminating :math:`\xi` leaves the multipliers
:math:`\lambda_t` and :math:`q_t` (``b = 6 + nq`` per sample) with the quasi-definite matrix
:math:`K = B^\top Q^{-1} B - \operatorname{diag}(H_{qq}, 0)`. :math:`Q_k^{-1}` is
semiseparable, :math:`(Q_k^{-1})_{ts} = \prod_{r=t}^{s-1}\theta_{kr}\,(Q_k^{-1})_{ss}`, so
``K``'s off-diagonal blocks are :math:`P_t^\top \operatorname{diag}(\prod\theta) R_s` with
``n x b`` generators. Its block LDL^T runs in time order with an ``n x n`` state
:math:`\Sigma_t` that is scaled by :math:`\Theta` and updated by a rank-``b`` product per
sample: :math:`O(n^2 b)` a sample, no ``n x n`` factorisation (the block Cholesky of the
null-space blocks costs :math:`O(n^3)` a sample). The tridiagonal pivots are computed from the
rows' excess over diagonal dominance, so a leg pinned between samples (a huge weight on its
difference rows) loses no accuracy to cancellation.

Why it is not used: eliminating every leg first is a range-space method. Once the barrier
weights spread over many decades (active rows near ``1 / delta``, inactive ones far below),
the back-substitution :math:`\xi = Q^{-1}(C_1 r_x - B w)` cancels large terms and
:math:`Q_k^{-1}` of the legs with small weights multiplies the rounding
(``python -m benchmarks.bench_routes`` measures the residual at every iteration). The null-space
block Cholesky has no such step. Same ``solve`` as
:class:`~allocator.backends.banded_ipm.block_cholesky.BlockFactor`, so the two can be compared
on the same iterates.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from allocator.backends.banded_ipm.block_cholesky import ArrowSchur
from allocator.backends.banded_ipm.compiled import JIT as _JIT
from allocator.errors import NumericalError

__all__ = ["LegRecursionFactor", "complement_basis"]

_TINY = 1e-300


def complement_basis(C1: np.ndarray) -> np.ndarray:
    """Orthonormal bases ``Z (T, n, n - m)`` of the complements of ``C1 (T, n, m)``.

    ``n - m`` fixed vectors (a seeded Gaussian draw) are projected twice onto the complement
    and orthonormalised by QR; the complement has exactly ``n - m`` dimensions, so the draw
    spans it with probability one.
    """
    T, n, m = C1.shape
    k = n - m
    V = np.random.default_rng(0).standard_normal((n, k))
    Z = np.broadcast_to(V, (T, n, k)).copy()
    for _ in range(2):
        Z -= np.matmul(C1, np.matmul(C1.transpose(0, 2, 1), Z))
        Z, _r = np.linalg.qr(Z)
    return np.ascontiguousarray(Z)


# ------------------------------------------------------------------------- factorisation
@nb.njit(**_JIT)
def _aggregate(leg, a, b, GqT, g, has_s, D, reg, alpha, beta, eps, c, e, Hq, ks_x, ks_q):
    """Per-leg weights of ``H`` from the rows: diagonal ``alpha`` and sub-diagonal ``beta``
    of every ``Q_k``, the excess ``eps`` of ``alpha`` over ``|beta_t| + |beta_(t+1)|``, the
    couplings ``c`` (leg with ``q_t``, same sample) and ``e`` (leg at ``t - 1`` with ``q_t``),
    ``Hq`` and the arrow column in leg coordinates. Returns ``kappa``."""  # pragma: no cover
    T, r = D.shape
    n = alpha.shape[1]
    nq = GqT.shape[1]
    absab = np.zeros((T, n))
    alpha[:] = 0.0
    beta[:] = 0.0
    eps[:] = 0.0
    c[:] = 0.0
    e[:] = 0.0
    Hq[:] = 0.0
    ks_x[:] = 0.0
    ks_q[:] = 0.0
    kappa = 0.0
    for t in range(T):
        for i in range(r):
            d = D[t, i]
            k = leg[i]
            gs = g[t, i] if has_s else 0.0
            for j in range(nq):
                gj = GqT[t, j, i]
                if gj != 0.0:
                    for l in range(nq):
                        Hq[t, j, l] += d * gj * GqT[t, l, i]
                    ks_q[t, j] += d * gs * gj
            kappa += d * gs * gs
            if k < 0:
                continue
            A = a[t, i]
            B = b[t, i] if t > 0 else 0.0
            dA = d * A
            alpha[t, k] += dA * A
            ks_x[t, k] += dA * gs
            for j in range(nq):
                c[t, k, j] += dA * GqT[t, j, i]
            if B != 0.0:
                dB = d * B
                ab = abs(A * B)
                alpha[t - 1, k] += dB * B
                beta[t, k] += dA * B
                absab[t, k] += d * ab
                eps[t, k] += d * (A * A - ab)
                eps[t - 1, k] += d * (B * B - ab)
                ks_x[t - 1, k] += dB * gs
                for j in range(nq):
                    e[t, k, j] += dB * GqT[t, j, i]
            else:
                eps[t, k] += dA * A
    for t in range(T):
        for k in range(n):
            x = eps[t, k] + (absab[t, k] - abs(beta[t, k]))
            if t + 1 < T:
                x += absab[t + 1, k] - abs(beta[t + 1, k])
            eps[t, k] = max(x, 0.0) + reg * alpha[t, k]
        for j in range(nq):
            Hq[t, j, j] += reg * Hq[t, j, j]
    return kappa


@nb.njit(**_JIT)
def _pivots(beta, eps, df, qd, theta):  # pragma: no cover - compiled
    """Forward pivots ``df``, diagonal ``qd`` of ``Q_k^{-1}`` and the ratios ``theta`` of
    every leg's tridiagonal ``Q_k``, from the excesses (no cancellation)."""
    T, n = eps.shape
    sf = np.empty((T, n))
    sb = np.empty((T, n))
    for k in range(n):
        sf[0, k] = eps[0, k]
    for t in range(1, T):
        for k in range(n):
            bt = abs(beta[t, k])
            s = sf[t - 1, k]
            sf[t, k] = eps[t, k] + (bt * s / (s + bt) if s + bt > 0.0 else 0.0)
    for k in range(n):
        sb[T - 1, k] = eps[T - 1, k]
    for t in range(T - 2, -1, -1):
        for k in range(n):
            bn = abs(beta[t + 1, k])
            s = sb[t + 1, k]
            sb[t, k] = eps[t, k] + (bn * s / (s + bn) if s + bn > 0.0 else 0.0)
    for t in range(T):
        for k in range(n):
            x = eps[t, k]
            if t > 0:
                bt = abs(beta[t, k])
                s = sf[t - 1, k]
                if s + bt > 0.0:
                    x += bt * s / (s + bt)
            bn = abs(beta[t + 1, k]) if t + 1 < T else 0.0
            if t + 1 < T:
                s = sb[t + 1, k]
                if s + bn > 0.0:
                    x += bn * s / (s + bn)
            qd[t, k] = 1.0 / max(x, _TINY)
            df[t, k] = max(bn + sf[t, k], _TINY)
            theta[t, k] = -beta[t + 1, k] / df[t, k] if t + 1 < T else 0.0


@nb.njit(**_JIT)
def _generators(c, e, Z, Hq, qd, theta, Bv, P, R, Ktt):  # pragma: no cover - compiled
    """Generators ``P_t``, ``R_t`` (``n x b``) of ``K``'s off-diagonal blocks, its diagonal
    blocks ``Ktt`` and the couplings ``Bv`` (leg with ``w_t = (q_t, lambda_t)``)."""
    T, n, nq = c.shape
    nz = Z.shape[2]
    nb_ = nq + nz
    for t in range(T):
        Kt = Ktt[t]
        Kt[:, :] = 0.0
        for k in range(n):
            Bk = Bv[t, k]
            for j in range(nq):
                Bk[j] = c[t, k, j]
            for j in range(nz):
                Bk[nq + j] = Z[t, k, j]
            q = qd[t, k]
            th = theta[t - 1, k] if t > 0 else 0.0
            qp = qd[t - 1, k] if t > 0 else 0.0
            Pk = P[t, k]
            Rk = R[t, k]
            for j in range(nb_):
                Pk[j] = Bk[j]
                Rk[j] = th * q * Bk[j]
            for j in range(nq):
                ej = e[t, k, j]
                Pk[j] += th * ej
                Rk[j] += qp * ej
            # K_tt += q B B^T + qp E E^T + th q (B E^T + E B^T)
            for i in range(nb_):
                bi = q * Bk[i]
                for j in range(nb_):
                    Kt[i, j] += bi * Bk[j]
            for i in range(nq):
                ei = e[t, k, i]
                if ei != 0.0:
                    for j in range(nq):
                        Kt[i, j] += qp * ei * e[t, k, j]
                    f = th * q * ei
                    for j in range(nb_):
                        Kt[i, j] += f * Bk[j]
                        Kt[j, i] += f * Bk[j]
        for i in range(nq):
            for j in range(nq):
                Kt[i, j] -= Hq[t, i, j]


@nb.njit(**_JIT)
def _recursion(P, R, Ktt, theta, GD, Dinv):  # pragma: no cover - compiled
    """Block LDL^T of ``K`` in time order: ``GD_t = P_t - Theta_(t-1) Sigma_t R_t``,
    ``D_t = K_tt - R_t^T Sigma_t R_t``, ``Sigma_(t+1) = Theta Sigma_t Theta + GD D^-1 GD^T``.
    Returns 0, or ``1 +`` the sample whose pivot block is singular or not finite."""
    T, n, nb_ = P.shape
    Sig = np.zeros((n, n))
    for t in range(T):
        Rt = R[t]
        if t > 0:
            Y = np.dot(Sig, Rt)
            Dt = Ktt[t] - np.dot(Rt.T, Y)
            th = theta[t - 1]
            G = GD[t]
            for k in range(n):
                f = th[k]
                for j in range(nb_):
                    G[k, j] = P[t, k, j] - f * Y[k, j]
        else:
            Dt = Ktt[t].copy()
            GD[t] = P[t]
        for i in range(nb_):
            for j in range(nb_):
                if not np.isfinite(Dt[i, j]):
                    return 1 + t
        Dt = 0.5 * (Dt + Dt.T)
        sc = np.empty(nb_)
        for i in range(nb_):
            sc[i] = 1.0 / np.sqrt(max(abs(Dt[i, i]), _TINY))
        Ds = Dt * np.outer(sc, sc)
        if np.linalg.cond(Ds) > 1e15:
            return 1 + t
        Di = np.linalg.inv(Ds) * np.outer(sc, sc)
        Dinv[t] = Di
        if t + 1 < T:
            if t > 0:
                th = theta[t - 1]
                for i in range(n):
                    fi = th[i]
                    for j in range(n):
                        Sig[i, j] *= fi * th[j]
            M = np.dot(GD[t], Di)
            Sig += np.dot(M, GD[t].T)
    return 0


# ------------------------------------------------------------------------------- solves
@nb.njit(**_JIT)
def _qsolve(beta, df, y):  # pragma: no cover - compiled
    """``Q_k^{-1} y_k`` for every leg at once (Thomas with the stable pivots), in place."""
    T, n = y.shape
    for t in range(1, T):
        for k in range(n):
            y[t, k] -= beta[t, k] * y[t - 1, k] / df[t - 1, k]
    for k in range(n):
        y[T - 1, k] /= df[T - 1, k]
    for t in range(T - 2, -1, -1):
        for k in range(n):
            y[t, k] = (y[t, k] - beta[t + 1, k] * y[t + 1, k]) / df[t, k]


@nb.njit(**_JIT)
def _solve(C1, C1T, beta, df, e, Bv, R, GD, Dinv, theta, ry, out):  # pragma: no cover
    """``N^{-1} ry`` (``ry``, ``out``: ``(T, p)``, ``p = m + nq``)."""
    T, n, m = C1.shape
    nq = e.shape[2]
    nb_ = Bv.shape[2]
    X = np.empty((T, n))
    for t in range(T):
        X[t] = np.dot(C1[t], ry[t, :m].copy())
    rho = X.copy()
    _qsolve(beta, df, X)
    # f_t = sum_k Bv_tk X_tk + E_tk X_(t-1)k - (r_q, 0)
    f = np.zeros((T, nb_))
    for t in range(T):
        ft = f[t]
        for k in range(n):
            x = X[t, k]
            for j in range(nb_):
                ft[j] += Bv[t, k, j] * x
            if t > 0:
                xp = X[t - 1, k]
                for j in range(nq):
                    ft[j] += e[t, k, j] * xp
        for j in range(nq):
            ft[j] -= ry[t, m + j]
    # forward: u_s = f_s - R_s^T eta_s, z_s = D_s^-1 u_s, eta_(s+1) = Theta eta_s + GD_s z_s
    z = np.empty((T, nb_))
    eta = np.zeros(n)
    for s in range(T):
        u = f[s] - np.dot(R[s].T, eta)
        z[s] = np.dot(Dinv[s], u)
        if s > 0:
            eta *= theta[s - 1]
        eta += np.dot(GD[s], z[s])
    # backward: w_t = z_t - D_t^-1 GD_t^T zeta_t, zeta_(t-1) = R_t w_t + Theta_(t-1) zeta_t
    w = np.empty((T, nb_))
    zeta = np.zeros(n)
    for t in range(T - 1, -1, -1):
        w[t] = z[t] - np.dot(Dinv[t], np.dot(GD[t].T, zeta))
        if t > 0:
            zeta = np.dot(R[t], w[t]) + theta[t - 1] * zeta
    # xi = Q^-1 (rho - B w)
    for t in range(T):
        for k in range(n):
            acc = 0.0
            for j in range(nb_):
                acc += Bv[t, k, j] * w[t, j]
            if t + 1 < T:
                for j in range(nq):
                    acc += e[t + 1, k, j] * w[t + 1, j]
            rho[t, k] -= acc
    _qsolve(beta, df, rho)
    for t in range(T):
        out[t, :m] = np.dot(C1T[t], rho[t])
        for j in range(nq):
            out[t, m + j] = w[t, j]


class LegRecursionFactor(ArrowSchur):
    """Factor of the arrow matrix ``[[N, k], [k^T, kappa]]`` by the leg-space recursion.

    ``op`` is a :class:`~allocator.backends.banded_ipm.leg_kernels.LegKernelOperator` whose
    LP has no ``Fq`` coupling;
    ``Z`` its complement bases (:func:`complement_basis`). ``reg`` is added relative to each
    leg's diagonal and to the ``q`` diagonal. Same ``solve`` as
    :class:`~allocator.backends.banded_ipm.block_cholesky.BlockFactor`.
    """

    def __init__(self, op, Z: np.ndarray, D: np.ndarray, reg: float = 1e-17):
        T, n, m = op.C1.shape
        nq = op.p - m
        nz = Z.shape[2]
        self.shape = (T, op.p)
        self._op = op
        D = np.ascontiguousarray(D, dtype=float)
        if not np.isfinite(D).all():
            raise NumericalError("ipm", "normal matrix is not finite")
        alpha, beta, eps = np.empty((T, n)), np.empty((T, n)), np.empty((T, n))
        c, e = np.empty((T, n, nq)), np.empty((T, n, nq))
        Hq = np.empty((T, nq, nq))
        ks_x, ks_q = np.empty((T, n)), np.empty((T, nq))
        kappa = _aggregate(op.leg, op.a, op.b, op.GqT, op.g, op.has_s, D, float(reg), alpha,
                           beta, eps, c, e, Hq, ks_x, ks_q)
        if not (alpha > 0).all():
            raise NumericalError("ipm", "a leg has no weight in the normal matrix")
        df, qd, theta = np.empty((T, n)), np.empty((T, n)), np.empty((T, n))
        _pivots(beta, eps, df, qd, theta)
        b = nq + nz
        Bv, P, R = np.empty((T, n, b)), np.empty((T, n, b)), np.empty((T, n, b))
        Ktt = np.empty((T, b, b))
        _generators(c, e, Z, Hq, qd, theta, Bv, P, R, Ktt)
        GD, Dinv = np.empty((T, n, b)), np.empty((T, b, b))
        info = _recursion(P, R, Ktt, theta, GD, Dinv)
        if info != 0:
            raise NumericalError("ipm", f"leg-space recursion failed at sample {info - 1}")
        self._parts = (beta, df, e, Bv, R, GD, Dinv, theta)
        self.delta = float(reg)
        self.has_s = op.has_s
        if self.has_s:
            k = np.empty((T, op.p))
            k[:, m:] = ks_q
            k[:, :m] = np.matmul(op.C1T, ks_x[:, :, None])[:, :, 0]
            self._eliminate(k, float(kappa))

    def _solve_k(self, rhs: np.ndarray) -> np.ndarray:
        out = np.empty(self.shape)
        _solve(self._op.C1, self._op.C1T, *self._parts, np.ascontiguousarray(rhs, dtype=float),
               out)
        return out
