"""Action units of the built-in head, made by a muscle model on its neutral mesh.

The model, in the spirit of Waters' muscles for facial animation:

- **linear muscles**: an attachment point on bone and an insertion point in the skin; a contraction
  pulls the skin inside a cone around the attachment-insertion axis toward the attachment, with
  cosine fall-off in angle and distance (zero at the attachment, full at the insertion, fading past it);
  the pull is mostly tangent to the skin, as skin slides over fat and bone;
- **sphincters** (orbicularis oris): skin around an ellipse squeezed toward its centre, optionally pushed
  forward (pucker, funnel);
- **the jaw**: the mandible turns about a hinge axis through the condyles (and glides forward); the
  chin, lower lip, lower teeth, tongue and lower mouth bag follow with smooth weights;
- **the eyelids** turn about the eyeball centre, so a closing lid slides over the eyeball and stays on
  the sphere it started on (never inside the eyeball); the closing angle is per lid column, so the
  upper rim meets the lower rim;
- **secondary skin effects** that feature-point motion alone cannot predict: the cheek bulge of a smile,
  forehead furrows when the brows rise, glabella wrinkles of a frown, the nasolabial fold deepening,
  crow's feet, nose-bridge wrinkles, the chin boss puckering under the mentalis, the lip roll and
  protrusion.

Every AU of :mod:`fapstream.face.aus` is a displacement target ``(V, 3) float32`` at full strength
(a strong but plausible expression). Sided units are built for the face's left (+x) and mirrored.
Rigid parts (eyeballs, upper teeth, ears) never move; the lower teeth and tongue move only with the jaw.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..face.aus import ACTION_UNITS
from ..util.geometry import vertex_adjacency, vertex_normals
from .geometry import JAW_HINGE, MOUTH_W, MOUTH_Y, MOUTH_Z, MX, N_EYE, N_MOUTH, PART_LIST, HeadGeometry
from .sdf import skin_sdf

MOUTH_CORNER = np.array([MOUTH_W, MOUTH_Y + 0.03, 9.27])
BROW_BAND_RINGS = 3  # edge rings of skin around the brows that move with them (see brows_as_one)


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-12)


def _smoothstep(x) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def sdf_normals(P: np.ndarray, h: float = 0.05) -> np.ndarray:
    """(N, 3) unit gradients of the skin SDF at points P (N, 3), by central differences."""
    g = np.zeros_like(P)
    for i in range(3):
        e = np.zeros(3)
        e[i] = h
        g[:, i] = skin_sdf(P + e) - skin_sdf(P - e)
    return _unit(g)


@dataclass
class FaceContext:
    """Per-vertex fields the muscles need; all arrays have one row per vertex (V)."""

    V: np.ndarray  # (V, 3) neutral positions
    N: np.ndarray  # (V, 3) unit normals
    S: np.ndarray  # (V, 3) smooth 'sliding' directions' normal: the skin SDF gradient (ignores lips and lids)
    level: np.ndarray  # (V,) the skin SDF at each neutral vertex (0 on the skin; lids, lips are off it)
    brow_band: np.ndarray  # (V,) bool: the brows and the skin within a few millimetres of them
    free: np.ndarray  # (V,) how much ordinary muscle pull a vertex takes (0 on rigid parts, lid rims, deep mouth)
    lower: np.ndarray  # (V,) 1 on the lower-lip / jaw side of the mouth, 0 on the upper side
    jaw: np.ndarray  # (V,) jaw rotation weight
    left: np.ndarray  # (V,) 1 on the face's left, 0 on its right, 0.5 on the midline (smooth)
    mouth_t: np.ndarray  # (V,) lip profile coordinate: <0 skin, 0 border, 1 contact, 2 vestibule, >2 bag; NaN elsewhere
    mouth_side: np.ndarray  # (V,) +1 upper lip, -1 lower lip, 0 corner, NaN outside the mouth rings
    mirror: np.ndarray  # (V,) mirror vertex index
    geo: HeadGeometry


def mouth_fields(geo: HeadGeometry, V: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-vertex fields around the mouth: (t (V,) position along the lips, side (V,), sin_psi (V,))."""
    r = geo.mouth
    n = len(V)
    t = np.full(n, np.nan)
    side = np.full(n, np.nan)
    sin_psi = np.full(n, np.nan)
    psi = 2 * np.pi * np.arange(N_MOUTH) / N_MOUTH
    ns = len(r["skin"])
    rings = [(ids, -1.0 + k / ns) for k, ids in enumerate(r["skin"])]
    rings += [(r["border"], 0.0)] + list(zip(r["red"], [0.15, 0.33, 0.52, 0.7, 0.86], strict=True))
    rings += [(r["contact"], 1.0)] + list(zip(r["inner"], [1.2, 1.45, 1.75, 2.0], strict=True))
    rings += list(zip(r["bag"], [2.25, 2.5, 2.75, 3.0, 3.25], strict=True))
    for ids, tv in rings:
        t[ids] = tv
        side[ids] = r["side"]
        sin_psi[ids] = np.sin(psi)
    t[r["throat"]] = 3.5
    side[r["throat"]] = 0.0
    sin_psi[r["throat"]] = 0.0
    return t, side, sin_psi


INNER_SPLIT = -0.6  # how much wider the jaw's split is per ring unit behind the lip contact


def _jaw_weight(V: np.ndarray, t: np.ndarray, sin_psi: np.ndarray, geo: HeadGeometry) -> tuple[np.ndarray, np.ndarray]:
    """Jaw weight (V,) and lower-lip weight (V,)."""
    x, y, z = V[:, 0], V[:, 1], V[:, 2]
    ax = np.abs(x)
    # the split between the cheek (upper face) and the jaw runs from the mouth corners up toward the ear lobes
    y_split = MOUTH_Y + 2.3 * _smoothstep((ax - MOUTH_W) / 3.0) ** 0.8
    width = 0.8 + 1.6 * _smoothstep((ax - MOUTH_W) / 2.5)
    w_pos = _smoothstep((y_split - y + 0.35 * width) / width)
    # under the jaw line the skin of the throat takes less and less of the jaw's motion
    y_jl = -10.4 + 2.2 * (ax / 5.0) ** 2
    w_pos = w_pos * np.where(y < y_jl, _smoothstep(1.0 - (y_jl - y) / 4.5), 1.0)
    w_pos = w_pos * _smoothstep((z + 1.5) / 3.0)
    # on the lips and in the mouth bag the split follows the lip contact, meeting at the corners
    # wide: the opening tapers to the corners like a lens; wider still behind the lip contact, where the rings
    # bunch at the corners and a sharp split turns their small triangles over as the jaw drops
    soft = 0.45 * (1.0 + INNER_SPLIT * np.clip(np.nan_to_num(t, nan=0.0) - 1.0, 0.0, 1.0))
    w_psi = 0.5 - 0.5 * np.tanh(sin_psi / soft)
    inm = ~np.isnan(t)
    w = w_pos.copy()
    lip = inm & (t >= 0)
    w[lip] = w_psi[lip]
    sk = inm & (t < 0)
    f = _smoothstep((t[sk] + 1.0) / 0.85)  # 0 on the outermost skin ring, 1 at the border
    w[sk] = (1 - f) * w_pos[sk] + f * w_psi[sk]
    lower = w.copy()
    lower[~inm] = _smoothstep((MOUTH_Y - y[~inm] + 0.3) / 0.9)
    for g in ("teeth_lower", "tongue"):
        w[geo.groups[g]] = 1.0
    for g in ("teeth_upper", "eyeball_L", "eyeball_R", "ear_L", "ear_R"):
        w[geo.groups[g]] = 0.0
    return w, lower


def _mesh_smooth(w: np.ndarray, F: np.ndarray, free: np.ndarray, iterations: int = 12) -> np.ndarray:
    """(V,) field w averaged over mesh neighbours ``iterations`` times on the ``free`` vertices (the others
    hold): a weight the mesh samples across a steep ramp (the jaw's split beside the mouth corners, a few
    millimetres wide) would otherwise fold the triangles spanning it."""
    A, deg = vertex_adjacency(F, len(w))
    deg = np.maximum(deg, 1.0)
    out = w.copy()
    for _ in range(iterations):
        out = np.where(free, (A @ out) / deg, out)
    return out


def context(geo: HeadGeometry) -> FaceContext:
    """The muscle model's view of a head."""
    V = geo.V
    N = vertex_normals(V, geo.F)
    t, side, sin_psi = mouth_fields(geo, V)
    jaw, lower = _jaw_weight(V, t, sin_psi, geo)
    skin = np.zeros(len(V), bool)
    skin[geo.F[geo.part == PART_LIST.index("skin")].ravel()] = True
    skin &= np.isnan(t) | (t < 0)  # not the lips: they split sharply at the contact line
    jaw = _mesh_smooth(jaw, geo.F, skin)
    lower = _mesh_smooth(lower, geo.F, skin)
    free = np.ones(len(V))
    for g in ("teeth_upper", "teeth_lower", "tongue", "eyeball_L", "eyeball_R", "ear_L", "ear_R"):
        free[geo.groups[g]] = 0.0
    # deep in the mouth the bag barely follows the lips
    bag = ~np.isnan(t) & (t > 2.0)
    free[bag] = np.clip(1.0 - (t[bag] - 2.0) / 1.25, 0.0, 1.0) ** 1.2
    # lid rims, margins and the conjunctiva move only by lid rotation; the lid skin blends in
    ramp = [1.0, 1.0, 0.95, 0.8, 0.6, 0.4, 0.2, 0.0]  # skin rings, outermost first
    for s in ("L", "R"):
        e = geo.eye[s]
        for ids, wv in zip(e["skin"], ramp, strict=True):
            free[ids] = wv
        for ids in [e["margin"], e["rim"], *e["lining"], np.array([e["back"]])]:
            free[ids] = 0.0
    left = 0.5 + 0.5 * np.tanh(V[:, 0] / 0.35)
    brow = np.zeros(len(V), bool)
    brow[geo.F[geo.part == PART_LIST.index("brows")].ravel()] = True
    band = brow.copy()
    for _ in range(BROW_BAND_RINGS):
        band[geo.F[band[geo.F].any(axis=1)].ravel()] = True
    band &= free >= 1.0
    return FaceContext(V=V, N=N, S=sdf_normals(V), level=skin_sdf(V), brow_band=band, free=free, lower=lower,
                       jaw=jaw, left=left, mouth_t=t, mouth_side=side, mirror=geo.mirror, geo=geo)


# ----------------------------------------------------------------------------------------------
# Primitives (all return (V, 3) displacements)
# ----------------------------------------------------------------------------------------------

def slide(ctx: FaceContext, d: np.ndarray, keep_normal: float = 0.25) -> np.ndarray:
    """Displacements d (V, 3) as skin sliding over the skull: the tangential part is carried along the skin
    surface (each moved vertex is put back on its own level set of the skin SDF, so skin pulled over a
    curved brow ridge or cheek stays on it instead of leaving it along the tangent plane), and
    ``keep_normal`` of the normal part is kept (bunching, bulging)."""
    nn = np.einsum("ij,ij->i", d, ctx.S)
    t = d - nn[:, None] * ctx.S
    moved = np.einsum("ij,ij->i", t, t) > 1e-8
    if moved.any():
        V = ctx.V[moved]
        P = V + t[moved]
        level = ctx.level[moved]
        for _ in range(2):  # Newton steps onto the level set (the SDF's gradient has unit length)
            P -= (skin_sdf(P) - level)[:, None] * sdf_normals(P)
        t[moved] = P - V
    return t + keep_normal * nn[:, None] * ctx.S


def linear_muscle(ctx: FaceContext, attach, insert, pull: float, angle: float = 30.0, reach: float = 2.0,
                  mask: np.ndarray | None = None, keep_normal: float = 0.25, start: float = 0.35) -> np.ndarray:
    """A Waters linear muscle contracting by ``pull`` cm at its insertion.

    ``angle``: half-angle (degrees) of the cone of influence around attachment -> insertion;
    ``reach``: how far past the insertion (cm) the pull fades to 0; ``start``: fraction of the muscle
    length (from the attachment) where skin starts to move.
    """
    A = np.asarray(attach, float)
    ins = np.asarray(insert, float)
    ax = ins - A
    L = np.linalg.norm(ax)
    v = ctx.V - A
    D = np.linalg.norm(v, axis=1)
    cosa = (v @ ax) / np.maximum(D * L, 1e-12)
    alpha = np.degrees(np.arccos(np.clip(cosa, -1, 1)))
    ang = np.where(alpha < angle, np.cos(alpha / angle * np.pi / 2), 0.0)
    rad = np.where(D <= L, _smoothstep((D / L - start) / (1 - start)),
                   np.where(D < L + reach, np.cos((D - L) / reach * np.pi / 2), 0.0))
    w = ang * rad * ctx.free * (1.0 if mask is None else mask)
    d = _unit(A - ctx.V) * (pull * w)[:, None]
    return slide(ctx, d, keep_normal)


def blob(ctx: FaceContext, centre, radii) -> np.ndarray:
    """(V,) smooth ellipsoidal weight: 1 at ``centre``, fading over ``radii`` (cm, per axis)."""
    q = (ctx.V - np.asarray(centre, float)) / np.asarray(radii, float)
    r2 = np.einsum("ij,ij->i", q, q)
    return np.exp(-r2) * ctx.free


def bulge(ctx: FaceContext, centre, radii, amount: float, mask: np.ndarray | None = None) -> np.ndarray:
    """Skin pushed out (amount > 0) or in along its normals, ellipsoidal fall-off."""
    w = blob(ctx, centre, radii) * (1.0 if mask is None else mask)
    return (amount * w)[:, None] * ctx.S


def move(ctx: FaceContext, centre, radii, vec, mask: np.ndarray | None = None) -> np.ndarray:
    """Skin near ``centre`` translated by ``vec`` with ellipsoidal fall-off."""
    w = blob(ctx, centre, radii) * (1.0 if mask is None else mask)
    return w[:, None] * np.asarray(vec, float)[None]


def grooves(ctx: FaceContext, coord: np.ndarray, lines, width: float, depth: float, region: np.ndarray) -> np.ndarray:
    """Wrinkles: narrow grooves along the normal where ``coord`` (V,) equals one of ``lines``, inside ``region`` (V,),
    with the skin between them bunched up a little."""
    g = np.zeros(len(ctx.V))
    for c in lines:
        g += np.exp(-((coord - c) / width) ** 2)
    prof = -depth * g + 0.25 * depth * (1 - np.clip(g, 0, 1))
    return (prof * region * ctx.free)[:, None] * ctx.S


def fold_line(ctx: FaceContext, a, b, groove: float, ridge: float, width: float = 0.3) -> np.ndarray:
    """A skin fold along the front-plane segment a -> b (x, y), left side: a groove on the line and a ridge
    lateral to it (the nasolabial fold)."""
    a = np.asarray(a, float)
    b = np.asarray(b, float)
    p = ctx.V[:, :2]
    ab = b - a
    L = np.linalg.norm(ab)
    t = np.clip((p - a) @ ab / (L * L), 0, 1)
    foot = a + t[:, None] * ab
    nrm = np.array([ab[1], -ab[0]]) / L  # points laterally (to +x) for a line going down and out
    if nrm[0] < 0:
        nrm = -nrm
    s = (p - foot) @ nrm
    along = np.sin(np.pi * np.clip((p - a) @ ab / (L * L), 0, 1)) ** 0.6
    front = _smoothstep((ctx.V[:, 2] - 6.0) / 2.0)
    prof = -groove * np.exp(-(s / width) ** 2) + ridge * np.exp(-((s - 2.2 * width) / (2.0 * width)) ** 2)
    t = np.nan_to_num(ctx.mouth_t, nan=-9.0)
    off_lips = _smoothstep((-0.35 - t) / 0.4)  # the fold stays on the skin beside the lips
    return (prof * along * front * off_lips * ctx.free)[:, None] * ctx.S


def sphincter(ctx: FaceContext, centre, rx: float, ry: float, squeeze: float, forward: float = 0.0,
              mask: np.ndarray | None = None, peak: float = 1.0, squeeze_y: float | None = None) -> np.ndarray:
    """Skin around an ellipse (front plane, radii rx, ry) squeezed toward its centre by ``squeeze`` (fraction of
    the distance; ``squeeze_y`` vertically if given, negative bunches up) and pushed forward by ``forward`` cm."""
    c = np.asarray(centre, float)
    q = ctx.V[:, :2] - c[:2]
    rho = np.sqrt((q[:, 0] / rx) ** 2 + (q[:, 1] / ry) ** 2)
    f = np.where(rho < peak, 1.0, np.exp(-((rho - peak) / 0.6) ** 2))
    front = _smoothstep((ctx.V[:, 2] - (c[2] - 3.0)) / 1.5)
    w = f * front * ctx.free * (1.0 if mask is None else mask)
    d = np.zeros_like(ctx.V)
    sy = squeeze if squeeze_y is None else squeeze_y
    d[:, 0] = -squeeze * q[:, 0] * w
    d[:, 1] = -sy * q[:, 1] * w
    d[:, 2] = forward * w
    return d


def rotate_x(P: np.ndarray, centre: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Points P (N, 3) turned about the x axis through ``centre`` by angle (N,) radians (positive: +y toward -z...
    i.e. points in front of the centre move down)."""
    q = P - centre
    c, s = np.cos(angle), np.sin(angle)
    y = q[:, 1] * c - q[:, 2] * s
    z = q[:, 1] * s + q[:, 2] * c
    return centre + np.stack([q[:, 0], y, z], 1)


def jaw(ctx: FaceContext, open_deg: float = 0.0, forward: float = 0.0, sideways: float = 0.0,
        down: float = 0.0) -> np.ndarray:
    """The mandible: turned open about the condyle hinge, with the condyles gliding forward and down the
    articular eminence, and shifted sideways (toward +x), per jaw weight."""
    w = ctx.jaw
    P = rotate_x(ctx.V, JAW_HINGE, np.radians(open_deg) * w)
    P = P + w[:, None] * np.array([sideways, -down, forward])
    return P - ctx.V


# ----------------------------------------------------------------------------------------------
# Eyelids
# ----------------------------------------------------------------------------------------------

def _lid_columns(ctx: FaceContext, side: str) -> dict:
    """Per eye: vertex ids of each lid ring (rim outward and rim inward) and each ring position's opening angles."""
    geo = ctx.geo
    e = geo.eye[side]
    E = e["centre"]
    sh = geo.eye_shape
    up, lo = sh.upper, sh.lower
    return {"E": E, "gap": _ring_gap(ctx.V[e["rim"]] - E, up, lo, side), "up": up, "lo": lo, "e": e}


def _ring_gap(rel: np.ndarray, up: np.ndarray, lo: np.ndarray, side: str) -> np.ndarray:
    """(N,) angle (about x, through the eye centre) each position of a lid ring (offsets rel (N, 3) from the
    centre, columns in order) must turn to meet the ring's opposite lid at its own x; 0 at the corners."""
    th = np.arctan2(rel[:, 1], rel[:, 2])  # angle in the y-z plane; rotation about x changes it
    x = rel[:, 0] * (1 if side == "L" else -1)
    xl, tl = x[lo | ~up], th[lo | ~up]
    o = np.argsort(xl)
    th_lo_at = np.interp(x, xl[o], tl[o])
    xu, tu = x[up | ~lo], th[up | ~lo]
    o = np.argsort(xu)
    th_up_at = np.interp(x, xu[o], tu[o])
    return np.maximum(np.where(up, th - th_lo_at, np.where(lo, th_up_at - th, 0.0)), 0.0)


# lid weights by ring: first skin ring (next to the margin) outward; lining from the rim inward
_LID_SKIN_UP = [1.0, 1.0, 0.97, 0.9, 0.7, 0.4, 0.15, 0.0]
_LID_SKIN_LO = [1.0, 0.95, 0.8, 0.55, 0.3, 0.12, 0.03, 0.0]
_LID_LINING = [1.0, 0.97, 0.85, 0.55, 0.2, 0.0, 0.0]
_CHEEK_PUSH = [0.15, 0.4, 0.6, 0.6, 0.45, 0.25, 0.08, 0.0]  # a raised cheek bunches the lower lid skin, not its margin


def lids(ctx: FaceContext, side: str, upper: float = 0.0, lower: float = 0.0, upper_deg: float = 0.0,
         lower_deg: float = 0.0, skin_up=None, skin_lo=None, swell: float = 0.0, rims: float = 1.0) -> np.ndarray:
    """Eyelids turned about the eyeball centre.

    ``upper``/``lower``: fraction of the opening each lid closes (upper moves down, lower moves up);
    ``upper_deg``/``lower_deg``: extra rotation in degrees (positive closes). Weights per ring fade from the rim.
    ``swell``: the moved lid also stands off the eyeball by this fraction of its radius, so that blends of
    lid targets (straight lines between rotations) keep clear of the eyeball. ``rims``: how much the lid
    margins (rim, margin, lining) turn with the skin; 0 bunches the lid skin only (a cheek pushing it up),
    which no lid closing at the same time can run into.
    """
    c = _lid_columns(ctx, side)
    e, E = c["e"], c["E"]
    ang_col = np.zeros(N_EYE)
    ang_col[c["up"]] = upper * c["gap"][c["up"]] + np.radians(upper_deg)
    ang_col[c["lo"]] = -(lower * c["gap"][c["lo"]] + np.radians(lower_deg))
    # corners: no rotation; columns next to them keep their own (small) gaps
    skin_up = _LID_SKIN_UP if skin_up is None else skin_up
    skin_lo = _LID_SKIN_LO if skin_lo is None else skin_lo
    n = len(ctx.V)
    ang = np.zeros(n)
    rings = [(e["rim"], rims, rims), (e["margin"], rims, rims)]
    for k, ids in enumerate(e["skin"][::-1]):  # nearest first
        rings.append((ids, skin_up[k], skin_lo[k]))
    for k, ids in enumerate(e["lining"]):
        rings.append((ids, rims * _LID_LINING[k], rims * _LID_LINING[k]))
    wgt = np.zeros(n)
    limit = np.full(n, np.inf)  # (n,) how far each closing skin ring vertex may turn (its cap, upper lid)
    low_limit = np.full(n, -np.inf)  # (n,) ... and the lower lid's (negative: it turns up)
    skin_ids = set(int(v) for ids in e["skin"] for v in ids)
    # where each rim goes: its angle about x after the turn, as a line over x for each lid
    sgn = 1 if side == "L" else -1
    rim = ctx.V[e["rim"]] - E
    target = np.arctan2(rim[:, 1], rim[:, 2]) - ang_col
    lines = {}
    for key, cols in (("up", c["up"]), ("lo", c["lo"])):
        xs = rim[cols, 0] * sgn
        o = np.argsort(xs)
        lines[key] = (xs[o], target[cols][o])
    for ids, wu, wl in rings:
        a = ang_col * np.where(c["up"], wu, wl)
        # a closing ring never turns past the line its own lid's rim goes to: near the corners the rings run
        # up and down, and a column's angle would carry them across the rim, and the upper across the lower
        rel = ctx.V[ids] - E
        th = np.arctan2(rel[:, 1], rel[:, 2])
        xs = rel[:, 0] * sgn
        room_up = th - np.interp(xs, *lines["up"])
        room_lo = np.interp(xs, *lines["lo"]) - th
        cap = np.where(c["up"], np.maximum(room_up, 0.0), np.maximum(room_lo, 0.0))
        closing = (np.sign(a) == np.where(c["up"], 1.0, -1.0)) & (c["up"] | c["lo"])
        ang[ids] = np.where(closing & (np.abs(a) > cap), np.sign(a) * cap, a)
        if int(ids[0]) in skin_ids:
            corner = ~(c["up"] | c["lo"])  # no turn of their own: they stay between the two lines
            limit[ids] = np.where(c["up"] & closing, cap,
                                  np.where(corner, np.maximum(np.interp(xs, *lines["lo"]) - th, 0.0) * 0
                                           + np.maximum(th - np.interp(xs, *lines["lo"]), 0.0), limit[ids]))
            low_limit[ids] = np.where(corner, -np.maximum(np.interp(xs, *lines["up"]) - th, 0.0), low_limit[ids])
        wgt[ids] = np.where(c["up"] | c["lo"], np.where(c["up"], wu, wl), 0.5 * (wu + wl))  # corners may turn
    # across the corners the upper columns turn down and the lower ones up: smoothed over the lid skin and
    # lining (the rim and margin hold), the skin between them stretches instead of folding
    soft = np.zeros(n, bool)
    for ids in list(e["skin"]) + list(e["lining"]):
        soft[ids] = True
    ang = _mesh_smooth(ang, ctx.geo.F, soft, iterations=6)
    # ... and the smoothing does not carry a skin ring past its line either (beside the corners the rings run
    # up and down, and a neighbour's larger turn would bring them across the other lid)
    ang = np.clip(ang, low_limit, limit)
    # a ring's corner vertex ends between its upper and lower neighbours, so that none passes another (the
    # rim and margin too: where the lower lid's line dips below the corner, the closed upper lid goes there)
    corners = np.flatnonzero(~(c["up"] | c["lo"]))
    for ids in [e["rim"], e["margin"], *e["skin"]]:
        rel = ctx.V[ids] - E
        th = np.arctan2(rel[:, 1], rel[:, 2])
        end = th - ang[ids]
        for j in corners:
            i, k = (j - 1) % len(ids), (j + 1) % len(ids)
            if c["lo"][i]:
                i, k = k, i
            if end[i] >= th[i]:  # the upper lid's skin does not come down here: nothing can pass the corner
                continue
            end[i] = max(end[i], end[k])  # the upper neighbour no lower than the lower one
            end[j] = np.clip(end[j], end[k], end[i])
            ang[ids[[i, j]]] = th[[i, j]] - end[[i, j]]
    sel = ang != 0
    d = np.zeros_like(ctx.V)
    if sel.any():
        P = rotate_x(ctx.V[sel], E, ang[sel])
        # the stand-off scales the offset from the centre across the lid (y, z), not along it (x): the corners,
        # which do not turn, would otherwise be pinched by lid skin swelling toward them
        grow = np.ones((int(sel.sum()), 3))
        grow[:, 1:] += (swell * wgt[sel])[:, None]
        P = E + (P - E) * grow
        d[sel] = P - ctx.V[sel]
    return d


# ----------------------------------------------------------------------------------------------
# The action units (left side for sided ones)
# ----------------------------------------------------------------------------------------------

def _region_y(ctx, lo, hi, x_lo, x_hi, soft=0.6):
    x, y = ctx.V[:, 0], ctx.V[:, 1]
    return (_smoothstep((y - lo) / soft) * _smoothstep((hi - y) / soft) * _smoothstep((x - x_lo) / soft)
            * _smoothstep((x_hi - x) / soft) * _smoothstep((ctx.V[:, 2] - 4.0) / 2.0))


def _above_lids(c):
    """(V,) frontalis reach: full on the brows, fading over the upper lid, so a raised brow stretches the lid
    skin instead of dragging (and folding) it over the lid rings, which follow only the lids."""
    return _smoothstep((c.V[:, 1] - 0.9) / 1.0)


def _au1(c):  # inner brow raiser: medial frontalis, forehead furrows curved up in the middle
    L = c.left
    d = linear_muscle(c, (1.2, 9.8, 6.8), (1.3, 1.75, 9.45), 1.4, angle=22, reach=2.2, mask=L * _above_lids(c),
                      start=0.25)
    y = c.V[:, 1] - 0.25 * np.exp(-(c.V[:, 0] / 1.5) ** 2)
    d += grooves(c, y, [3.4, 4.5, 5.6], 0.16, 0.07,
                 _region_y(c, 2.9, 6.4, -2.6, 3.0) * L * np.exp(-((c.V[:, 0] - 0.6) / 2.2) ** 2))
    return d


def _au2(c):  # outer brow raiser: lateral frontalis
    L = c.left
    d = linear_muscle(c, (4.5, 9.2, 5.3), (4.7, 1.7, 8.1), 1.6, angle=21, reach=2.0, mask=L * _above_lids(c),
                      start=0.25)
    d += grooves(c, c.V[:, 1] + 0.08 * (c.V[:, 0] - 3.0) ** 2, [3.5, 4.6, 5.6], 0.16, 0.06,
                 _region_y(c, 2.9, 6.4, 1.6, 6.0) * L)
    return d


def _au4(c):  # brow lowerer: corrugator (down and in), procerus; glabella wrinkles
    L = c.left
    d = linear_muscle(c, (0.5, 1.2, 9.4), (2.7, 2.2, 9.3), 0.7, angle=28, reach=1.8, mask=L, start=0.15)
    # the whole brow comes down (depressor supercilii, orbicularis' brow part), the inner end most, sliding
    # over the brow ridge
    d += slide(c, move(c, (2.1, 2.1, 9.3), (2.4, 1.3, 2.0), (-0.1, -0.65, 0.05), mask=L), keep_normal=0.5)
    d += move(c, (0.0, 1.8, 9.7), (0.9, 1.1, 2.0), (0.0, -0.25, 0.0), mask=L)  # procerus
    # the brow's head is drawn in toward the other (corrugator's medial pull on the skin it lies under)
    d += slide(c, move(c, (1.3, 1.75, 9.7), (0.8, 0.6, 2.0), (-0.2, 0.0, 0.0), mask=L), keep_normal=0.5)
    x = c.V[:, 0]
    reg = _region_y(c, 0.6, 3.4, -0.2, 1.6, soft=0.35) * L
    d += grooves(c, x, [0.42], 0.09, 0.08, reg)  # one vertical glabella line each side, not a disgust's pinch
    d += bulge(c, (1.2, 1.8, 9.6), (0.6, 0.5, 1.0), 0.08, mask=L)
    d += grooves(c, c.V[:, 1], [0.55], 0.12, 0.05, _region_y(c, 0.1, 1.1, -0.2, 0.9, soft=0.3) * L)
    return d


def _au5(c):  # upper lid raiser
    return lids(c, "L", upper_deg=-11.0, skin_up=[1.0, 1.0, 0.9, 0.7, 0.45, 0.2, 0.05, 0.0])


def _au6(c):  # cheek raiser: orbital orbicularis oculi; cheek up and out, crow's feet, lower lid pushed up
    L = c.left
    d = move(c, (3.7, -2.4, 8.4), (1.9, 1.5, 2.0), (0.05, 0.42, 0.05), mask=L)
    d += bulge(c, (3.8, -2.3, 8.5), (1.5, 1.1, 1.5), 0.2, mask=L)
    d += move(c, (4.3, 1.7, 8.2), (1.3, 0.8, 2.0), (-0.05, -0.16, 0.0), mask=L)  # lateral brow down
    d += lids(c, "L", lower=0.2, skin_lo=_CHEEK_PUSH, rims=0.0)  # the cheek bunches the lower lid's skin
    # crow's feet: grooves fanning from the outer eye corner
    v = c.V - np.array([4.45, 0.1, 7.3])
    ang = np.degrees(np.arctan2(v[:, 1], v[:, 0]))
    r = np.hypot(v[:, 0], v[:, 1])
    reg = _smoothstep((r - 0.35) / 0.3) * _smoothstep((1.9 - r) / 0.5) * L * (v[:, 0] > -0.2)
    d += grooves(c, ang, [-30.0, -8.0, 14.0, 35.0], 5.0, 0.06, reg)
    return d


def _au7(c):  # lid tightener: lower lid up and straighter, upper lid a little down
    d = lids(c, "L", lower=0.32, upper=0.1)
    d += bulge(c, (3.15, -0.9, 8.3), (1.0, 0.35, 1.0), 0.05, mask=c.left)
    return d


def _au9(c):  # nose wrinkler: levator labii superioris alaeque nasi
    L = c.left
    d = linear_muscle(c, (1.0, 0.4, 9.2), (1.15, -3.3, 10.3), 0.4, angle=20, reach=1.6, mask=L * (1 - c.lower),
                      start=0.2)
    d += move(c, (1.5, 1.3, 9.3), (1.2, 0.8, 2.0), (-0.03, -0.25, 0.0), mask=L)  # medial brow down
    d += move(c, (0.0, -4.8, 10.4), (1.0, 0.9, 1.5), (0.0, 0.18, 0.0), mask=L * (1 - c.lower))
    reg = _region_y(c, -1.6, 0.9, -0.1, 1.5, soft=0.3) * L
    d += grooves(c, c.V[:, 1] - 0.3 * np.abs(c.V[:, 0]), [-0.9, -0.35, 0.2], 0.11, 0.06, reg)
    d += fold_line(c, (1.65, -3.45), (2.9, -6.4), 0.08, 0.1)
    d += bulge(c, (2.0, -1.6, 9.3), (0.8, 0.7, 1.0), 0.1, mask=L)
    return d


def _au10(c):  # upper lip raiser: levator labii superioris; nasolabial fold deepens
    L = c.left
    up = 1 - c.lower
    d = linear_muscle(c, (1.7, -1.5, 9.2), (1.0, -5.0, 10.5), 0.55, angle=26, reach=1.5, mask=L * up, start=0.2,
                      keep_normal=0.4)
    t = np.nan_to_num(c.mouth_t, nan=-9.0)
    d += move(c, (1.0, -5.6, 10.2), (1.2, 0.5, 1.5), (0.0, 0.2, 0.05), mask=L * up * _smoothstep((t + 0.3) / 1.2))
    d += fold_line(c, (1.65, -3.45), (2.95, -6.6), 0.12, 0.16)
    d += move(c, (1.25, -3.4, 10.1), (0.6, 0.5, 0.8), (0.03, 0.12, 0.0), mask=L)  # ala lifts
    return d


def _fold_smile(c, k=1.0):
    return fold_line(c, (1.7, -3.5), (3.1, -6.9), 0.16 * k, 0.24 * k)


def _au12(c):  # lip corner puller: zygomaticus major; cheek bulge, nasolabial fold, lower lid pushed up
    L = c.left
    d = linear_muscle(c, (5.4, -1.4, 6.5), MOUTH_CORNER, 1.05, angle=24, reach=2.4, mask=L, start=0.3)
    d += bulge(c, (3.5, -3.2, 8.7), (1.4, 1.2, 1.6), 0.32, mask=L)
    d += _fold_smile(c)
    d += lids(c, "L", lower=0.1, skin_lo=_CHEEK_PUSH, rims=0.0)
    return d


def _au13(c):  # sharp lip puller: levator anguli oris; corner straight up, cheeks puffed
    L = c.left
    d = linear_muscle(c, (1.9, -3.4, 9.3), MOUTH_CORNER, 0.6, angle=28, reach=1.8, mask=L, start=0.2)
    d += bulge(c, (3.4, -4.0, 8.6), (1.5, 1.3, 1.6), 0.25, mask=L)
    d += _fold_smile(c, 0.6)
    return d


def _au14(c):  # dimpler: buccinator pulls the corner back toward the molars, dimple beside it
    L = c.left
    d = linear_muscle(c, (3.7, -5.8, 6.4), MOUTH_CORNER, 0.45, angle=35, reach=1.6, mask=L, start=0.2,
                      keep_normal=0.6)
    d += bulge(c, (3.05, -5.85, 8.8), (0.32, 0.35, 0.8), -0.18, mask=L)
    return d


def _au15(c):  # lip corner depressor: depressor anguli oris
    L = c.left
    return linear_muscle(c, (3.5, -9.9, 7.3), MOUTH_CORNER, 0.85, angle=26, reach=2.0, mask=L, start=0.2)


def _au16(c):  # lower lip depressor: lower lip down and out, lower teeth show
    L = c.left
    lo = c.lower
    d = linear_muscle(c, (1.5, -10.0, 8.6), (1.0, -6.6, 10.3), 0.45, angle=28, reach=1.6, mask=L * lo, start=0.25)
    red = _smoothstep(1 - np.abs(np.nan_to_num(c.mouth_t, nan=-9) - 0.5) / 0.8)
    d += move(c, (0.9, -6.4, 10.3), (1.3, 0.7, 1.2), (0.0, -0.15, 0.12), mask=L * lo * red)
    return d


def _au17(c):  # chin raiser: mentalis pushes the chin boss and the lower lip up; the chin puckers
    lo = c.lower
    d = move(c, (0.0, -8.6, 9.6), (2.0, 1.4, 2.0), (0.0, 0.35, 0.1), mask=lo)
    t = np.nan_to_num(c.mouth_t, nan=-9)
    d += move(c, (0.0, -6.4, 10.3), (2.0, 0.9, 1.5), (0.0, 0.22, 0.22), mask=lo * (t > -0.5) * (t <= 1.2))
    d += bulge(c, (0.0, -9.0, 9.8), (1.3, 0.9, 1.2), 0.12)
    # dimpled chin: a pattern of small dents
    x, y = c.V[:, 0], c.V[:, 1]
    reg = np.exp(-((x / 1.3) ** 2 + ((y + 9.0) / 0.75) ** 2)) * c.free
    d += (-0.05 * reg * (np.cos(2 * np.pi * x / 0.7) * np.cos(2 * np.pi * (y + 9.0) / 0.7)) ** 2)[:, None] * c.S
    d += grooves(c, y, [-7.55], 0.22, 0.1, _region_y(c, -8.3, -6.9, -1.8, 1.8, soft=0.5))  # labiomental fold
    return d


def _lip_zone(c, extra=1.0):
    t = np.nan_to_num(c.mouth_t, nan=-9.0)
    inm = _smoothstep((t + 1.0) / 0.6)
    return inm * c.free * extra


def _au18(c):  # lip pucker: lips pushed forward and together, mouth narrow and round
    z = _lip_zone(c)
    d = sphincter(c, (0.0, MOUTH_Y, MOUTH_Z), 2.6, 1.4, 0.36, forward=0.5, mask=z, peak=0.9, squeeze_y=-0.12)
    d += sphincter(c, (0.0, MOUTH_Y, MOUTH_Z), 3.8, 2.6, 0.08, forward=0.2, peak=0.7)
    return d


def _au20(c):  # lip stretcher: risorius pulls the corners sideways; lips flatten
    L = c.left
    d = linear_muscle(c, (6.0, -6.3, 4.8), MOUTH_CORNER, 0.7, angle=22, reach=2.4, mask=L, start=0.3, keep_normal=0.1)
    d += move(c, (0.0, MOUTH_Y, 10.2), (2.5, 0.9, 1.5), (0.0, 0.0, -0.1), mask=L * _lip_zone(c))
    return d


def _au22(c):  # lip funneler: lips forward and turned out, slightly open
    z = _lip_zone(c)
    t = np.nan_to_num(c.mouth_t, nan=-9.0)
    d = sphincter(c, (0.0, MOUTH_Y, MOUTH_Z), 2.6, 1.5, 0.15, forward=0.5, mask=z, peak=0.9)
    side = np.nan_to_num(c.mouth_side, nan=0.0)
    lip = z * _smoothstep((t + 0.2) / 0.5) * (t < 2.2) * np.exp(-(c.V[:, 0] / 2.0) ** 2)
    d[:, 1] += 0.28 * side * lip  # the lips part and curl outward
    d[:, 2] += 0.12 * lip
    return d


def _lip_squeeze(c, amount: float, back: float, reach: float = 0.8) -> np.ndarray:
    """Red lips drawn toward the contact line by up to ``amount`` cm and ``back`` cm into the mouth; the skin
    beyond the vermilion border follows and fades over ``reach`` (ring units), so nothing folds."""
    t = np.nan_to_num(c.mouth_t, nan=-9.0)
    w = _smoothstep((t + reach) / reach) * _smoothstep((1.15 - t) / 0.3) * c.free
    yrel = c.V[:, 1] - MOUTH_Y
    d = np.zeros_like(c.V)
    d[:, 1] = -amount * np.tanh(yrel / 0.55) * w
    d[:, 2] = -back * w
    return d


def _au23(c):  # lip tightener: red lips thinner and firmer
    d = _lip_squeeze(c, 0.28, 0.1)
    d += sphincter(c, (0.0, MOUTH_Y, MOUTH_Z), 2.6, 1.2, 0.05, mask=_lip_zone(c))
    return d


def _au24(c):  # lip pressor: lips pressed together, red lips compressed, skin around bulges
    t = np.nan_to_num(c.mouth_t, nan=-9.0)
    d = _lip_squeeze(c, 0.22, 0.05, reach=0.6)
    ring = _smoothstep((t + 1.0) / 0.5) * _smoothstep((0.1 - t) / 0.5) * c.free
    d += (0.08 * ring)[:, None] * c.S
    return d


def _au25(c):  # lips part: without the jaw
    t = np.nan_to_num(c.mouth_t, nan=-9.0)
    side = np.nan_to_num(c.mouth_side, nan=0.0)
    w = _smoothstep((t + 0.9) / 0.9) * (t < 2.4) * (1 - np.abs(c.V[:, 0] / (MOUTH_W + 0.3)) ** 2).clip(0, 1) ** 0.5
    d = np.zeros_like(c.V)
    d[:, 1] = np.where(side > 0, 0.22, -0.36) * w * np.abs(side)
    return d


def _au26(c):  # jaw drop
    return jaw(c, open_deg=13.0, forward=0.35, down=0.2)


def _au27(c):  # mouth stretch: wide open, lips stretched thin
    d = jaw(c, open_deg=24.0, forward=0.55, down=0.35)
    d += sphincter(c, (0.0, MOUTH_Y, MOUTH_Z), 2.6, 1.3, 0.08, mask=_lip_zone(c))
    return d


def _au28(c):  # lip suck: both red lips rolled in over the teeth (the lower one further, as for f/v)
    d = _lip_squeeze(c, 0.5, 0.0, reach=0.9)
    t = np.nan_to_num(c.mouth_t, nan=-9.0)
    w = _smoothstep((t + 0.9) / 0.9) * _smoothstep((1.4 - t) / 0.4) * c.free
    edge = _smoothstep((t - 0.3) / 0.7)  # the free edge rolls over the biting edge; the rest stays in front
    across = _smoothstep(1 - np.abs(c.V[:, 0]) / (MOUTH_W + 0.5))
    d[:, 1] += 0.12 * c.lower * w
    d[:, 2] -= (0.25 + 0.3 * edge * c.lower) * w * across
    return d


def _au29(c):  # jaw thrust: forward, opening a little so the incisors clear
    return jaw(c, open_deg=3.5, forward=0.45)


def _au30(c):  # jaw sideways toward the face's left
    return jaw(c, open_deg=2.0, sideways=0.45)


def _au34(c):  # cheek puff
    L = c.left
    d = bulge(c, (3.6, -5.6, 7.9), (1.8, 1.7, 2.2), 0.75, mask=L)
    d += move(c, (0.9, MOUTH_Y, 10.2), (1.4, 1.1, 1.5), (0.0, 0.0, 0.12), mask=L)
    return d


def _au43(c):  # eyes closed: the upper lid slides down to meet the lower lid
    return lids(c, "L", upper=0.7, lower=0.3, swell=0.06)


_BUILDERS = {
    "AU1": _au1, "AU2": _au2, "AU4": _au4, "AU5": _au5, "AU6": _au6, "AU7": _au7, "AU9": _au9, "AU10": _au10,
    "AU12": _au12, "AU13": _au13, "AU14": _au14, "AU15": _au15, "AU16": _au16, "AU17": _au17, "AU18": _au18,
    "AU20": _au20, "AU22": _au22, "AU23": _au23, "AU24": _au24, "AU25": _au25, "AU26": _au26, "AU27": _au27,
    "AU28": _au28, "AU29": _au29, "AU30": _au30, "AU34": _au34, "AU43": _au43,
}


def mirror_target(d: np.ndarray, mirror: np.ndarray) -> np.ndarray:
    """The mirror image (x -> -x) of a displacement field d (V, 3) under the vertex mirror map."""
    out = np.empty_like(d)
    out[mirror] = d * MX
    return out


def brows_as_one(ctx: FaceContext, d: np.ndarray, iterations: int = 8) -> np.ndarray:
    """d (V, 3) with the brows and a band of skin around them moving as one: the displacement is averaged over
    mesh neighbours there, so a brow sliding a centimetre over the brow ridge carries the skin along its
    outline with it and the stretch spreads over the forehead and lid instead of creasing at the outline."""
    band = ctx.brow_band
    if not band.any():
        return d
    out = d.copy()
    for k in range(3):
        out[:, k] = _mesh_smooth(d[:, k], ctx.geo.F, band, iterations)
    return out


def lip_contact(ctx: FaceContext, d: np.ndarray) -> np.ndarray:
    """(V, 3) correction that keeps the lips from passing through each other under displacement d: where the
    lower lip's contact line would rise above the upper one's (a chin raiser pushing up, a lip roll), the
    lips meet halfway, the upper pushed up and the lower down, fading over the red lips and the skin beside."""
    geo = ctx.geo
    ring = np.asarray(geo.mouth["contact"])
    side = ctx.mouth_side[ring]
    up, lo = ring[side > 0], ring[side < 0]
    corr = np.zeros_like(d)
    if not len(up) or not len(lo):
        return corr
    P = ctx.V + d
    xs = ctx.V[lo, 0]
    o = np.argsort(xs)
    gap0 = ctx.V[up, 1] - np.interp(ctx.V[up, 0], xs[o], ctx.V[lo, 1][o])  # the neutral's gap, >= 0
    over = np.interp(ctx.V[up, 0], xs[o], P[lo, 1][o]) - P[up, 1] + gap0
    if not (over > 1e-6).any():
        return corr
    xu = ctx.V[up, 0]
    ou = np.argsort(xu)
    t = np.nan_to_num(ctx.mouth_t, nan=-9.0)
    zone = _smoothstep((t + 0.8) / 0.8) * _smoothstep((2.2 - t) / 0.6) * ctx.free
    half = 0.5 * np.interp(ctx.V[:, 0], xu[ou], np.maximum(over, 0.0)[ou]) * zone
    sgn = np.where(ctx.mouth_side > 0, 1.0, np.where(ctx.mouth_side < 0, -1.0, 0.0))
    corr[:, 1] = half * np.nan_to_num(sgn)
    return corr


def action_units(geo: HeadGeometry) -> dict[str, np.ndarray]:
    """Every AU target of :mod:`fapstream.face.aus` for the head: name -> (V, 3) float32 displacement."""
    missing = set(ACTION_UNITS) - set(_BUILDERS)
    if missing:
        raise RuntimeError(f"muscle model lacks {sorted(missing)}")
    ctx = context(geo)
    rigid = np.concatenate([geo.groups[g] for g in ("eyeball_L", "eyeball_R", "teeth_upper", "ear_L", "ear_R")])
    out = {}
    for au_id, au in ACTION_UNITS.items():
        d = _BUILDERS[au_id](ctx)
        d += lip_contact(ctx, d)
        d = brows_as_one(ctx, d)
        d[rigid] = 0.0
        if au.sided:
            out[f"{au_id}_L"] = d.astype(np.float32)
            out[f"{au_id}_R"] = mirror_target(d, geo.mirror).astype(np.float32)
        else:
            d = 0.5 * (d + mirror_target(d, geo.mirror))  # midline units are exactly symmetric
            out[au_id] = d.astype(np.float32)
    return out
