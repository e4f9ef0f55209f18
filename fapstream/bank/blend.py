"""The inner loop that turns region weights into a mesh (runs once per rendered frame): numba's compiled
loop, or its numpy mirror, which gives bit-identical meshes.

Which one runs is chosen once per process. :mod:`fapstream.solvers.jit` makes that choice for every kernel
and tells this module (:func:`use`). Where no solver ran (a render worker, a script that only builds
meshes), the first blend chooses for itself: ``FAPSTREAM_KERNELS=numpy`` or ``compiled`` as asked, and
``auto`` (the default) takes the compiled loop only if numba's on-disk cache already holds it, so the
blend never compiles on a user's critical path; the background compile the solvers start fills the cache.
"""

from __future__ import annotations

import os
import threading

import numpy as np

from ..errors import ConfigError

# One signature per output precision: float64 for solving and evaluation, float32 for renderers.
SIGNATURES = (
    "void(f4[:, :, ::1], f4[:, ::1], f8[:, ::1], i8[::1], f8[:, ::1])",
    "void(f4[:, :, ::1], f4[:, ::1], f4[:, ::1], i8[::1], f4[:, ::1])",
)

_lock = threading.RLock()
_chosen = None  # the function blend_regions runs, once chosen
_dispatcher = None  # the numba dispatcher of _loop, made on first need (importing numba takes a fraction of a second)


def _loop(disp, regions, w, used, out):
    """out (V, 3) += sum over used entries k of (sum_r regions[v, r] * w[r, k]) * disp[k, v].

    disp (K, V, 3) float32, regions (V, R) float32, w (R, K), used (n,) int64; one pass over the
    vertices, touching only the entries with a weight (solutions are sparse). Compiled by numba.
    """
    V = out.shape[0]
    R = regions.shape[1]
    n = used.shape[0]
    for v in range(V):
        ax = 0.0
        ay = 0.0
        az = 0.0
        for j in range(n):
            k = used[j]
            f = 0.0
            for r in range(R):
                f += regions[v, r] * w[r, k]
            if f != 0.0:
                ax += f * disp[k, v, 0]
                ay += f * disp[k, v, 1]
                az += f * disp[k, v, 2]
        out[v, 0] += ax
        out[v, 1] += ay
        out[v, 2] += az


@np.errstate(all="ignore")  # the loop computes non-finite numbers silently too
def blend_regions_np(disp, regions, w, used, out):
    """The numpy mirror of the compiled loop, bit-identical to it (same arguments, out (V, 3) updated in place).

    The loop's per-vertex sums run in the same order, vectorised over the vertices: f over the regions,
    then the displacement over the used entries. A product regions * w is rounded in the type numba
    gives it (float32 when w is), and the sums are float64 as in the loop. Terms the loop skips (a zero
    weight, f == 0) are left out or added as the +-0.0 they are, which changes nothing: a sum started at
    +0.0 is never -0.0. That holds for finite numbers; should the result not be finite, it is redone
    term by term with the loop's own skips.
    """
    V, R = regions.shape
    ptype = np.result_type(regions.dtype, w.dtype)
    cols = np.ascontiguousarray(regions.T)  # (R, V): each region's weights contiguous
    skip_zero = bool(np.isfinite(cols).all())
    wl = w[:, used].T.tolist()  # (n, R) the weights of the used entries
    f = np.empty(V)
    p = np.empty(V, ptype)
    # the displacement sums as (3, V), one contiguous row per axis: numpy's fast layout for f * disp[k].T
    term = np.empty((3, V))
    acc = np.zeros((3, V))
    for k, wk in zip(used.tolist(), wl, strict=True):
        rs = [r for r in range(R) if wk[r] != 0.0] if skip_zero else list(range(R))
        if not rs:
            continue  # f == 0 at every vertex
        _region_factor(cols, w, k, rs, p, f)
        np.multiply(f, disp[k].T, out=term)
        np.add(acc, term, out=acc)
    if not np.isfinite(acc).all():
        acc[:] = 0.0
        for k in used.tolist():
            _region_factor(cols, w, k, range(R), p, f)
            np.multiply(f, disp[k].T, out=term)
            # the loop skips f == 0; adding -0.0 is an exact no-op, even where 0 * disp is not
            term[:, f == 0.0] = -0.0
            np.add(acc, term, out=acc)
    np.add(out, acc.T, out=out, casting="same_kind")


def _region_factor(cols, w, k, rs, p, f):
    """f (V,) = the loop's sum over the regions rs of cols[r] * w[r, k], in the buffer p for the products."""
    first = True
    for r in rs:
        np.multiply(cols[r], w[r, k], out=p)
        if first:
            # the loop starts f at 0.0: 0.0 + p equals p except that a -0.0 becomes +0.0
            np.add(p, 0.0, out=f, casting="unsafe")
            first = False
        else:
            np.add(f, p, out=f)


def blend_regions(disp, regions, w, used, out):
    """out (V, 3) += sum over used entries k of (sum_r regions[v, r] * w[r, k]) * disp[k, v].

    disp (K, V, 3) float32, regions (V, R) float32, w (R, K) and out (V, 3) both float64 or both
    float32, used (n,) int64: the entries with a weight. Runs the compiled loop or its numpy mirror.
    """
    fn = _chosen if _chosen is not None else _choose()
    fn(disp, regions, w, used, out)


def use(path: str) -> None:
    """Make this process blend with the ``compiled`` loop or the ``numpy`` mirror (compiling if need be)."""
    global _chosen
    with _lock:
        if path == "numpy":
            _chosen = blend_regions_np
        elif path == "compiled":
            _chosen = compiled(load_only=False)
        else:
            raise ValueError(f"blend path must be compiled or numpy, got {path!r}")


def path() -> str | None:
    """Which implementation this process blends with (``compiled``, ``numpy``), None while not yet chosen."""
    if _chosen is None:
        return None
    return "numpy" if _chosen is blend_regions_np else "compiled"


def compiled(load_only: bool):
    """The compiled blend with both signatures, loaded from numba's cache or compiled into it;
    with ``load_only``, None unless the cache already holds both (nothing is compiled)."""
    global _dispatcher
    from numba import njit

    with _lock:
        if _dispatcher is None:
            _dispatcher = njit(cache=True)(_loop)
        if load_only:
            if not all(load_overload(_dispatcher, sig) for sig in SIGNATURES):
                return None
            _dispatcher.disable_compile()
        else:
            compile_signatures(_dispatcher, SIGNATURES)
        return _dispatcher


def _choose():
    """Choose for the blend alone (no solver chose for this process); see the module docstring."""
    global _chosen
    mode = os.environ.get("FAPSTREAM_KERNELS", "auto").strip().lower() or "auto"
    if mode not in ("auto", "compiled", "numpy"):
        raise ConfigError(f"FAPSTREAM_KERNELS={mode!r}: expected one of auto, compiled, numpy")
    with _lock:
        if _chosen is not None:
            return _chosen
        if mode == "compiled":
            _chosen = compiled(load_only=False)
        elif mode == "numpy":
            _chosen = blend_regions_np
        else:
            try:
                _chosen = compiled(load_only=True) or blend_regions_np
            except Exception:  # numba missing or broken: the mirror gives the same meshes
                _chosen = blend_regions_np
        return _chosen


def compile_signatures(dispatcher, signatures) -> None:
    """Give a numba dispatcher each signature, from numba's cache or compiled into it, then freeze it to them."""
    dispatcher.disable_compile(False)  # a frozen dispatcher refuses even a signature it already has
    for sig in signatures:
        dispatcher.compile(sig)
    dispatcher.disable_compile()


def load_overload(dispatcher, sig: str) -> bool | None:
    """Give a numba dispatcher signature ``sig`` from numba's on-disk cache, compiling nothing.

    True when it is there (now loaded), False when the cache does not hold it (or holds a stale copy),
    None when this numba's internals differ from what this relies on (then only compiling can tell).
    """
    try:
        from numba.core import sigutils
        from numba.core.compiler_lock import global_compiler_lock

        with global_compiler_lock:
            args, _ = sigutils.normalize_signature(sig)
            if tuple(args) in dispatcher.overloads:
                return True
            # what Dispatcher.compile does before it compiles (numba 0.5x-0.6x), without the compiling
            cres = dispatcher._cache.load_overload(sig, dispatcher.targetctx)
            if cres is None:
                return False
            dispatcher.targetctx.insert_user_function(cres.entry_point, cres.fndesc, [cres.library])
            dispatcher.add_overload(cres)
            return True
    except (AttributeError, ImportError, TypeError):
        return None
