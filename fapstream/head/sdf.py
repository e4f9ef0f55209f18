"""The skin of the built-in head as a signed distance function (SDF), and rays cast onto it.

The head is a smooth union of ellipsoids, capsules and cones (cranium, forehead, brow ridge, cheek
bones, nose, muzzle, jaw, chin, neck) with the eye sockets carved out and closed-lid shells put back
over the eyeballs. Eye openings, lips and the mouth are not in the SDF: ``head_geometry`` builds them
explicitly and takes everything else from rays cast onto this surface.

Units are centimetres, MPEG-4 axes (x toward the face's own left, y up, z out of the face); y = 0 is
the pupils' height and z = 0 the plane of the ear canals.
"""

from __future__ import annotations

import numpy as np

# Eyeball: centre of the left eye (the right one is its mirror) and radius.
EYE_CENTRE = np.array([3.15, 0.0, 7.05])
EYE_RADIUS = 1.15
LID_SHELL = 1.43  # radius of the closed-lid skin shell around the eyeball centre


def _len(v: np.ndarray) -> np.ndarray:
    return np.sqrt(np.einsum("...i,...i->...", v, v))


def sd_ellipsoid(p: np.ndarray, c, r) -> np.ndarray:
    """Approximate signed distance from points p (N, 3) to an axis-aligned ellipsoid (centre c, radii r)."""
    r = np.asarray(r, float)
    q = (p - np.asarray(c, float)) / r
    k0 = _len(q)
    k1 = _len(q / r)
    return k0 * (k0 - 1.0) / np.maximum(k1, 1e-9)


def sd_ellipsoid_rot(p: np.ndarray, c, r, rx: float = 0.0, ry: float = 0.0) -> np.ndarray:
    """Ellipsoid turned by rx (about x) then ry (about y) radians; p (N, 3)."""
    q = p - np.asarray(c, float)
    cx, sx = np.cos(rx), np.sin(rx)
    cy, sy = np.cos(ry), np.sin(ry)
    # world -> local is the inverse rotation: undo ry, then rx
    x = cy * q[:, 0] - sy * q[:, 2]
    z = sy * q[:, 0] + cy * q[:, 2]
    y = cx * q[:, 1] + sx * z
    z = -sx * q[:, 1] + cx * z
    return sd_ellipsoid(np.stack([x, y, z], 1), (0, 0, 0), r)


def sd_sphere(p: np.ndarray, c, r: float) -> np.ndarray:
    """Signed distance to a sphere; p (N, 3)."""
    return _len(p - np.asarray(c, float)) - r


def sd_capsule(p: np.ndarray, a, b, r: float) -> np.ndarray:
    """Signed distance to a capsule (segment a-b, radius r); p (N, 3)."""
    a = np.asarray(a, float)
    ba = np.asarray(b, float) - a
    pa = p - a
    h = np.clip(pa @ ba / (ba @ ba), 0.0, 1.0)
    return _len(pa - h[:, None] * ba) - r


def sd_round_cone(p: np.ndarray, a, b, r1: float, r2: float) -> np.ndarray:
    """Signed distance to a cone with spherical ends (radius r1 at a, r2 at b); p (N, 3)."""
    a = np.asarray(a, float)
    ba = np.asarray(b, float) - a
    l2 = ba @ ba
    rr = r1 - r2
    a2 = l2 - rr * rr
    il2 = 1.0 / l2
    pa = p - a
    y = pa @ ba
    z = y - l2
    x2 = np.einsum("ij,ij->i", pa * l2 - y[:, None] * ba, pa * l2 - y[:, None] * ba)
    y2 = y * y * l2
    z2 = z * z * l2
    k = np.sign(rr) * rr * rr * x2
    d_mid = (np.sqrt(np.maximum(x2 * a2 * il2, 0.0)) + y * rr) * il2 - r1
    d_b = np.sqrt(x2 + z2) * il2 - r2
    d_a = np.sqrt(x2 + y2) * il2 - r1
    return np.where(np.sign(z) * a2 * z2 > k, d_b, np.where(np.sign(y) * a2 * y2 < k, d_a, d_mid))


def smin(a: np.ndarray, b: np.ndarray, k: float) -> np.ndarray:
    """Polynomial smooth minimum (smooth union) with blend radius k."""
    h = np.clip(0.5 + 0.5 * (b - a) / k, 0.0, 1.0)
    return b + (a - b) * h - k * h * (1.0 - h)


def smax(a: np.ndarray, b: np.ndarray, k: float) -> np.ndarray:
    """Polynomial smooth maximum (smooth intersection / subtraction of -b) with blend radius k."""
    return -smin(-a, -b, k)


def _pair(f, p: np.ndarray, *args, **kw) -> tuple[np.ndarray, np.ndarray]:
    """A bilateral primitive given for the left side, evaluated for both sides."""
    q = p * np.array([-1.0, 1.0, 1.0])
    return f(p, *args, **kw), f(q, *args, **kw)


def _both(f, p: np.ndarray, *args, k: float | None = None, **kw) -> np.ndarray:
    a, b = _pair(f, p, *args, **kw)
    return np.minimum(a, b) if k is None else smin(a, b, k)


def skin_sdf(p: np.ndarray) -> np.ndarray:
    """Signed distance (negative inside) of points p (N, 3) to the closed head skin, cm."""
    p = np.asarray(p, float)
    x, y, z = p[:, 0], p[:, 1], p[:, 2]
    # cranium: narrower at the front (temples) than at the back (parietals)
    taper = 1.0 - 0.075 * np.clip((z + 0.6) / 9.7, -1.2, 1.2)
    pc = np.stack([x / taper, y, z], 1)
    d = sd_ellipsoid(pc, (0, 2.3, -0.6), (7.45, 9.5, 9.65))
    d = smin(d, sd_ellipsoid(p, (0, 3.6, 3.6), (6.1, 6.0, 6.0)), 2.0)  # forehead
    # midface and jaw
    d = smin(d, sd_ellipsoid(p, (0, -3.0, 4.0), (5.5, 4.6, 5.3)), 2.0)
    d = smin(d, _both(sd_capsule, p, (1.8, -9.4, 7.0), (4.4, -7.9, 1.9), 0.85), 2.0)  # mandible body
    d = smin(d, _both(sd_capsule, p, (4.4, -7.9, 1.9), (5.1, -3.2, 0.4), 0.85), 2.0)  # ramus
    d = smin(d, sd_ellipsoid(p, (0, -9.2, 8.0), (2.0, 1.45, 1.75)), 1.2)  # chin
    d = smin(d, sd_ellipsoid(p, (0, -6.8, 5.3), (4.0, 3.3, 4.2)), 1.6)  # lower face
    d = smin(d, sd_ellipsoid(p, (0, -5.55, 6.9), (3.2, 2.3, 3.3)), 1.2)  # muzzle (dental arch)
    # cheeks
    d = smin(d, _both(sd_ellipsoid, p, (4.6, -1.0, 5.6), (1.65, 0.9, 2.15)), 1.5)  # zygoma
    d = smin(d, _both(sd_ellipsoid, p, (3.6, -3.2, 6.9), (1.9, 1.7, 1.65)), 1.5)  # malar fat pad
    d = smin(d, _both(sd_ellipsoid, p, (3.8, -5.2, 6.1), (1.7, 1.9, 2.0)), 1.5)  # buccal fat
    d = smin(d, _both(sd_ellipsoid, p, (4.6, -5.0, 3.2), (1.0, 2.4, 2.2)), 1.8)  # masseter
    d = smin(d, _both(sd_ellipsoid, p, (4.1, -3.5, 5.5), (1.4, 1.8, 2.2)), 1.8)  # soft lateral cheek
    d = smin(d, _both(sd_ellipsoid, p, (5.3, 2.6, 4.6), (1.3, 1.9, 2.2)), 1.8)  # temple
    # brow ridge
    d = smin(d, sd_ellipsoid(p, (0, 1.75, 7.45), (5.3, 1.25, 2.25)), 1.0)
    # eye sockets, then the lid shells over the eyeballs
    d = smax(d, -_both(sd_ellipsoid, p, (3.15, 0.0, 8.35), (1.95, 1.3, 1.45)), 0.9)
    d = smin(d, _both(sd_sphere, p, EYE_CENTRE, LID_SHELL), 0.45)
    # nose: a narrow ridge, a wider lower body, the tip, the columella; the alae join the cheeks
    # with a tighter blend so the alar groove stays visible
    nose = sd_round_cone(p, (0, 0.9, 8.95), (0, -2.5, 11.05), 0.55, 0.56)
    nose = smin(nose, sd_ellipsoid(p, (0, -2.55, 9.5), (0.95, 1.3, 1.75)), 0.5)
    nose = smin(nose, sd_ellipsoid(p, (0, -3.0, 11.25), (0.78, 0.62, 0.7)), 0.35)
    nose = smin(nose, sd_capsule(p, (0, -3.45, 11.0), (0, -3.85, 10.3), 0.24), 0.25)  # columella
    d = smin(d, nose, 0.8)
    alae = _both(sd_ellipsoid_rot, p, (1.0, -3.35, 10.0), (0.48, 0.55, 0.75), ry=0.25)
    d = smin(d, smin(alae, nose, 0.45), 0.6)
    d = smax(d, -_both(sd_ellipsoid_rot, p, (0.5, -3.76, 10.75), (0.24, 0.14, 0.42), rx=0.2, ry=-0.35), 0.1)
    # neck: leans forward going up, widens a little toward the shoulders; its top is hidden in the head
    zc = -1.2 - 0.12 * (y + 10.0)
    wid = 1.0 + 0.08 * np.clip((-14.0 - y) / 4.0, 0.0, 1.0) ** 2
    dn = sd_ellipsoid(np.stack([x / wid, np.zeros_like(y), z - zc], 1), (0, 0, 0), (5.5, 1.0, 4.9))
    dn = smax(np.maximum(dn, y), -16.5 - y, 1.2)
    d = smin(d, dn, 2.2)
    return d


def raycast(origin: np.ndarray, dirs: np.ndarray, sdf=skin_sdf, t_max: float = 24.0, step: float = 0.3,
            iters: int = 26, inward: bool = True) -> np.ndarray:
    """Crossing of rays origin + t * dirs (dirs (N, 3) unit, origin (3,) or (N, 3)) with the SDF surface.

    ``inward``: the origin is inside; march from ``t_max`` toward it, so the outermost crossing is found.
    Otherwise the origin is outside and the first crossing from it is found. Returns t (N,), NaN on a miss.
    """
    dirs = np.asarray(dirs, float)
    n = len(dirs)
    o = np.broadcast_to(np.asarray(origin, float), (n, 3))
    ts = np.arange(t_max, 0.0, -step) if inward else np.arange(0.0, t_max + step, step)
    out_t = np.full(n, np.nan)  # a t outside the solid
    in_t = np.full(n, np.nan)  # the neighbouring t inside
    prev = np.full(n, ts[0])
    todo = np.ones(n, bool)
    for t in ts:
        idx = np.nonzero(todo)[0]
        if idx.size == 0:
            break
        inside = sdf(o[idx] + t * dirs[idx]) < 0
        hit = idx[inside]
        out_t[hit] = prev[hit]
        in_t[hit] = t
        todo[hit] = False
        prev[idx] = t
    ok = ~np.isnan(in_t)
    a, b = in_t[ok], out_t[ok]
    oo, dd = o[ok], dirs[ok]
    for _ in range(iters):
        m = 0.5 * (a + b)
        ins = sdf(oo + m[:, None] * dd) < 0
        a = np.where(ins, m, a)
        b = np.where(ins, b, m)
    res = np.full(n, np.nan)
    res[ok] = 0.5 * (a + b)
    return res
