"""The compiled (numba) inner loops of the solvers.

They live in one module on purpose: numba's on-disk cache checks only the source file of the
function it compiled, so a kernel calling a kernel in another file would keep running a stale copy
of the callee after an edit.

Nothing here compiles on import. :func:`compile_all` compiles (or loads from numba's cache) the one
signature of each kernel, :func:`load_cached` only loads; both then freeze the kernels to that
signature, so a caller passing other types gets a TypeError instead of a silent second compile.
:mod:`fapstream.solvers.jit` decides which of the two runs, or whether the bit-identical numpy mirror
(:mod:`fapstream.solvers.kernels_np`) does. Every kernel is written so that mirror can reproduce it
exactly: no BLAS call (its summation order is the library's), every reduction a plain loop in index
order, fastmath off (IEEE operations in source order, no FMA contraction).
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def _chol_solve(Q, idx, n, L, b, x):
    """Solve Q[idx, idx] x = b for the first n indices by Cholesky, in the given buffers (no allocation)."""
    for i in range(n):
        qi = idx[i]
        for j in range(i + 1):
            s = Q[qi, idx[j]]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            if i == j:
                L[i, i] = np.sqrt(s) if s > 0.0 else 1e-150
            else:
                L[i, j] = s / L[j, j]
    for i in range(n):  # forward: L y = b
        s = b[i]
        for k in range(i):
            s -= L[i, k] * x[k]
        x[i] = s / L[i, i]
    for i in range(n - 1, -1, -1):  # back: L^T x = y
        s = x[i]
        for k in range(i + 1, n):
            s -= L[k, i] * x[k]
        x[i] = s / L[i, i]


@njit(cache=True)
def box_qp(Q, c, w, wmax, iters, tol):
    """Minimise w Q w - 2 c w over 0 <= w <= wmax, in place from the start point w (Q positive definite).

    Projected Newton on the free set: variables at a bound whose gradient pushes outward are held,
    the others take the exact Newton step of the reduced system, cut back at the first bound hit.
    The energy is convex, so this reaches the global optimum; it usually takes 2-5 iterations from
    a good start. Q (K, K), c (K,), w (K,). Returns the number of iterations run.
    """
    K = w.shape[0]
    for k in range(K):
        w[k] = min(max(w[k], 0.0), wmax)
    free = np.empty(K, np.int64)
    L = np.empty((K, K))
    g = np.empty(K)
    gF = np.empty(K)
    d = np.empty(K)
    for it in range(iters):
        # Q w - c as a loop, not Q @ w: BLAS sums in an order of its own, which the numpy mirror cannot match
        for k in range(K):
            s = 0.0
            for j in range(K):
                s += Q[k, j] * w[j]
            g[k] = s - c[k]
        nf = 0
        for k in range(K):
            held = (w[k] <= 0.0 and g[k] >= 0.0) or (w[k] >= wmax and g[k] <= 0.0)
            if not held:
                free[nf] = k
                nf += 1
        if nf == 0:
            return it
        while True:
            for a in range(nf):
                gF[a] = -g[free[a]]
            _chol_solve(Q, free, nf, L, gF, d)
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
def fitness(F, T, tnorm, valid):
    """Mean cos(angle) between target and candidate FP motion over the valid FPs (F, T: (P, 3); tnorm, valid: (P,))."""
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
def length_sum(F, insub):
    """Sum of the FP motion lengths |F[p]| over the FPs with insub[p] != 0 (F: (P, 3), insub: (P,))."""
    s = 0.0
    for p in range(F.shape[0]):
        if insub[p] != 0.0:
            s += np.sqrt(F[p, 0] * F[p, 0] + F[p, 1] * F[p, 1] + F[p, 2] * F[p, 2])
    return s


@njit(cache=True)
def pick3(u, n):
    """Three distinct indices in [0, n) from three uniforms u (3,) (the same choices in every implementation)."""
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
                f = fitness(F[r, a], T, tnorm, valid[r])
                if f > best_fit[r]:
                    best_fit[r] = f
                    best[r] = W[r, a]
            for g in range(G + 1):
                hist[r, g] = best_fit[r] if n > 0 else 0.0
            if n == 0:
                best_fit[r] = 0.0
            continue
        for a in range(n):
            fit[a] = fitness(F[r, a], T, tnorm, valid[r])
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
            length = length_sum(child_f, insub[r])
            if length > 1e-12 * tlen[r]:
                s = tlen[r] / length
                top = child_w.max()
                if top > 0.0 and s * top > wcap:
                    s = wcap / top
                W[r, worst] = s * child_w
                F[r, worst] = s * child_f
                fit[worst] = fitness(F[r, worst], T, tnorm, valid[r])
                if fit[worst] > best_fit[r]:
                    best_fit[r] = fit[worst]
                    best[r] = W[r, worst]
            hist[r, g + 1] = best_fit[r]
    return best, best_fit


@njit(cache=True)
def _energy(Q, c, e0, w):
    """w Q w - 2 c w + e0 for Q (K, K), c (K,), w (K,), skipping the zero weights."""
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
def _rescale_energy(Q, c, e0, w, wmax):
    """Scale w (K,) in place to its least-squares-optimal length within [0, wmax]; return its energy.

    E(s w) = s^2 wQw - 2 s c.w + e0, so one pass over Q gives both the best s and the energy.
    """
    K = w.shape[0]
    cw = 0.0
    wqw = 0.0
    top = 0.0
    for k in range(K):
        if w[k] == 0.0:
            continue
        cw += c[k] * w[k]
        qw = 0.0
        for j in range(K):
            qw += Q[k, j] * w[j]
        wqw += w[k] * qw
        if w[k] > top:
            top = w[k]
    if wqw <= 0.0 or top <= 0.0:
        return e0
    s = cw / wqw
    if s < 0.0:
        s = 0.0
    if s * top > wmax:
        s = wmax / top
    for k in range(K):
        w[k] *= s
    return s * s * wqw - 2.0 * s * cw + e0


@njit(cache=True)
def ga_kernel(Q, c, e0, elites, n_elites, reseed, u, alpha, mut, wmax, sweeps, hist, keep):
    """Run the recommended GA per region; returns best weights (R, K) and energies (R,).

    Q (R, K, K), c (R, K), e0 (R,): the region energies. The population is the bank members, each
    at its least-squares intensity, plus the neutral face (when ``reseed``), plus the first
    ``n_elites`` rows of elites (R, E, K) carried from the previous frame. u (R, G, 3): tournament
    uniforms; alpha (R, G, K) float32: crossover factors; mut (R, G, K): mutation steps (mostly 0).
    hist (R, G + 1) receives the best energy per generation; keep (R, Ek, K) the best Ek individuals
    of the final population, best (polished) first, for the next frame.
    """
    R, K = c.shape
    G = u.shape[1]
    N = (K + 1 if reseed else 0) + n_elites
    W = np.zeros((N, K))
    E = np.empty(N)
    best = np.zeros((R, K))
    best_e = np.full(R, np.inf)
    child = np.empty(K)
    for r in range(R):
        n = 0
        if reseed:
            for k in range(K):
                W[n, :] = 0.0
                q = Q[r, k, k]
                s = c[r, k] / q if q > 0.0 else 0.0
                s = min(max(s, 0.0), wmax)
                W[n, k] = s
                E[n] = s * s * q - 2.0 * s * c[r, k] + e0[r]
                n += 1
            W[n, :] = 0.0
            E[n] = e0[r]
            n += 1
        for i in range(n_elites):
            W[n] = elites[r, i]
            E[n] = _energy(Q[r], c[r], e0[r], W[n])
            n += 1
        if n == 0:
            # no population at all (never from the solver): the neutral face
            best_e[r] = e0[r]
            for g in range(G + 1):
                hist[r, g] = e0[r]
            for slot in range(keep.shape[1]):
                keep[r, slot] = best[r]
            continue
        bi = 0
        for a in range(n):
            if E[a] < E[bi]:
                bi = a
        best_e[r] = E[bi]
        best[r] = W[bi]
        hist[r, 0] = best_e[r]
        for g in range(G):
            if n < 3:
                hist[r, g + 1] = best_e[r]
                continue
            i, j, k3 = pick3(u[r, g], n)  # the same three-way tournament as the paper
            worst, pa, pb = i, j, k3
            if E[pa] > E[worst]:
                worst, pa = pa, worst
            if E[pb] > E[worst]:
                worst, pb = pb, worst
            if E[pb] < E[pa]:
                pa, pb = pb, pa  # pa is the better parent
            for k in range(K):
                v = W[pa, k] + alpha[r, g, k] * (W[pb, k] - W[pa, k]) + mut[r, g, k]
                child[k] = min(max(v, 0.0), wmax)
            e = _rescale_energy(Q[r], c[r], e0[r], child, wmax)
            if e < E[worst]:
                W[worst] = child
                E[worst] = e
                if e < best_e[r]:
                    best_e[r] = e
                    best[r] = child
            hist[r, g + 1] = best_e[r]
        if sweeps > 0:
            w = best[r].copy()
            box_qp(Q[r], c[r], w, wmax, sweeps, 1e-13)
            e = _energy(Q[r], c[r], e0[r], w)
            if e <= best_e[r]:
                best[r] = w
                best_e[r] = e
        # the next frame's elites: the (polished) best, then the best of the rest by energy
        Ek = keep.shape[1]
        keep[r, 0] = best[r]
        used = np.zeros(N, np.bool_)
        for slot in range(1, Ek):
            bj = -1
            for a in range(n):
                if not used[a] and (bj < 0 or E[a] < E[bj]):
                    bj = a
            if bj < 0:
                keep[r, slot] = best[r]
            else:
                used[bj] = True
                keep[r, slot] = W[bj]
    return best, best_e


# The one signature of each kernel, callees before their callers: compiling a caller then reuses the
# callee's compiled code instead of making a second specialisation of it. Arrays are C-contiguous
# float64 except where noted; the solvers pass exactly these types.
SIGNATURES = {
    "_chol_solve": "void(f8[:, ::1], i8[::1], i8, f8[:, ::1], f8[::1], f8[::1])",
    "box_qp": "i8(f8[:, ::1], f8[::1], f8[::1], f8, i8, f8)",
    "fitness": "f8(f8[:, ::1], f8[:, ::1], f8[::1], f8[::1])",
    "length_sum": "f8(f8[:, ::1], f8[::1])",
    "pick3": "UniTuple(i8, 3)(f8[::1], i8)",
    "paper_ga_kernel": "Tuple((f8[:, ::1], f8[::1]))(f8[:, :, ::1], f8[:, :, :, ::1], i8[::1], f8[:, ::1], f8[::1], "
                       "f8[:, ::1], f8[:, ::1], f8[::1], f8[:, :, ::1], f8, f8[:, ::1])",
    "_energy": "f8(f8[:, ::1], f8[::1], f8, f8[::1])",
    "_rescale_energy": "f8(f8[:, ::1], f8[::1], f8, f8[::1], f8)",
    # alpha (the eighth argument) is float32, as drawn: the kernel widens each factor exactly, no copy needed
    "ga_kernel": "Tuple((f8[:, ::1], f8[::1]))(f8[:, :, ::1], f8[:, ::1], f8[::1], f8[:, :, ::1], i8, b1, "
                 "f8[:, :, ::1], f4[:, :, ::1], f8[:, :, ::1], f8, i8, f8[:, ::1], f8[:, :, ::1])",
}


def compile_all() -> None:
    """Load every kernel's signature from numba's cache, compiling (and caching) those that are not there."""
    from ..bank.blend import compile_signatures

    for name, sig in SIGNATURES.items():
        compile_signatures(globals()[name], (sig,))


def load_cached() -> bool | None:
    """Load every kernel's signature from numba's cache without compiling: True if all loaded, False if any
    is missing, None if this numba cannot tell (then only :func:`compile_all` can)."""
    from ..bank.blend import load_overload

    for name, sig in SIGNATURES.items():
        found = load_overload(globals()[name], sig)
        if not found:
            return found
    for name in SIGNATURES:
        globals()[name].disable_compile()
    return True
