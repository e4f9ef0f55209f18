"""Bounded least squares on the bank's FP rows: the ``nnls`` baseline, and the quadratic pieces the
recommended GA shares with it.

Per region r the energy of weights w (K,) is

    E_r(w) = sum_c rho[c, r] (A[c] w - t[c])^2 + lam |w|^2 + lam_t |w - w_prev|^2 + lam_1,r sum(w),   0 <= w <= wmax

(rho: how much component c belongs to region r). The ridge ``lam`` is relative to the mean
diagonal of A^T A so it is unit-free; it pins entries a region's rows leave undetermined to zero.
``lam_1,r`` (the GA's ``sparsity``) is a prior toward blends of few entries, scaled by the share of the
region's FAP components the frame leaves open (:attr:`Problem.open_share`): a stream that sends all of
a region's FAPs is fitted as before; one that sends only the brows' raises (no squeeze) leaves the brow
region's blend undetermined, and the prior then picks a raise over a raise plus a frown that cancel.
"""

from __future__ import annotations

import numpy as np

from .base import Param, Problem, Solver, register


def normal_equations(prob: Problem, ridge: float, smooth: float = 0.0, prev: np.ndarray | None = None,
                     sparsity: float = 0.0):
    """Q (R, K, K), c (R, K), e0 (R,) of the per-region energies (see the module docstring)."""
    A, t, rho = prob.A, prob.t, prob.rho
    RA = rho.T[:, :, None] * A[None]  # (R, M, K)
    Q = A.T[None] @ RA  # (R, K, K)
    c = rho.T @ (t[:, None] * A)  # (R, K)
    e0 = rho.T @ (t * t)
    K = A.shape[1]
    diag = np.arange(K)
    scale = max(float(Q[:, diag, diag].mean()), 1e-300)
    Q[:, diag, diag] += ridge * scale
    if sparsity > 0:
        # a prior toward few entries, as strong as the frame leaves the region open: sum(w) is linear for
        # w >= 0, so it shifts c; relative to the region's own diagonal
        lam = sparsity * prob.open_share
        c -= 0.5 * lam[:, None] * Q[:, diag, diag].mean(axis=1, keepdims=True)
    if smooth > 0 and prev is not None:
        lt = smooth * scale
        Q[:, diag, diag] += lt
        c += lt * prev
        e0 = e0 + lt * (prev * prev).sum(axis=1)
    return Q, c, e0


@register
class NNLSSolver(Solver):
    """Bounded (0 <= w <= wmax) least squares per region, with optional ridge and temporal smoothing."""

    name = "nnls"
    params = {**Solver.params, "ridge": Param(float, 0.0, 1e6), "smooth": Param(float, 0.0, 1e6),
              "wmax": Param(float, 1e-6, 100.0)}

    def __init__(self, bank, seed: int = 0, regions="auto", ridge: float = 1e-5, smooth: float = 0.0,
                 wmax: float = 1.0, residual: str = "off", **shared):
        self.ridge, self.smooth, self.wmax = float(ridge), float(smooth), float(wmax)
        super().__init__(bank, seed=seed, regions=regions, residual=residual, **shared)  # residual_ridge, fields

    def _solve(self, prob: Problem):
        from scipy.optimize import lsq_linear  # here, not at import: listing the solvers must stay cheap

        Q, c, e0 = normal_equations(prob, self.ridge, self.smooth, self.prev)
        K = self.bank.K
        out = np.zeros((self.R, K))
        for r in range(self.R):
            if not prob.rho[:, r].any():
                continue  # the region constrains nothing: neutral
            # Q = L L^T turns the energy into a plain least-squares problem |L^T w - L^-1 c|^2
            L = np.linalg.cholesky(Q[r])
            rhs = np.linalg.solve(L, c[r])
            res = lsq_linear(L.T, rhs, bounds=(0.0, self.wmax), method="bvls", tol=1e-12)
            out[r] = res.x
        return out, None, {}
