"""The numpy mirror of :mod:`fapstream.solvers.kernels`: the same functions, with the same arguments and
bit-identical results, for a process that must not wait for numba to compile them.

Bit-identical because every floating-point operation is the kernel's own, in its order:

- elementwise work is vectorised across what the kernel loops over independently (regions, population
  members, feature points, the rows of a matrix-vector product), and numpy's elementwise IEEE operations
  equal numba's (fastmath off: no reassociation, no FMA contraction);
- a kernel's running sum ``s = 0.0; for x: s += x`` is ``np.add.accumulate(x)[-1] + 0.0`` (strictly
  sequential, unlike ``np.sum`` along the fast axis, which is pairwise, or ``@``, which is BLAS's), or
  ``np.add.reduce`` along a slow memory axis, which numpy documents as one term after another (checked
  on import); the ``+ 0.0`` turns the -0.0 that a sum of -0.0 terms starts from into the loop's +0.0 and
  changes nothing else;
- a term the kernel skips (``if w[k] == 0: continue``) is replaced by -0.0, which added to anything
  leaves it exactly as it was; where the skipped term is itself +-0.0 (a finite number times a zero
  weight) it is simply added: a sum started at +0.0 is never -0.0, so adding +-0.0 changes nothing;
- ``min``/``max`` are written as the comparisons numba's builtins make (``np.maximum`` may pick either
  zero of a +0.0/-0.0 tie);
- the sequential pieces (tournaments, the rescale's scalars, box_qp's Cholesky solves of its few free
  variables) are plain Python floats: IEEE doubles with the same rounding, and the same
  ZeroDivisionError where numba's Python semantics raise one.

The results equal the kernels' for finite inputs (the solvers give nothing else); NaN and infinity are
propagated the same way where it was cheap to make sure, not everywhere.

How much slower than the compiled kernels: ``scripts/bench_firstrun.py`` measures it (README, "Speed and
memory").
"""

from __future__ import annotations

import math
from functools import reduce
from operator import mul, sub

import numpy as np


def _seqsum(x: np.ndarray) -> np.ndarray:
    """The loop ``s = 0.0; for v in x: s += v`` along the last axis, exactly."""
    if x.shape[-1] == 0:
        return np.zeros(x.shape[:-1])
    return np.add.accumulate(x, axis=-1)[..., -1] + 0.0


def _slow_axis_sum_is_sequential() -> bool:
    """Whether numpy sums along a slow (non-innermost) memory axis one term after another, as its
    documentation says it does (pairwise summation is used only along the fast axis)."""
    x = np.array([1e16, 1.0, -1e16, 1.0, 3.0, 1e-3, -7.0, 1e16, 1.0, 1.0, -1e16, 2.0 ** -30] * 3)
    x = np.repeat(x[:, None] * np.arange(1.0, 4.0)[None, :], 2, axis=1)
    return np.array_equal(np.add.reduce(x, axis=0), np.add.accumulate(x, axis=0)[-1])


if _slow_axis_sum_is_sequential():
    def _colsum(x: np.ndarray, axis: int) -> np.ndarray:
        """The loop ``s = 0.0; for i: s += x[..., i, ...]`` along ``axis``, which must not be the fast one."""
        return np.add.reduce(x, axis=axis) + 0.0
else:  # pragma: no cover - a numpy that sums differently: the always-sequential (slower) accumulate
    def _colsum(x: np.ndarray, axis: int) -> np.ndarray:
        """The loop ``s = 0.0; for i: s += x[..., i, ...]`` along ``axis``."""
        return np.take(np.add.accumulate(x, axis=axis), -1, axis=axis) + 0.0


def _clip(v, lo: float, hi: float):
    """min(max(v, lo), hi) as numba's builtins compute it (max(a, b) is ``b if b > a else a``)."""
    v = np.where(lo > v, lo, v)
    return np.where(hi < v, hi, v)


def _matvec(QT: np.ndarray, w: np.ndarray) -> np.ndarray:
    """(..., K): for each k the loop ``qw = 0.0; for j: qw += Q[k, j] * w[j]``.

    QT (..., K, K) is Q transposed (QT[..., j, k] = Q[..., k, j]) and C-contiguous, so the sum over j
    runs along a slow axis (sequential, vectorised over k); w (..., K).
    """
    return _colsum(QT * w[..., :, None], axis=-2)


# -- box_qp --------------------------------------------------------------------------------------------


class _Cholesky:
    """The kernel's Cholesky solves of Q[free, free] x = b for one Q (nested lists), remembering factor rows.

    Row i of the factor depends only on Q restricted to free[:i + 1], so every row computed is kept in a
    tree keyed by those indices, and a later free list reuses the rows of its longest known prefix: the
    very same numbers the kernel recomputes.
    """

    def __init__(self, Q):
        self.Q = Q
        self.tree: dict = {}  # free[i] -> (factor row i, the subtree of free[:i + 1])

    def solve(self, free, b):
        """x (list) solving Q[free, free] x = b (lists of the same length)."""
        L = []
        node = self.tree
        for i, qi in enumerate(free):
            known = node.get(qi)
            if known is None:
                Qi = self.Q[qi]
                Li = []
                for j in range(i + 1):
                    Lj = L[j] if j < i else Li
                    # s = Q[i, j]; for k < j: s -= L[i, k] * L[j, k] (zip stops at Li's j entries)
                    s = reduce(sub, map(mul, Li, Lj), Qi[free[j]])
                    if i == j:
                        Li.append(math.sqrt(s) if s > 0.0 else 1e-150)
                    else:
                        Li.append(s / Lj[j])
                known = node[qi] = (Li, {})
            L.append(known[0])
            node = known[1]
        n = len(free)
        x = []
        for Li, bi in zip(L, b, strict=True):  # forward: L y = b
            x.append(reduce(sub, map(mul, Li, x), bi) / Li[len(x)])
        for i in range(n - 1, -1, -1):  # back: L^T x = y, the sum over k > i ascending
            col = [L[k][i] for k in range(i + 1, n)]
            x[i] = reduce(sub, map(mul, col, x[i + 1:]), x[i]) / L[i][i]
        return x


@np.errstate(all="ignore")  # the kernel computes non-finite numbers silently
def box_qp(Q, c, w, wmax, iters, tol):
    """Minimise w Q w - 2 c w over 0 <= w <= wmax in place from w (see the kernel); returns the iterations.

    Q (K, K), c (K,), w (K,) float64.
    """
    wmax = float(wmax)
    w[:] = _clip(w, 0.0, wmax)
    QT = np.ascontiguousarray(Q.T)
    chol = None
    for it in range(iters):
        g = _matvec(QT, w) - c
        held = ((w <= 0.0) & (g >= 0.0)) | ((w >= wmax) & (g <= 0.0))
        free = np.flatnonzero(~held).tolist()
        if not free:
            return it
        if chol is None:
            chol = _Cholesky(Q.tolist())
        wl = w.tolist()
        gl = g.tolist()
        while True:
            d = chol.solve(free, [-gl[k] for k in free])
            keep = [(k, da) for k, da in zip(free, d, strict=True)
                    if not ((wl[k] <= 0.0 and da < 0.0) or (wl[k] >= wmax and da > 0.0))]
            if len(keep) == len(free):
                break
            free = [k for k, _ in keep]
            if not free:
                return it
        step = 1.0
        for k, da in zip(free, d, strict=True):
            wk = wl[k]
            if da < 0.0 and wk + da < 0.0:
                t = -wk / da
                step = t if t < step else step
            elif da > 0.0 and wk + da > wmax:
                t = (wmax - wk) / da
                step = t if t < step else step
        moved = 0.0
        for k, da in zip(free, d, strict=True):
            nw = wl[k] + step * da
            nw = 0.0 if 0.0 > nw else nw
            nw = wmax if wmax < nw else nw
            if abs(nw) < 1e-15:
                nw = 0.0
            m = abs(nw - wl[k])
            moved = m if m > moved else moved
            wl[k] = nw
        w[:] = wl
        if step >= 1.0 and moved <= tol:
            return it + 1
    return iters


# -- the paper's GA ------------------------------------------------------------------------------------


def _cosine_mean(Fc, TT, tnorm, inset, n):
    """The kernel's fitness of FP motion Fc (..., 3, P) (components as rows): (...,).

    TT (3, P) is the target transposed, tnorm (P,), inset (..., P) bool the valid FPs, n (...,) how many.
    """
    sq = Fc * Fc
    fn = np.sqrt(sq[..., 0, :] + sq[..., 1, :] + sq[..., 2, :])  # fx * fx + fy * fy + fz * fz
    pr = Fc * TT
    den = fn * tnorm
    use = inset & (fn > 0.0)
    if (use & (den == 0.0)).any():
        raise ZeroDivisionError("float division by zero")  # what the compiled kernel raises
    with np.errstate(divide="ignore", invalid="ignore"):
        term = (pr[..., 0, :] + pr[..., 1, :] + pr[..., 2, :]) / den
        s = _seqsum(np.where(use, term, -0.0))
        return np.where(n > 0, s / n, 0.0)


def fitness(F, T, tnorm, valid):
    """Mean cos(angle) between target and candidate FP motion over the valid FPs (F, T: (P, 3); tnorm, valid: (P,))."""
    inset = valid != 0.0
    return float(_cosine_mean(np.ascontiguousarray(F.T), np.ascontiguousarray(T.T), tnorm, inset, float(inset.sum())))


def _lengths(Fc, inset):
    """The kernel's length_sum of FP motion Fc (..., 3, P) over the FPs inset (..., P): (...,)."""
    sq = Fc * Fc
    return _seqsum(np.where(inset, np.sqrt(sq[..., 0, :] + sq[..., 1, :] + sq[..., 2, :]), -0.0))


def length_sum(F, insub):
    """Sum of the FP motion lengths |F[p]| over the FPs with insub[p] != 0 (F: (P, 3), insub: (P,))."""
    return float(_lengths(np.ascontiguousarray(F.T), insub != 0.0))


def pick3(u, n):
    """Three distinct indices in [0, n) from three uniforms u (3,) (the kernel's choices)."""
    i, j, k = _pick3(np.asarray(u, np.float64), np.int64(n))
    return int(i), int(j), int(k)


def _pick3(u, n):
    """:func:`pick3` for u (..., 3) and n (...,) or a scalar: three int64 arrays (...,).

    Where n < 3 the indices are meaningless (but in range, so they can index).
    """
    n = np.asarray(n, np.int64)
    u = np.asarray(u, np.float64)
    # float64 * int64 in float64, then truncation: numba's int(u[0] * n)
    i = np.minimum((u[..., 0] * n).astype(np.int64), n - 1)
    j = np.minimum((u[..., 1] * (n - 1)).astype(np.int64), n - 2)
    j = j + (j >= i)
    lo = np.minimum(i, j)
    hi = np.maximum(i, j)
    k = np.minimum((u[..., 2] * (n - 2)).astype(np.int64), n - 3)
    k = k + (k >= lo)
    k = k + (k >= hi)
    bad = n < 3
    if np.any(bad):
        i, j, k = (np.where(bad, 0, x) for x in (i, j, k))
    return i, j, k


@np.errstate(all="ignore")  # the kernel computes non-finite numbers silently
def paper_ga_kernel(W, F, sizes, T, tnorm, valid, insub, tlen, u, wcap, hist):
    """Run the paper's GA for each region in place (the arguments and results of the kernel).

    W (R, N, K), F (R, N, P, 3), sizes (R,), T (P, 3), tnorm (P,), valid/insub (R, P), tlen (R,),
    u (R, G, 3), hist (R, G + 1); returns best (R, K), best_fit (R,).
    """
    R, N, K = W.shape
    P = T.shape[0]
    G = u.shape[1]
    wcap = float(wcap)
    sizes = np.asarray(sizes, np.int64)
    rows = np.arange(R)
    inset = valid != 0.0
    n_valid = inset.sum(axis=1).astype(np.float64)  # (R,)
    best = np.zeros((R, K))
    # the FP motion as (R, N, 3, P): each component a contiguous row, written back at the end
    Fc = np.ascontiguousarray(F.transpose(0, 1, 3, 2))
    member = np.arange(N)[None, :] < sizes[:, None]
    TT = np.ascontiguousarray(T.T)
    fit = np.where(member, _cosine_mean(Fc, TT, tnorm, inset[:, None, :], n_valid[:, None]), -np.inf)
    # the first strictly best member, as the kernel's scan finds it
    b = np.argmax(fit, axis=1) if N else np.zeros(R, np.int64)
    best_fit = fit[rows, b] if N else np.full(R, -np.inf)
    found = best_fit > -np.inf
    best[found] = W[rows[found], b[found]]
    small = sizes < 3
    hist[small] = np.where(sizes[small] > 0, best_fit[small], 0.0)[:, None]
    best_fit[sizes == 0] = 0.0
    live = np.flatnonzero(~small).tolist()
    if not live:
        return best, best_fit
    hist[live, 0] = best_fit[live]
    if G == 0:
        return best, best_fit
    # the generations of every region that breeds, side by side; the tournaments in Python floats
    Wf = W.reshape(R * N, K)
    Ff = Fc.reshape(R * N, 3, P)
    fitf = fit.ravel().tolist()
    bf = best_fit.tolist()
    tl = tlen.tolist()
    sub = (insub[live] != 0.0)
    vin, nv = inset[live], n_valid[live]
    ii, jj, kk = _pick3(u[live], sizes[live][:, None])
    picks = (np.stack([ii, jj, kk]) + (np.asarray(live) * N)[None, :, None]).transpose(2, 1, 0).tolist()
    rec = []
    for g in range(G):
        worsts, pas, pbs = [], [], []
        for worst, pa, pb in picks[g]:
            # order the three by fitness: the worst is replaced, the other two are the parents
            if fitf[pa] < fitf[worst]:
                worst, pa = pa, worst
            if fitf[pb] < fitf[worst]:
                worst, pb = pb, worst
            worsts.append(worst)
            pas.append(pa)
            pbs.append(pb)
        child_w = 0.5 * (Wf[pas] + Wf[pbs])
        child_f = 0.5 * (Ff[pas] + Ff[pbs])
        length = _lengths(child_f, sub).tolist()
        top = child_w.max(axis=1).tolist()
        picked, scale = [], []
        for a, r in enumerate(live):
            if length[a] > 1e-12 * tl[r]:
                s = tl[r] / length[a]
                if top[a] > 0.0 and s * top[a] > wcap:
                    s = wcap / top[a]
                picked.append(a)
                scale.append(s)
        if picked:
            sc = np.array(scale)
            new_w = child_w[picked] * sc[:, None]
            new_f = child_f[picked] * sc[:, None, None]
            new_fit = _cosine_mean(new_f, TT, tnorm, vin[picked], nv[picked]).tolist()
            for i, a in enumerate(picked):
                worst, r = worsts[a], live[a]
                Wf[worst] = new_w[i]
                Ff[worst] = new_f[i]
                fitf[worst] = new_fit[i]
                if new_fit[i] > bf[r]:
                    bf[r] = new_fit[i]
                    best[r] = new_w[i]
        rec.append([bf[r] for r in live])
    hist[live, 1:] = np.array(rec).T
    F[:] = Fc.transpose(0, 1, 3, 2)
    best_fit[live] = [bf[r] for r in live]
    return best, best_fit


# -- the recommended GA --------------------------------------------------------------------------------


def _energy(QT, c, e0, w):
    """The kernel's energy of w (R, M, K) under Q (given transposed, QT (R, K, K)), c (R, K), e0 (R,): (R, M)."""
    qw = _matvec(QT[:, None], w)
    term = np.where(w == 0.0, -0.0, w * qw - 2.0 * c[:, None, :] * w)
    start = np.broadcast_to(e0[:, None, None], w.shape[:2] + (1,))
    return np.add.accumulate(np.concatenate([start, term], axis=2), axis=2)[:, :, -1]


@np.errstate(all="ignore")  # the kernel computes non-finite numbers silently
def ga_kernel(Q, c, e0, elites, n_elites, reseed, u, alpha, mut, wmax, sweeps, hist, keep):
    """Run the recommended GA per region (the arguments and results of the kernel).

    Q (R, K, K), c (R, K), e0 (R,), elites (R, E, K), u (R, G, 3), alpha (R, G, K) float32,
    mut (R, G, K), hist (R, G + 1), keep (R, Ek, K); returns best (R, K), best_e (R,).
    """
    R, K = c.shape
    G = u.shape[1]
    wmax = float(wmax)
    QT = np.ascontiguousarray(Q.transpose(0, 2, 1))
    n0 = K + 1 if reseed else 0
    N = n0 + n_elites
    rows = np.arange(R)
    W = np.zeros((R, N, K))
    E = np.empty((R, N))
    if reseed:
        diag = np.arange(K)
        q = Q[:, diag, diag]
        with np.errstate(divide="ignore", invalid="ignore"):
            s = np.where(q > 0.0, c / q, 0.0)
        s = _clip(s, 0.0, wmax)
        W[:, diag, diag] = s
        E[:, :K] = s * s * q - 2.0 * s * c + e0[:, None]
        E[:, K] = e0
    if n_elites:
        W[:, n0:] = elites[:, :n_elites]
        E[:, n0:] = _energy(QT, c, e0, W[:, n0:])
    best = np.zeros((R, K))
    if N == 0:
        # no population at all (never from the solver): the neutral face
        hist[:] = e0[:, None]
        keep[:] = 0.0
        return best, np.array(e0, np.float64)
    bi = np.argmin(E, axis=1)  # the first lowest, as the kernel's scan finds it
    best[:] = W[rows, bi]
    best_e = E[rows, bi].tolist()
    hist[:, 0] = best_e
    if N < 3 or G == 0:
        hist[:, 1:] = np.array(best_e)[:, None]
    else:
        _generations(QT, c, e0, W, E, best, best_e, u, alpha, mut, wmax, hist)
    if sweeps > 0:
        for r in range(R):
            w = best[r].copy()
            box_qp(Q[r], c[r], w, wmax, sweeps, 1e-13)
            e = float(_energy(QT[r:r + 1], c[r:r + 1], e0[r:r + 1], w[None, None])[0, 0])
            if e <= best_e[r]:
                best[r] = w
                best_e[r] = e
    # the next frame's elites: the (polished) best, then the rest by energy, first index first on ties
    keep[:, 0] = best
    order = np.argsort(E, axis=1, kind="stable")
    for slot in range(1, keep.shape[1]):
        keep[:, slot] = W[rows, order[:, slot - 1]] if slot - 1 < N else best
    return best, np.array(best_e)


def _generations(QT, c, e0, W, E, best, best_e, u, alpha, mut, wmax, hist):
    """The kernel's generations for every region side by side, in place on W, E, best, best_e (list), hist.

    The tournaments and the rescale are per-region Python floats; the child and its energy terms are
    numpy rows across the regions. A weight of zero is skipped by the kernel's sums; here its terms,
    ±0.0, are added, which changes nothing (for finite inputs: a sum started at +0.0 is never -0.0).
    """
    R, N, K = W.shape
    G = u.shape[1]
    ii, jj, kk = _pick3(u, N)
    picks = (np.stack([ii, jj, kk]) + (np.arange(R) * N)[None, :, None]).transpose(2, 1, 0).tolist()
    Wf = W.reshape(R * N, K)
    Ef = E.ravel().tolist()
    alpha_g = np.ascontiguousarray(alpha.transpose(1, 0, 2), np.float64)  # exact: float32 widens losslessly
    mut_g = np.ascontiguousarray(mut.transpose(1, 0, 2))
    e0l = e0.tolist()
    rec = []
    for g in range(G):
        worsts, pas, pbs = [], [], []
        for worst, pa, pb in picks[g]:  # the same three-way tournament as the paper
            ew, ea, eb = Ef[worst], Ef[pa], Ef[pb]
            if ea > ew:
                worst, pa, ew, ea = pa, worst, ea, ew
            if eb > ew:
                worst, pb, ew, eb = pb, worst, eb, ew
            if eb < ea:
                pa, pb = pb, pa  # pa is the better parent
            worsts.append(worst)
            pas.append(pa)
            pbs.append(pb)
        wa, wb = Wf[pas], Wf[pbs]
        child = _clip(wa + alpha_g[g] * (wb - wa) + mut_g[g], 0.0, wmax)
        qw = _matvec(QT, child)
        cw = _seqsum(c * child).tolist()
        wqw = _seqsum(child * qw).tolist()
        top = child.max(axis=1).tolist()
        scale = [1.0] * R  # x * 1.0 is x: a child the rescale leaves alone
        better = []
        for r in range(R):
            if wqw[r] <= 0.0 or top[r] <= 0.0:
                e = e0l[r]
            else:
                s = cw[r] / wqw[r]
                if s < 0.0:
                    s = 0.0
                if s * top[r] > wmax:
                    s = wmax / top[r]
                scale[r] = s
                e = s * s * wqw[r] - 2.0 * s * cw[r] + e0l[r]
            if e < Ef[worsts[r]]:
                better.append((r, e))
        if better:
            child *= np.array(scale)[:, None]
            for r, e in better:
                Wf[worsts[r]] = child[r]
                Ef[worsts[r]] = e
                if e < best_e[r]:
                    best_e[r] = e
                    best[r] = child[r]
        rec.append(list(best_e))
    hist[:, 1:] = np.array(rec).T
    E[:] = np.array(Ef).reshape(R, N)
