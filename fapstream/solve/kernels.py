"""The compiled (numba) inner loops of the solvers.

They live in one module on purpose: numba's on-disk cache checks only the source file of the
function it compiled, so a kernel calling a kernel in another file would keep running a stale copy
of the callee after an edit.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def box_qp(Q, c, w, wmax, iters, tol):
    """Minimise w Q w - 2 c w over 0 <= w <= wmax, in place from the start point w (Q positive definite).

    Projected Newton on the free set: variables at a bound whose gradient pushes outward are held,
    the others take the exact Newton step of the reduced system, cut back at the first bound hit.
    The energy is convex, so this reaches the global optimum; it usually takes 2-5 iterations from
    a good start. Returns the number of iterations run.
    """
    K = w.shape[0]
    for k in range(K):
        w[k] = min(max(w[k], 0.0), wmax)
    free = np.empty(K, np.int64)
    for it in range(iters):
        g = Q @ w - c
        nf = 0
        for k in range(K):
            held = (w[k] <= 0.0 and g[k] >= 0.0) or (w[k] >= wmax and g[k] <= 0.0)
            if not held:
                free[nf] = k
                nf += 1
        if nf == 0:
            return it
        while True:
            QF = np.empty((nf, nf))
            gF = np.empty(nf)
            for a in range(nf):
                gF[a] = g[free[a]]
                for b in range(nf):
                    QF[a, b] = Q[free[a], free[b]]
            d = -np.linalg.solve(QF, gF)
            # a variable sitting on a bound that the step would push through is held, and we re-solve
            keep = 0
            for a in range(nf):
                k = free[a]
                if not ((w[k] <= 0.0 and d[a] < 0.0) or (w[k] >= wmax and d[a] > 0.0)):
                    free[keep] = k
                    keep += 1
            if keep == nf:
                break
            nf = keep
            if nf == 0:
                return it
        step = 1.0
        for a in range(nf):
            k = free[a]
            if d[a] < 0.0 and w[k] + d[a] < 0.0:
                step = min(step, -w[k] / d[a])
            elif d[a] > 0.0 and w[k] + d[a] > wmax:
                step = min(step, (wmax - w[k]) / d[a])
        moved = 0.0
        for a in range(nf):
            k = free[a]
            nw = min(max(w[k] + step * d[a], 0.0), wmax)
            if abs(nw) < 1e-15:
                nw = 0.0
            moved = max(moved, abs(nw - w[k]))
            w[k] = nw
        if step >= 1.0 and moved <= tol:
            return it + 1
    return iters


@njit(cache=True)
def _fitness(F, T, tnorm, valid):
    """Mean cos(angle) between target and candidate FP motion over the valid FPs (F, T: (P, 3))."""
    s = 0.0
    n = 0.0
    for p in range(T.shape[0]):
        if valid[p] == 0.0:
            continue
        fx, fy, fz = F[p, 0], F[p, 1], F[p, 2]
        fn = np.sqrt(fx * fx + fy * fy + fz * fz)
        if fn > 0.0:
            s += (fx * T[p, 0] + fy * T[p, 1] + fz * T[p, 2]) / (fn * tnorm[p])
        n += 1.0
    return s / n if n > 0 else 0.0


@njit(cache=True)
def _length_sum(F, insub):
    s = 0.0
    for p in range(F.shape[0]):
        if insub[p] != 0.0:
            s += np.sqrt(F[p, 0] ** 2 + F[p, 1] ** 2 + F[p, 2] ** 2)
    return s


@njit(cache=True)
def pick3(u, n):
    """Three distinct indices in [0, n) from three uniforms (the same choices in every implementation)."""
    i = min(int(u[0] * n), n - 1)
    j = min(int(u[1] * (n - 1)), n - 2)
    if j >= i:
        j += 1
    lo, hi = (i, j) if i < j else (j, i)
    k = min(int(u[2] * (n - 2)), n - 3)
    if k >= lo:
        k += 1
    if k >= hi:
        k += 1
    return i, j, k


@njit(cache=True)
def paper_ga_kernel(W, F, sizes, T, tnorm, valid, insub, tlen, u, wcap, hist):
    """Run the paper's GA for each region in place.

    W (R, N, K) weights and F (R, N, P, 3) masked FP motion of the populations (first sizes[r] rows
    used); T (P, 3) masked target; tnorm (P,); valid/insub (R, P) FP sets; tlen (R,) target length
    sums; u (R, G, 3) uniforms. Returns the best weights (R, K) and fitness (R,); hist (R, G + 1)
    receives the best fitness after each generation.
    """
    R, N, K = W.shape
    G = u.shape[1]
    best = np.zeros((R, K))
    best_fit = np.full(R, -np.inf)
    fit = np.empty(N)
    child_w = np.empty(K)
    child_f = np.empty((T.shape[0], 3))
    for r in range(R):
        n = sizes[r]
        if n < 3:
            # too few members to breed: the best member is the answer
            for a in range(n):
                f = _fitness(F[r, a], T, tnorm, valid[r])
                if f > best_fit[r]:
                    best_fit[r] = f
                    best[r] = W[r, a]
            for g in range(G + 1):
                hist[r, g] = best_fit[r] if n > 0 else 0.0
            if n == 0:
                best_fit[r] = 0.0
            continue
        for a in range(n):
            fit[a] = _fitness(F[r, a], T, tnorm, valid[r])
            if fit[a] > best_fit[r]:
                best_fit[r] = fit[a]
                best[r] = W[r, a]
        hist[r, 0] = best_fit[r]
        for g in range(G):
            i, j, k = pick3(u[r, g], n)
            # order the three by fitness: the worst is replaced, the other two are the parents
            worst, pa, pb = i, j, k
            if fit[pa] < fit[worst]:
                worst, pa = pa, worst
            if fit[pb] < fit[worst]:
                worst, pb = pb, worst
            child_w[:] = 0.5 * (W[r, pa] + W[r, pb])
            child_f[:, :] = 0.5 * (F[r, pa] + F[r, pb])
            length = _length_sum(child_f, insub[r])
            if length > 1e-12 * tlen[r]:
                s = tlen[r] / length
                top = child_w.max()
                if top > 0.0 and s * top > wcap:
                    s = wcap / top
                W[r, worst] = s * child_w
                F[r, worst] = s * child_f
                fit[worst] = _fitness(F[r, worst], T, tnorm, valid[r])
                if fit[worst] > best_fit[r]:
                    best_fit[r] = fit[worst]
                    best[r] = W[r, worst]
            hist[r, g + 1] = best_fit[r]
    return best, best_fit


@njit(cache=True)
def _energy(Q, c, e0, w):
    K = w.shape[0]
    e = e0
    for k in range(K):
        if w[k] == 0.0:
            continue
        qw = 0.0
        for j in range(K):
            qw += Q[k, j] * w[j]
        e += w[k] * qw - 2.0 * c[k] * w[k]
    return e


@njit(cache=True)
def _rescale(Q, c, w, wmax):
    """Scale w to its least-squares-optimal length, keeping every weight within [0, wmax]."""
    K = w.shape[0]
    num = 0.0
    den = 0.0
    top = 0.0
    for k in range(K):
        num += c[k] * w[k]
        qw = 0.0
        for j in range(K):
            qw += Q[k, j] * w[j]
        den += w[k] * qw
        if w[k] > top:
            top = w[k]
    if den <= 0.0 or top <= 0.0:
        return
    s = num / den
    if s < 0.0:
        s = 0.0
    if s * top > wmax:
        s = wmax / top
    for k in range(K):
        w[k] *= s


@njit(cache=True)
def ga_kernel(Q, c, e0, W, sizes, u, alpha, mut, wmax, sweeps, hist, Eout):
    """Run the recommended GA per region in place; returns best weights (R, K) and energies (R,).

    Q (R, K, K), c (R, K), e0 (R,): the region energies; W (R, N, K) populations (sizes[r] rows
    used); u (R, G, 3) tournament uniforms; alpha (R, G, K) crossover factors; mut (R, G, K)
    mutation steps (mostly 0). hist (R, G + 1) receives the best energy per generation, Eout (R, N)
    the final energy of every individual.
    """
    R, N, K = W.shape
    G = u.shape[1]
    best = np.zeros((R, K))
    best_e = np.full(R, np.inf)
    E = np.empty(N)
    child = np.empty(K)
    for r in range(R):
        n = sizes[r]
        for a in range(n):
            E[a] = _energy(Q[r], c[r], e0[r], W[r, a])
            if E[a] < best_e[r]:
                best_e[r] = E[a]
                best[r] = W[r, a]
        hist[r, 0] = best_e[r]
        if n >= 3:
            for g in range(G):
                # the same three-way tournament as the paper
                ui = u[r, g]
                i = min(int(ui[0] * n), n - 1)
                j = min(int(ui[1] * (n - 1)), n - 2)
                if j >= i:
                    j += 1
                lo, hi = (i, j) if i < j else (j, i)
                k3 = min(int(ui[2] * (n - 2)), n - 3)
                if k3 >= lo:
                    k3 += 1
                if k3 >= hi:
                    k3 += 1
                worst, pa, pb = i, j, k3
                if E[pa] > E[worst]:
                    worst, pa = pa, worst
                if E[pb] > E[worst]:
                    worst, pb = pb, worst
                if E[pb] < E[pa]:
                    pa, pb = pb, pa  # pa is the better parent
                for k in range(K):
                    v = W[r, pa, k] + alpha[r, g, k] * (W[r, pb, k] - W[r, pa, k]) + mut[r, g, k]
                    child[k] = min(max(v, 0.0), wmax)
                _rescale(Q[r], c[r], child, wmax)
                e = _energy(Q[r], c[r], e0[r], child)
                if e < E[worst]:
                    W[r, worst] = child
                    E[worst] = e
                    if e < best_e[r]:
                        best_e[r] = e
                        best[r] = child
                hist[r, g + 1] = best_e[r]
        else:
            for g in range(G):
                hist[r, g + 1] = best_e[r]
        for a in range(n):
            Eout[r, a] = E[a]
        if sweeps > 0:
            w = best[r].copy()
            box_qp(Q[r], c[r], w, wmax, sweeps, 1e-13)
            e = _energy(Q[r], c[r], e0[r], w)
            if e <= best_e[r]:
                best[r] = w
                best_e[r] = e
    return best, best_e
