"""The built-in head's neutral mesh: skin, lids, lips, mouth bag, eyeballs, teeth, tongue and ears.

How the skin is made: directions on a unit sphere around ``ORIGIN`` (a point inside the head) are
triangulated by their convex hull (a spherical Delaunay triangulation), and each direction is cast
as a ray onto the skin SDF of :mod:`head_sdf`. Around each eye and around the mouth the regular
points are replaced by rings of points (the same count on every ring, so consecutive rings are
joined by clean quad strips): outer rings lie on the SDF, inner rings are built explicitly — the
eyelid margin and the conjunctiva lining that folds back behind the eyeball; the red lips, the
inner lips and the mouth bag that folds back into the head. The whole skin is therefore one closed
surface: the eye and mouth openings are folds, not holes, so nothing shows through.

The mesh is exactly mirror-symmetric (x -> -x), with a vertex mirror map.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import ConvexHull, cKDTree

from ..util.geometry import points_in_polygon
from .sdf import EYE_CENTRE, EYE_RADIUS, LID_SHELL, raycast, skin_sdf

ORIGIN = np.array([0.0, 0.5, 0.5])  # ray origin for the skin; the head is star-shaped around it

# Eyes (left eye; the right one is the mirror image)
RIM_RADIUS = 1.29  # lid rim distance from the eyeball centre (the rim slides on this sphere)
IRIS_RADIUS = 0.58
PUPIL_RADIUS = 0.2
N_EYE = 56  # points per eye ring

# Mouth
MOUTH_Y = -5.75  # height of the lip contact line at the midline
MOUTH_Z = 10.2  # depth of the front edge of the lip contact at the midline
MOUTH_W = 2.45  # half-width of the mouth (outer lip corners)
N_MOUTH = 96  # points per mouth ring

# Teeth (front surfaces at the midline)
UPPER_TEETH_Z = MOUTH_Z - 0.7
LOWER_TEETH_Z = UPPER_TEETH_Z - 0.28

JAW_HINGE = np.array([0.0, -1.3, 0.3])  # the mandible turns about the x axis through this point
PIVOT = np.array([0.0, -2.6, -1.4])  # top of the spine (FP 7.1): the head turns about it
HAIR_THICKNESS = 0.55  # hair volume over the scalp, fading to nothing at the hairline

PART_LIST = ("skin", "lips", "brows", "sclera", "iris", "pupil", "teeth", "gums", "tongue", "mouth", "lashes",
             "hair")


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _smoothstep(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def chart(points: np.ndarray) -> np.ndarray:
    """(N, 2) gnomonic chart coordinates of 3D points (N, 3) seen from ORIGIN (valid for the face front)."""
    d = points - ORIGIN
    return d[:, :2] / d[:, 2:3]


def unchart(q: np.ndarray) -> np.ndarray:
    """(N, 3) unit ray directions from ORIGIN for chart coordinates q (N, 2)."""
    return _unit(np.concatenate([q, np.ones((len(q), 1))], 1))


def cast_from_origin(dirs: np.ndarray) -> np.ndarray:
    """(N, 3) skin points hit by rays from ORIGIN along unit dirs (N, 3)."""
    t = raycast(ORIGIN, dirs, t_max=20.0)  # the farthest skin (the neck's bottom rim) is ~18 cm out
    if np.isnan(t).any():
        raise RuntimeError("head generator: a skin ray missed the head")
    return ORIGIN + t[:, None] * dirs


def cast_front(xy: np.ndarray) -> np.ndarray:
    """(N, 3) skin points straight behind front-plane points xy (N, 2) (rays along -z)."""
    o = np.concatenate([xy, np.full((len(xy), 1), 13.5)], 1)  # just in front of the nose tip
    d = np.tile([0.0, 0.0, -1.0], (len(xy), 1))
    t = raycast(o, d, t_max=20.0, step=0.1, inward=False)
    if np.isnan(t).any():
        raise RuntimeError("head generator: a front ray missed the head")
    return o + t[:, None] * d


class MeshBuilder:
    """Accumulates vertices, triangles with parts, and named vertex groups."""

    def __init__(self):
        self.V: list[np.ndarray] = []
        self.F: list[np.ndarray] = []
        self.P: list[np.ndarray] = []
        self.n = 0
        self.groups: dict[str, list[np.ndarray]] = {}

    def add(self, pts: np.ndarray, group: str | None = None) -> np.ndarray:
        """Append vertices (N, 3); return their indices (N,)."""
        pts = np.asarray(pts, float).reshape(-1, 3)
        idx = np.arange(self.n, self.n + len(pts))
        self.V.append(pts)
        self.n += len(pts)
        if group:
            self.groups.setdefault(group, []).append(idx)
        return idx

    def tri(self, faces: np.ndarray, part: str) -> None:
        """Append triangles (T, 3) of one part."""
        faces = np.asarray(faces, np.int64).reshape(-1, 3)
        self.F.append(faces)
        self.P.append(np.full(len(faces), PART_LIST.index(part), np.int16))

    def strip(self, a: np.ndarray, b: np.ndarray, part: str | np.ndarray, closed: bool = True,
              other_diagonal: np.ndarray | None = None) -> np.ndarray:
        """Join two rings of equal length (outer a, inner b) with a quad strip; returns its triangles.
        ``other_diagonal`` (per quad, bool) splits those quads along a[j]-b[k] instead of b[j]-a[k]: a ring
        that runs round the midline gets mirror-image triangles on both sides when one side is flipped."""
        n = len(a)
        j = np.arange(n if closed else n - 1)
        k = (j + 1) % n
        f = np.concatenate([np.stack([a[j], b[j], a[k]], 1), np.stack([a[k], b[j], b[k]], 1)])
        if other_diagonal is not None:
            flip = np.asarray(other_diagonal, bool)[j]
            alt = np.concatenate([np.stack([a[j], b[j], b[k]], 1), np.stack([a[j], b[k], a[k]], 1)])
            f = np.where(np.concatenate([flip, flip])[:, None], alt, f)
        if isinstance(part, str):
            self.tri(f, part)
        else:  # one part per quad, given as (n,) part names
            names = np.concatenate([np.asarray(part)[j], np.asarray(part)[j]])
            for nm in np.unique(names):
                self.tri(f[names == nm], str(nm))
        return f

    def fan(self, ring: np.ndarray, centre: int, part: str) -> None:
        """Close a ring with a fan to one centre vertex."""
        n = len(ring)
        j = np.arange(n)
        self.tri(np.stack([ring[j], np.full(n, centre), ring[(j + 1) % n]], 1), part)

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict[str, np.ndarray]]:
        """(V, 3) vertices, (T, 3) int32 triangles, (T,) part indices and the vertex groups."""
        V = np.concatenate(self.V)
        F = np.concatenate(self.F).astype(np.int32)
        P = np.concatenate(self.P)
        G = {k: np.concatenate(v) for k, v in self.groups.items()}
        return V, F, P, G


# ----------------------------------------------------------------------------------------------
# Eye: rim, lid margin, conjunctiva lining (explicit) and the skin rings around them (on the SDF)
# ----------------------------------------------------------------------------------------------

def _eye_dir(a_deg: np.ndarray, e_deg: np.ndarray) -> np.ndarray:
    """(N, 3) unit directions from the left eyeball centre at azimuth a (toward +x) and elevation e, degrees."""
    a, e = np.radians(a_deg), np.radians(e_deg)
    return np.stack([np.sin(a) * np.cos(e), np.sin(e), np.cos(a) * np.cos(e)], -1)


def _eye_angles(d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Azimuth and elevation (degrees) of unit directions d (N, 3) from the eyeball centre."""
    return np.degrees(np.arctan2(d[:, 0], d[:, 2])), np.degrees(np.arcsin(np.clip(d[:, 1], -1, 1)))


def lining_radius(d: np.ndarray) -> np.ndarray:
    """Distance from the eyeball centre of the lid rim / lining in directions d (N, 3): the rim sphere
    plus the caruncle, a bump in the inner corner that lets the inner canthus sit medial of the eyeball."""
    a, e = _eye_angles(d)
    return RIM_RADIUS + 0.3 * np.exp(-((a + 84.0) / 11.0) ** 2 - (e / 9.0) ** 2)


@dataclass
class EyeShape:
    """Angles of the palpebral opening of the left eye (degrees), sampled on N_EYE ring positions."""

    psi: np.ndarray  # (N,) ring angle: 0 = outer corner, pi/2 = top, pi = inner corner, 3pi/2 = bottom
    a: np.ndarray  # (N,) azimuth of the rim points
    e: np.ndarray  # (N,) elevation of the rim points
    upper: np.ndarray  # (N,) bool: on the upper lid (corners excluded)
    lower: np.ndarray  # (N,) bool: on the lower lid


def eye_shape() -> EyeShape:
    """The almond-shaped opening: upper lid peak a little medial, lower lid low point a little lateral,
    outer corner slightly higher than the inner one; the rim touches the iris above and below the pupil."""
    psi = 2 * np.pi * np.arange(N_EYE) / N_EYE
    u = np.cos(psi)
    u[N_EYE // 4] = u[3 * N_EYE // 4] = 0.0
    a_lat, a_med = 77.0, -80.0
    a = 0.5 * (a_lat + a_med) + 0.5 * (a_lat - a_med) * u
    s = np.sin(psi)
    upper, lower = s > 1e-9, s < -1e-9
    ec = 2.0 + 2.2 * u  # canthal line
    fu = (1 - u * u) ** 0.5 * (1 - 0.22 * u)
    fl = (1 - u * u) ** 0.62 * (1 + 0.12 * u)
    # scale so the rim at the pupil's azimuth (a = 0) touches the iris
    u0 = -0.5 * (a_lat + a_med) / (0.5 * (a_lat - a_med))
    e_touch = np.degrees(np.arcsin(IRIS_RADIUS / RIM_RADIUS))
    ec0 = 2.0 + 2.2 * u0
    hu = (e_touch - ec0) / ((1 - u0 * u0) ** 0.5 * (1 - 0.22 * u0))
    hl = (e_touch + ec0) / ((1 - u0 * u0) ** 0.62 * (1 + 0.12 * u0))
    e = ec + np.where(upper, hu * fu, 0.0) - np.where(lower, hl * fl, 0.0)
    return EyeShape(psi, a, e, upper, lower)


def _rotate_away(d: np.ndarray, o: np.ndarray, ang_deg) -> np.ndarray:
    """Rotate unit directions d (N, 3) away from the unit direction o (3,) by ang degrees along great circles."""
    c = d @ o
    t = _unit(d - c[:, None] * o)  # tangent pointing away from o
    th = np.arccos(np.clip(c, -1, 1)) + np.radians(ang_deg)
    return np.cos(th)[:, None] * o + np.sin(th)[:, None] * t


def build_eye_left(mb: MeshBuilder) -> dict:
    """Add the left eye's ring system to the builder; return its rings and per-ring metadata."""
    E = EYE_CENTRE
    sh = eye_shape()
    rim_dir = _eye_dir(sh.a, sh.e)
    o = _unit(np.array([0.0, 0.03, 1.0]))  # middle of the opening
    rim = E + lining_radius(rim_dir)[:, None] * rim_dir

    # first skin ring: just outside the margin, on the lid shell (found by a ray from ORIGIN)
    s1_target = E + LID_SHELL * _rotate_away(rim_dir, o, 4.0)
    q1 = chart(s1_target)
    # outer oval in the front plane, then on the skin
    cx, cy = 3.05, 0.0
    u, s = np.cos(sh.psi), np.sin(sh.psi)
    ox = cx + np.where(u > 0, 2.3, 1.85) * u
    oy = cy + np.where(s > 0, 1.55, 2.0) * s
    qo = chart(cast_front(np.stack([ox, oy], 1)))
    n_skin = 8
    taus = (np.arange(n_skin) / (n_skin - 1)) ** 1.3
    skin_rings_pts = [cast_from_origin(unchart((1 - t) * q1 + t * qo)) for t in taus]
    s1 = skin_rings_pts[0]
    margin = rim + 0.45 * (s1 - rim) + 0.03 * _unit(rim - E)

    # conjunctiva lining: from the rim away from the opening, around the eyeball, to a pole behind it
    fr = np.array([0.04, 0.1, 0.2, 0.35, 0.55, 0.75, 0.9])
    lining_pts = []
    for f in fr:
        ang = np.arccos(np.clip(rim_dir @ o, -1, 1))
        d = _rotate_away(rim_dir, o, np.degrees(f * (np.pi - ang)))
        lining_pts.append(E + lining_radius(d)[:, None] * d)
    back = E - RIM_RADIUS * o

    rings = {}
    skin_ids = [mb.add(p) for p in skin_rings_pts[::-1]]  # outermost first
    rings["skin"] = skin_ids  # [outermost .. first skin ring]
    rings["margin"] = mb.add(margin)
    rings["rim"] = mb.add(rim)
    rings["lining"] = [mb.add(p) for p in lining_pts]
    rings["back"] = int(mb.add(back[None])[0])

    # triangles: skin strips, margin (upper one dark: the lash line), lining, back fan
    for a_, b_ in zip(skin_ids[:-1], skin_ids[1:], strict=True):
        mb.strip(a_, b_, "skin")
    upper_q = sh.upper | np.roll(sh.upper, -1)  # quads touching the upper lid
    mb.strip(skin_ids[-1], rings["margin"], np.where(upper_q, "lashes", "skin"))
    mb.strip(rings["margin"], rings["rim"], np.where(upper_q, "lashes", "skin"))
    seq = [rings["rim"]] + rings["lining"]
    for a_, b_ in zip(seq[:-1], seq[1:], strict=True):
        mb.strip(a_, b_, "gums")
    mb.fan(rings["lining"][-1], rings["back"], "gums")
    return {"shape": sh, "rings": rings, "open_dir": o, "rim_dir": rim_dir}


# ----------------------------------------------------------------------------------------------
# Mouth: skin rings (on the SDF), red lips, inner lips and the mouth bag (explicit)
# ----------------------------------------------------------------------------------------------

def mouth_u() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Ring angle psi (N,), lateral coordinate u = cos psi (+1 = left corner) and upper/lower side (N,) (+1/-1/0)."""
    psi = 2 * np.pi * np.arange(N_MOUTH) / N_MOUTH
    u = np.cos(psi)
    u[N_MOUTH // 4] = u[3 * N_MOUTH // 4] = 0.0
    side = np.sign(np.round(np.sin(psi), 12))
    return psi, u, side


def lip_heights(u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Heights of the upper and lower vermilion borders above/below the contact line at lateral u (cm)."""
    au = np.abs(u)
    bow = 0.66 + 0.17 * np.exp(-((au - 0.23) / 0.12) ** 2)
    hu = np.clip(1 - u * u, 0, 1) ** 0.45 * bow
    hl = np.clip(1 - u * u, 0, 1) ** 0.55 * 0.92
    return hu, hl


def mouth_contact_z(u: np.ndarray) -> np.ndarray:
    """Depth of the lip contact's front edge along the mouth (it follows the dental arch)."""
    return MOUTH_Z - 1.0 * u * u - 0.25 * u ** 4


def build_mouth(mb: MeshBuilder) -> dict:
    """Add the mouth ring system; return its rings and metadata."""
    psi, u, side = mouth_u()
    up, lo = side > 0, side < 0
    hu, hl = lip_heights(u)
    tap = np.sqrt(np.clip(1 - u * u, 0, 1))
    lift = 0.03 * u * u  # corners very slightly up
    y0 = MOUTH_Y + lift
    zc = mouth_contact_z(u)

    # vermilion border on the skin
    bx = MOUTH_W * u
    by = y0 + np.where(up, hu, 0.0) - np.where(lo, hl, 0.0)
    border = cast_front(np.stack([bx, by], 1))
    # skin rings between the border and an outer oval
    qb = chart(border)
    ox = 4.0 * u
    oy = MOUTH_Y - 0.3 + np.where(side > 0, 1.8, 2.3) * np.sin(psi)
    qo = chart(cast_front(np.stack([ox, oy], 1)))
    n_skin = 7
    taus = (np.arange(1, n_skin + 1) / n_skin) ** 1.2
    skin_pts = [cast_from_origin(unchart((1 - t) * qb + t * qo)) for t in taus[::-1]]  # outermost first

    # red lips: quadratic Bezier from the border to the contact, bulging forward
    wc = MOUTH_W - 0.06
    gap = 0.005 * tap
    contact = np.stack([wc * u, y0 + np.where(up, gap, 0.0) - np.where(lo, gap, 0.0), zc], 1)
    n_up = _unit(np.array([0.0, -0.35, 1.0]))
    n_lo = _unit(np.array([0.0, 0.25, 1.0]))
    bulge = np.where(up, 0.55, 0.75) * np.clip(1 - u * u, 0, 1) ** 0.6
    nrm = np.where(up[:, None], n_up, n_lo)
    ctrl = 0.5 * (border + contact) + bulge[:, None] * nrm
    red_t = np.array([0.15, 0.33, 0.52, 0.7, 0.86])
    red_pts = [(1 - t) ** 2 * border + (2 * t * (1 - t)) * ctrl + (t * t) * contact for t in red_t]

    # inner lips: from the contact back along the teeth to the vestibule fold
    # the first inner rings cross (upper below lower) so the closed lips leave no see-through slit
    inner_up = [(-0.02, -0.22), (0.12, -0.45), (0.45, -0.58), (1.15, -0.6)]
    inner_lo = [(0.02, -0.22), (-0.15, -0.45), (-0.55, -0.62), (-1.1, -0.68)]
    inner_pts = []
    for i, ((dyu, dzu), (dyl, dzl)) in enumerate(zip(inner_up, inner_lo, strict=True)):
        dy = np.where(up, dyu, np.where(lo, dyl, 0.0)) * tap
        dz = np.where(up, dzu, np.where(lo, dzl, 0.5 * (dzu + dzl))) * (0.3 + 0.7 * tap)
        x = wc * u * (1 - 0.02 * (i + 1))
        inner_pts.append(np.stack([x, y0 + dy, zc + dz], 1))

    # the bag: over the teeth, along the palate and the floor, to the throat
    bag_up = [(1.45, -1.1), (1.65, -2.2), (1.6, -3.6), (1.2, -5.0), (0.6, -5.9)]
    bag_lo = [(-1.5, -1.1), (-1.9, -2.2), (-1.9, -3.6), (-1.5, -5.0), (-0.7, -5.9)]
    bag_w = [2.6, 2.9, 2.9, 2.6, 1.8]
    bag_pts = []
    for (dyu, dzu), (dyl, dzl), w in zip(bag_up, bag_lo, bag_w, strict=True):
        x = w * u
        dy = np.where(up, dyu, np.where(lo, dyl, 0.0)) * tap
        dz = np.where(up, dzu, np.where(lo, dzl, 0.5 * (dzu + dzl)))
        bag_pts.append(np.stack([x, MOUTH_Y + dy, MOUTH_Z + dz - 0.2 * x * x], 1))
    throat = np.array([[0.0, MOUTH_Y, MOUTH_Z - 6.3]])

    rings = {}
    rings["skin"] = [mb.add(p) for p in skin_pts]
    rings["border"] = mb.add(border)
    rings["red"] = [mb.add(p) for p in red_pts]
    rings["contact"] = mb.add(contact)
    rings["inner"] = [mb.add(p) for p in inner_pts]
    rings["bag"] = [mb.add(p) for p in bag_pts]
    rings["throat"] = int(mb.add(throat)[0])

    # the rings run round the midline: quads on the face's right take the other diagonal, so the triangles are
    # the mirror image of the left's (a mirrored shape target then deforms both sides alike)
    right = u[np.arange(N_MOUTH)] + u[(np.arange(N_MOUTH) + 1) % N_MOUTH] < 0
    seq = rings["skin"] + [rings["border"]]
    for a_, b_ in zip(seq[:-1], seq[1:], strict=True):
        mb.strip(a_, b_, "skin", other_diagonal=right)
    seq = [rings["border"]] + rings["red"] + [rings["contact"]] + rings["inner"]
    for a_, b_ in zip(seq[:-1], seq[1:], strict=True):
        mb.strip(a_, b_, "lips", other_diagonal=right)
    seq = [rings["inner"][-1]] + rings["bag"]
    for a_, b_ in zip(seq[:-1], seq[1:], strict=True):
        mb.strip(a_, b_, "mouth", other_diagonal=right)
    mb.fan(rings["bag"][-1], rings["throat"], "mouth")
    return {"rings": rings, "u": u, "side": side, "psi": psi}


# ----------------------------------------------------------------------------------------------
# Regular skin points: a Fibonacci sphere zoomed toward the face (a conformal map, so triangles stay
# well shaped while the density rises toward the face and falls over the back of the head)
# ----------------------------------------------------------------------------------------------

N_FIB = 8000  # Fibonacci points on the whole sphere before zooming
ZOOM = 2.1  # density at the zoom centre is ZOOM**2 times the uniform one
ZOOM_AT = np.array([0.0, -2.0, 10.5])  # the face point the sampling concentrates on


def _zoom_frame() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    ez = _unit(ZOOM_AT - ORIGIN)
    ex = np.array([1.0, 0.0, 0.0])
    ey = np.cross(ez, ex)
    return ex, ey, ez


def _zoom(P: np.ndarray) -> np.ndarray:
    """Stereographic zoom toward the frame's +Z pole; P (N, 3) unit vectors in the frame -> world directions."""
    X, Y, Z = P[:, 0], P[:, 1], P[:, 2]
    den = 1.0 + Z
    wr, wi = X / den / ZOOM, Y / den / ZOOM
    r2 = wr * wr + wi * wi
    X2, Y2, Z2 = 2 * wr / (1 + r2), 2 * wi / (1 + r2), (1 - r2) / (1 + r2)
    ex, ey, ez = _zoom_frame()
    return X2[:, None] * ex + Y2[:, None] * ey + Z2[:, None] * ez


def regular_directions() -> np.ndarray:
    """(N, 3) unit directions of the regular skin points with x >= 0 (x == 0 exactly on the midline)."""
    i = np.arange(N_FIB) + 0.5
    zf = 1.0 - 2.0 * i / N_FIB
    r = np.sqrt(1.0 - zf * zf)
    ph = np.pi * (3.0 - np.sqrt(5.0)) * i
    P = np.stack([r * np.cos(ph), r * np.sin(ph), zf], 1)
    spacing = np.sqrt(8 * np.pi / (np.sqrt(3) * N_FIB))
    P = P[(P[:, 0] > 0.45 * spacing) & (P[:, 2] > -1 + 1e-6)]
    nb = int(round(2 * np.pi / spacing))
    b = 2 * np.pi * (np.arange(nb) + 0.5) / nb
    mid = np.stack([np.zeros(nb), np.sin(b), np.cos(b)], 1)
    out = _magnify(_zoom(np.concatenate([P, mid])))
    out[len(P):, 0] = 0.0
    return _unit(out)


MAGNIFY_AT = np.array([0.0, -2.7, 10.8])  # the nose: its creases and nostrils need finer sampling
MAGNIFY_R = 0.3  # chart radius of the magnified region
MAGNIFY_S = 0.55  # spacing factor at its centre


def _magnify(D: np.ndarray) -> np.ndarray:
    """A smooth radial squeeze of directions D (N, 3) toward MAGNIFY_AT in the chart: denser points there."""
    q0 = chart(MAGNIFY_AT[None])[0]
    out = D.copy()
    fr = D[:, 2] > 0.3
    q = D[fr, :2] / D[fr, 2:3] - q0
    r = np.linalg.norm(q, axis=1)
    h = _smoothstep(r / MAGNIFY_R)
    g = MAGNIFY_S + (1 - MAGNIFY_S) * h
    out[fr] = unchart(q0 + q * g[:, None])
    return out


def _dist_to_polygon(q: np.ndarray, poly: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distance (N,) from points q (N, 2) to the closed polygon's edges, and the length of the nearest edge."""
    a = poly[None]
    b = np.roll(poly, -1, 0)[None]
    ab = b - a
    t = np.clip(np.einsum("nmi,nmi->nm", q[:, None] - a, ab) / np.einsum("nmi,nmi->nm", ab, ab), 0, 1)
    d = np.linalg.norm(q[:, None] - (a + t[..., None] * ab), axis=2)
    k = np.argmin(d, axis=1)
    return d[np.arange(len(q)), k], np.linalg.norm(ab[0, k], axis=1)


MX = np.array([-1.0, 1.0, 1.0])


def _mirror_ring_index(n: int) -> np.ndarray:
    """For a ring whose position 0 is on the +x side and n/2 on the -x side: the mirrored positions."""
    return (n // 2 - np.arange(n)) % n


def _hull_skin(D: np.ndarray, features: list[tuple[np.ndarray, np.ndarray]]) -> np.ndarray:
    """Spherical Delaunay triangles (T, 3) over directions D (N, 3), x >= 0, outward-oriented.

    ``features``: (ids into D of a feature's outer ring in ring order, that ring's full chart polygon
    (M, 2)); hull triangles filling a feature's ring are removed, and the ring's edges must survive.
    """
    hull = ConvexHull(D)
    T = hull.simplices.copy()
    a, b, c = D[T[:, 0]], D[T[:, 1]], D[T[:, 2]]
    flip = np.einsum("ij,ij->i", np.cross(b - a, c - a), a + b + c) < 0
    T[flip] = T[flip][:, ::-1]
    keep = ~np.all(D[T][:, :, 0] == 0.0, axis=1)  # the flat cut at x = 0
    for ids, poly in features:
        on = np.zeros(len(D), bool)
        on[ids] = True
        cand = np.all(on[T], axis=1)
        cen = D[T[cand]].mean(axis=1)
        inside = points_in_polygon(cen[:, :2] / cen[:, 2:3], poly)
        idx = np.nonzero(cand)[0][inside]
        keep[idx] = False
    T = T[keep]
    edges = set(map(tuple, np.concatenate([T[:, [0, 1]], T[:, [1, 2]], T[:, [2, 0]]])))
    for ids, _ in features:
        for p, q in zip(ids[:-1], ids[1:], strict=True):
            if (p, q) not in edges and (q, p) not in edges:
                raise RuntimeError("head generator: a feature ring edge is missing from the skin triangulation")
    return T


@dataclass
class HeadGeometry:
    """The neutral head mesh and what the muscle model needs to know about it."""

    V: np.ndarray  # (V, 3) float64 neutral positions, cm
    F: np.ndarray  # (T, 3) int32 triangles
    part: np.ndarray  # (T,) int16 index into PART_LIST
    mirror: np.ndarray  # (V,) int: index of each vertex's mirror image
    groups: dict[str, np.ndarray] = field(default_factory=dict)  # named vertex index sets
    eye: dict = field(default_factory=dict)  # "L"/"R" -> rings (global ids) and centre
    mouth: dict = field(default_factory=dict)  # rings (global ids), u, side
    eye_shape: EyeShape | None = None
    extra: dict = field(default_factory=dict)



# ----------------------------------------------------------------------------------------------
# Outlines of skin regions (brows, hair): rows of points whose edges become triangle edges
# ----------------------------------------------------------------------------------------------

BROW_X = np.array([1.15, 2.0, 3.0, 3.7, 4.4, 4.95])  # left brow, inner end to tail
BROW_LOW = np.array([1.38, 1.62, 1.86, 1.9, 1.78, 1.55])  # lower edge height
BROW_TH = np.array([0.52, 0.5, 0.45, 0.38, 0.25, 0.06])  # thickness


def brow_outline() -> dict:
    """The left eyebrow's outline on the skin: directions (N, 3) from ORIGIN and its chart polygon (N, 2)."""
    xs = np.linspace(BROW_X[0], BROW_X[-1], 26)
    lo = np.interp(xs, BROW_X, BROW_LOW)
    up = lo + np.interp(xs, BROW_X, BROW_TH)
    # rounded inner end: a half circle joining the upper and lower edges
    r = 0.5 * (up[0] - lo[0])
    ang = np.linspace(np.pi / 2, 3 * np.pi / 2, 7)[1:-1]
    cap = np.stack([xs[0] + 0.6 * r * np.cos(ang), lo[0] + r + r * np.sin(ang)], 1)
    xy = np.concatenate([np.stack([xs, lo], 1), np.stack([xs[::-1][1:], up[::-1][1:]], 1), cap])  # cap: top to bottom
    pts = cast_front(xy)
    d = _unit(pts - ORIGIN)
    return {"dirs": d, "poly": d[:, :2] / d[:, 2:3], "xy": xy}


HAIR_KNOTS = np.array([[0.0, 8.3], [0.4, 7.95], [0.75, 6.6], [1.02, 4.9], [1.2, 2.2], [1.3, 1.2], [1.42, 2.6],
                       [1.6, 3.1], [1.85, 2.0], [2.2, -2.4], [2.6, -4.6], [np.pi, -5.1]])
HAIR_AXIS_Z = -0.5


def hairline_height(theta: np.ndarray) -> np.ndarray:
    """Height of the hairline at azimuth theta (radians from the front, about a vertical axis)."""
    t = np.abs(np.angle(np.exp(1j * theta)))
    fine = np.linspace(0, np.pi, 721)
    y = np.interp(fine, HAIR_KNOTS[:, 0], HAIR_KNOTS[:, 1])
    k = np.exp(-0.5 * (np.arange(-40, 41) / 14.0) ** 2)
    ypad = np.concatenate([y[40:0:-1], y, y[-2:-42:-1]])
    ys = np.convolve(ypad, k / k.sum(), mode="valid")
    return np.interp(t, fine, ys)


NECK_ROWS = (-11.6, -12.7, -13.8, -14.9, -15.9)  # rays from ORIGIN graze the neck: rows add height resolution


def hairline_row(D: np.ndarray, tree: cKDTree, height=None, axis_z: float = HAIR_AXIS_Z,
                 max_step: float = 0.85) -> dict:
    """Points along the hairline, or around the head at a fixed ``height`` (x >= 0 half and its mirror),
    spaced like the regular points nearby (at most ``max_step`` of their spacing)."""
    th = np.linspace(0, np.pi, 601)
    y = hairline_height(th) if height is None else np.full_like(th, height)
    o = np.stack([np.zeros_like(th), y, np.full_like(th, axis_z)], 1)
    dirs = np.stack([np.sin(th), np.zeros_like(th), np.cos(th)], 1)
    t = raycast(o, dirs, t_max=14.0, step=0.2)
    P = o + t[:, None] * dirs
    P[0, 0] = P[-1, 0] = 0.0
    dP = _unit(P - ORIGIN)
    loc = tree.query(dP, k=7)[0][:, 1:].mean(1)  # local spacing of the regular directions
    seg = np.linalg.norm(np.diff(dP, axis=0), axis=1)
    s = np.concatenate([[0], np.cumsum(seg / (0.5 * (loc[1:] + loc[:-1])))])
    n = max(int(round(s[-1] / max_step)), 8)
    si = np.linspace(0, s[-1], n + 1)
    idx = np.clip(np.searchsorted(s, si), 0, len(s) - 1)
    Ph = P[idx]
    Ph[0, 0] = Ph[-1, 0] = 0.0
    half = _unit(Ph - ORIGIN)
    half[0, 0] = half[-1, 0] = 0.0
    full = np.concatenate([half, half[-2:0:-1] * MX])
    return {"dirs": full, "points": Ph}


def _skin_parts(cen: np.ndarray, brow_poly: np.ndarray) -> np.ndarray:
    """Part names (T,) of regular skin triangles from their 3D centroids (T, 3)."""
    out = np.full(len(cen), "skin", dtype=object)
    d = _unit(cen - ORIGIN)
    front = d[:, 2] > 0.3
    inb = np.zeros(len(cen), bool)
    inb[front] = points_in_polygon(d[front, :2] / d[front, 2:3], brow_poly)
    out[inb] = "brows"
    th = np.arctan2(cen[:, 0], cen[:, 2] - HAIR_AXIS_Z)
    out[(cen[:, 1] > hairline_height(th)) & ~inb] = "hair"
    return out.astype(str)


def _offset_rings(r: dict, off: int) -> dict:
    out = {}
    for k, v in r.items():
        if isinstance(v, list):
            out[k] = [x + off for x in v]
        else:
            out[k] = v + off
    return out


def build_skin() -> tuple[MeshBuilder, dict]:
    """Skin, lids, lips and mouth bag as one builder (vertices exactly mirror-symmetric)."""
    eb = MeshBuilder()
    eye = build_eye_left(eb)
    eV = eb.arrays()[0]
    mb_ = MeshBuilder()
    mouth = build_mouth(mb_)
    mV = mb_.arrays()[0]

    # the ring strips' winding: make their outermost strip face away from ORIGIN like the hull
    for b_, V_ in ((eb, eV), (mb_, mV)):
        f = b_.F[0]
        nrm = np.cross(V_[f[:, 1]] - V_[f[:, 0]], V_[f[:, 2]] - V_[f[:, 0]])
        if np.mean(np.einsum("ij,ij->i", nrm, V_[f].mean(1) - ORIGIN)) < 0:
            b_.F = [x[:, ::-1] for x in b_.F]

    eye_outer = eye["rings"]["skin"][0]
    m_outer = mouth["rings"]["skin"][0]
    half = np.nonzero(mouth["u"] >= 0)[0]  # positions 0..N/4 and 3N/4..N-1
    half = np.concatenate([half[half >= 3 * N_MOUTH // 4], half[half <= N_MOUTH // 4]])  # ring order across j=0
    poly_eye = chart(eV[eye_outer])
    poly_m = chart(mV[m_outer])

    D = regular_directions()
    spacing_tree = cKDTree(D)
    brow = brow_outline()
    hair = hairline_row(D, spacing_tree)
    neck = [hairline_row(D, spacing_tree, height=y, axis_z=-1.2 - 0.12 * (y + 10.0), max_step=1.0)["dirs"]
            for y in NECK_ROWS]
    front = D[:, 2] > 0.2
    q = np.zeros((len(D), 2))
    q[front] = D[front, :2] / D[front, 2:3]
    drop = np.zeros(len(D), bool)
    for poly in (poly_eye, poly_m):
        dist, seg = _dist_to_polygon(q[front], poly)
        drop[np.nonzero(front)[0][(dist < 0.6 * seg) | points_in_polygon(q[front], poly)]] = True
    # keep regular points off the outline rows so the rows' edges become triangle edges
    for row in [brow["dirs"], hair["dirs"]] + neck:
        rt = cKDTree(row)
        dd, ii = rt.query(D)
        step = np.linalg.norm(row - np.roll(row, -1, 0), axis=1)
        drop |= dd < 0.5 * step[ii]
    D = np.concatenate([D[~drop], brow["dirs"], hair["dirs"][hair["dirs"][:, 0] >= 0]]
                       + [r[r[:, 0] >= 0] for r in neck])
    nR = len(D)
    De = _unit(eV[eye_outer] - ORIGIN)
    Dm = _unit(mV[m_outer[half]] - ORIGIN)
    Dm[:, 0] = np.where(mouth["u"][half] == 0, 0.0, Dm[:, 0])
    Dall = np.concatenate([D, De, Dm])
    ids_e = np.arange(nR, nR + len(De))
    ids_m = np.arange(nR + len(De), nR + len(De) + len(Dm))
    T = _hull_skin(Dall, [(np.r_[ids_e, ids_e[:1]], poly_eye), (ids_m, poly_m)])

    # vertex blocks: regular (x >= 0), regular mirrored (x > 0 only), eye L, eye R, mouth
    Preg = cast_from_origin(D)
    Preg[D[:, 0] == 0.0, 0] = 0.0
    pos = np.nonzero(D[:, 0] > 0)[0]
    mb = MeshBuilder()
    reg_ids = mb.add(Preg, "regular")
    regm_ids = mb.add(Preg[pos] * MX, "regular")
    eL = mb.add(eV)
    eR = mb.add(eV * MX)
    mo = mb.add(mV)
    mirror_reg = reg_ids.copy()
    mirror_reg[pos] = regm_ids
    # hull point id -> vertex id, and its mirror
    g = np.concatenate([reg_ids, eL[eye_outer], mo[m_outer[half]]])
    gm = np.concatenate([mirror_reg, eR[eye_outer], mo[m_outer[_mirror_ring_index(N_MOUTH)[half]]]])
    P3 = np.concatenate([Preg, eV[eye_outer], mV[m_outer[half]]])
    tpart = _skin_parts(P3[T].mean(1), brow["poly"])
    for nm in np.unique(tpart):
        sel = tpart == nm
        mb.tri(g[T[sel]], nm)
        mb.tri(gm[T[sel]][:, ::-1], nm)
    for blk, flip in ((eL, False), (eR, True)):
        for faces, part in zip(eb.F, eb.P, strict=True):
            f = blk[faces]
            mb.tri(f[:, ::-1] if flip else f, PART_LIST[part[0]])
    for faces, part in zip(mb_.F, mb_.P, strict=True):
        mb.tri(mo[faces], PART_LIST[part[0]])
    info = {"eye_L": _offset_rings(eye["rings"], int(eL[0])), "eye_R": _offset_rings(eye["rings"], int(eR[0])),
            "mouth": _offset_rings(mouth["rings"], int(mo[0])), "mouth_u": mouth["u"], "mouth_side": mouth["side"],
            "eye_shape": eye["shape"], "eye_open_dir": eye["open_dir"],
            "brow": brow, "hairline": hair["points"]}
    return mb, info


# ----------------------------------------------------------------------------------------------
# Rigid and inner parts: eyeballs, teeth, tongue
# ----------------------------------------------------------------------------------------------

def _lat_long(mb: MeshBuilder, ring_pts: list[np.ndarray], front: np.ndarray, back: np.ndarray | None,
              parts: list[str], group: str | None = None) -> dict:
    """A closed tube/sphere from a front pole, rings (each (n, 3), same n) and an optional back pole.

    ``parts[i]`` names the part of the band between ring i-1 (or the front pole) and ring i; the last
    entry is for the back cap. Returns the vertex ids.
    """
    f = int(mb.add(front[None], group)[0])
    rings = [mb.add(r, group) for r in ring_pts]
    mb.fan(rings[0][::-1], f, parts[0])
    for i, (a, b) in enumerate(zip(rings[:-1], rings[1:], strict=True)):
        mb.strip(a, b, parts[i + 1])
    out = {"front": f, "rings": rings}
    if back is not None:
        bk = int(mb.add(back[None], group)[0])
        mb.fan(rings[-1], bk, parts[len(rings)])
        out["back"] = bk
    return out


def build_eyeball(mb: MeshBuilder, centre: np.ndarray, group: str) -> dict:
    """A rigid eyeball: a sphere with its pole at the pupil centre (looking along +z)."""
    n = 36
    lon = 2 * np.pi * np.arange(n) / n
    a_p = np.degrees(np.arcsin(PUPIL_RADIUS / EYE_RADIUS))
    a_i = np.degrees(np.arcsin(IRIS_RADIUS / EYE_RADIUS))
    lats = [a_p * 0.5, a_p, a_p + 0.3 * (a_i - a_p), a_p + 0.6 * (a_i - a_p), a_i * 0.93, a_i]
    lats += list(np.linspace(a_i + 5, 170, 11))
    parts = ["pupil", "pupil"] + ["iris"] * 4 + ["sclera"] * 12
    rings = []
    for la in lats:
        r = np.radians(la)
        # the iris is a little flatter than the sclera, as behind a cornea
        rad = EYE_RADIUS * (1.0 - (0.012 if la <= a_i else 0.0))
        rings.append(centre + rad * np.stack([np.sin(r) * np.cos(lon), np.sin(r) * np.sin(lon),
                                              np.full(n, np.cos(r))], 1))
    front = centre + np.array([0, 0, EYE_RADIUS * 0.988])
    back = centre - np.array([0, 0, EYE_RADIUS])
    return _lat_long(mb, rings, front, back, parts, group)


def _arch(theta: np.ndarray, z0: float, A: float, B: float) -> tuple[np.ndarray, np.ndarray]:
    """Points (N, 3) on a dental arch (y = 0) and outward normals (N, 3), theta in radians."""
    p = np.stack([A * np.sin(theta), np.zeros_like(theta), z0 - B * (1 - np.cos(theta))], 1)
    t = _unit(np.stack([A * np.cos(theta), np.zeros_like(theta), -B * np.sin(theta)], 1))
    nrm = np.stack([-t[:, 2], np.zeros_like(theta), t[:, 0]], 1)
    return p, nrm


def _signed_pow(v: np.ndarray, e: float) -> np.ndarray:
    return np.sign(v) * np.abs(v) ** e


def build_teeth(mb: MeshBuilder, upper: bool) -> dict:
    """A row of teeth as one tube along the dental arch, notched between teeth, with a gum band."""
    ns, nc = 61, 16
    tmax = np.radians(80.0)
    th = np.linspace(-tmax, tmax, ns)
    z0 = UPPER_TEETH_Z if upper else LOWER_TEETH_Z
    A, B = (2.5, 3.2) if upper else (2.3, 3.0)
    base, nrm = _arch(th, z0, A, B)
    # arc length from the midline, and tooth boundaries (central, lateral incisor, canine, 2 premolars, molar)
    seg = np.linalg.norm(np.diff(base, axis=0), axis=1)
    L = np.concatenate([[0], np.cumsum(seg)])
    L = L - L[ns // 2]
    widths = np.array([0.85, 0.66, 0.78, 0.7, 0.7, 1.0]) if upper else np.array([0.55, 0.6, 0.7, 0.7, 0.72, 1.1])
    widths *= np.abs(L).max() / widths.sum()
    bounds = np.concatenate([[0], np.cumsum(widths)])
    al = np.abs(L)
    k = np.clip(np.searchsorted(bounds, al) - 1, 0, len(widths) - 1)
    frac = (al - bounds[k]) / widths[k]
    gap = np.exp(-(np.minimum(frac, 1 - frac) / 0.12) ** 2)  # 1 at a boundary between teeth
    gap[al < 1e-9] = 1.0  # the midline, between the central incisors
    back = np.abs(th) / tmax
    h = np.where(upper, 1.0, 0.9) - 0.25 * back ** 2
    sgn = -1.0 if upper else 1.0  # direction from the gum line to the biting edge
    # upper incisors reach a little below the lip contact (they show when the lips part); the lower ones
    # bite just behind them
    y_edge = MOUTH_Y + (-0.18 if upper else -0.04) + (0.3 * back ** 2 if upper else -0.2 * back ** 2)
    y_gum_line = y_edge - sgn * h
    y_top = y_gum_line - sgn * 0.45  # gum tissue beyond the crown
    w_edge = 0.14 + 0.75 * back ** 1.5
    w_cerv = 0.55 + 0.45 * back
    phi = 2 * np.pi * np.arange(nc) / nc
    c, s = np.cos(phi), np.sin(phi)
    rings, parts = [], []
    for i in range(ns):
        # loop: v in [0, 1] from the biting edge (0) to the gum tissue top (1); n across the tooth
        v = 0.5 + 0.5 * _signed_pow(s, 0.45)
        v_crown = (y_gum_line[i] - y_edge[i]) / (y_top[i] - y_edge[i])
        w = np.where(v < v_crown, w_edge[i] + (w_cerv[i] - w_edge[i]) * (v / v_crown) ** 0.7, w_cerv[i] + 0.1)
        w = w * (1.0 - 0.22 * gap[i] * (v < v_crown))
        ycoord = y_edge[i] + v * (y_top[i] - y_edge[i])
        notch = 0.08 * gap[i] * np.clip(1 - v / 0.25, 0, 1)
        ycoord = ycoord - sgn * notch
        n_off = -0.5 * w + 0.5 * w * _signed_pow(c, 0.5)
        rings.append(base[i] + n_off[:, None] * nrm[i] + ycoord[:, None] * np.array([0, 1.0, 0]))
        parts.append(np.where(v > v_crown + 0.02, "gums", "teeth"))
    ids = [mb.add(r, "teeth_upper" if upper else "teeth_lower") for r in rings]
    for i in range(ns - 1):
        pa = np.where((parts[i] == "gums") & (np.roll(parts[i], -1) == "gums"), "gums", "teeth")
        if upper:
            mb.strip(ids[i], ids[i + 1], pa)
        else:
            mb.strip(ids[i + 1], ids[i], pa)
    # end caps
    for end, flip in ((0, False), (ns - 1, True)):
        cen = int(mb.add(rings[end].mean(0)[None], "teeth_upper" if upper else "teeth_lower")[0])
        r = ids[end][::-1] if flip != upper else ids[end]
        mb.fan(r, cen, "teeth")
    return {"rings": ids}


def build_tongue(mb: MeshBuilder) -> dict:
    """The tongue: a flattened, front-tapered ellipsoid lying in the floor of the mouth (pole = the tip)."""
    cen = np.array([0.0, MOUTH_Y - 0.85, MOUTH_Z - 3.65])
    rx, ry, rz = 1.85, 0.55, 2.3
    n = 32
    lon = 2 * np.pi * np.arange(n) / n
    rings = []
    for la in np.linspace(12, 168, 14):
        a = np.radians(la)
        taper = 0.55 + 0.45 * np.sin(min(a, np.pi / 2))  # narrower toward the tip
        x = rx * taper * np.sin(a) * np.cos(lon)
        y = ry * np.sin(a) * np.round(np.sin(lon), 12)
        y = np.where(y > 0, y - 0.08 * np.exp(-(x / 0.35) ** 2) * np.sin(a), y * 0.8)  # groove, flat belly
        z = rz * np.cos(a) * np.ones(n)
        rings.append(cen + np.stack([x, y, z], 1))
    front = cen + np.array([0, 0.05, rz * 1.02])
    back = cen - np.array([0, 0, rz])
    out = _lat_long(mb, rings, front, back, ["tongue"] * 15, "tongue")
    mid = out["rings"][6]
    out["top_mid"] = int(mid[n // 4])
    out["left"] = int(mid[0])
    out["right"] = int(mid[n // 2])
    return out


def _ear_profile(r: np.ndarray, phi: np.ndarray, a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Lateral and medial surface heights (cm) of the ear shell at normalised radius r, polar angle phi
    (0 = forward, pi/2 = up) and ear-plane position (a, b); both are 0 on the outline."""
    deg = np.degrees(phi) % 360
    w_helix = _smoothstep((deg - 15) / 30) * _smoothstep((265 - deg) / 30)  # over the top and down the back
    w_anti = _smoothstep((deg - 70) / 30) * _smoothstep((235 - deg) / 30)
    lobe = _smoothstep((deg - 235) / 25) * _smoothstep((320 - deg) / 25)
    edge = np.sqrt(np.clip(1 - ((r - 0.84) / 0.16) ** 2, 0, 1)) * (r > 0.84) + (r <= 0.84)
    helix = 0.3 * edge * w_helix * (r > 0.84) + 0.3 * w_helix * (r <= 0.84) * _smoothstep((r - 0.7) / 0.14)
    base = 0.14 * edge * (1 - w_helix) + 0.1 * (1 - r * r) * w_helix
    scapha = -0.1 * np.exp(-((r - 0.72) / 0.06) ** 2) * w_helix
    anti = 0.22 * np.exp(-((r - 0.53) / 0.09) ** 2) * w_anti
    concha = -0.45 * np.exp(-(((a - 0.2) / 0.75) ** 2 + ((b + 0.45) / 0.95) ** 2) ** 1.5) * (1 - lobe)
    tragus = 0.25 * np.exp(-(((a - 1.15) / 0.3) ** 2 + ((b + 0.55) / 0.4) ** 2))
    lobe_th = 0.2 * lobe * edge
    lat = base + helix + scapha + anti + concha + tragus + lobe_th
    med = -(0.12 + 0.12 * w_helix) * edge - 0.25 * (1 - r) ** 2 - lobe_th
    return lat, med


def build_ear(mb: MeshBuilder, side: str) -> dict:
    """An ear: a closed shell (helix rim, antihelix, concha, tragus, lobe) standing off the side of the head."""
    nphi = 40
    phi = 2 * np.pi * np.arange(nphi) / nphi
    rs = np.array([0.15, 0.32, 0.48, 0.6, 0.7, 0.78, 0.84, 0.89, 0.93, 0.97, 0.99])
    s_ = np.sin(phi)
    ha = np.where(np.cos(phi) > 0, 1.45, 1.6)  # half-width: front, back
    hb = np.where(s_ > 0, 3.15, 2.95)  # half-height: top, lobe
    narrow = 1.0 - 0.3 * np.clip(-s_, 0, 1) ** 2  # the lobe is narrower
    # frame: the ear faces outward and a little forward, its top tilted back
    beta, tilt = np.radians(28.0), np.radians(14.0)
    ea = np.array([-np.sin(beta), 0.0, np.cos(beta)])  # forward in the ear plane
    eb_ = np.array([0.0, np.cos(tilt), -np.sin(tilt)])
    eb_ = _unit(eb_ - (eb_ @ ea) * ea)
    en = np.cross(ea, eb_)
    if en[0] < 0:
        en = -en
    # ear centre: just outside the skin beside the ear canal
    o = np.array([[0.0, -1.25, -0.45]])
    t = raycast(o, np.array([[1.0, 0.0, 0.0]]), t_max=12.0, step=0.1)[0]
    centre = np.array([t + 0.45, -1.25, -0.45])

    def place(r, lat_or_med):
        """(nphi, 3) points of the lateral or medial surface at normalised radius r."""
        a = r * ha * np.cos(phi) * narrow
        b = r * hb * s_
        lat, med = _ear_profile(np.full(nphi, r), phi, a, b)
        h = lat if lat_or_med == "lat" else med
        return centre + a[:, None] * ea + b[:, None] * eb_ + h[:, None] * en

    group = f"ear_{side}"
    lat_c = centre + _ear_profile(np.zeros(1), np.zeros(1), np.zeros(1), np.zeros(1))[0][0] * en
    lat_rings = [place(r, "lat") for r in rs]
    outline = place(1.0, "lat")
    med_rings = [place(r, "med") for r in rs[::-1]]
    med_c = centre + _ear_profile(np.zeros(1), np.zeros(1), np.zeros(1), np.zeros(1))[1][0] * en
    pts = [lat_c[None]] + lat_rings + [outline] + med_rings + [med_c[None]]
    if side == "R":
        pts = [p_ * MX for p_ in pts]
    ids = [mb.add(p_, group) for p_ in pts]
    ring_ids = ids[1:-1]
    flip = side == "R"

    def fan(r, c):
        """Close a ring with a fan, wound for this side."""
        mb.fan(r[::-1] if flip else r, c, "skin")

    fan(ring_ids[0], int(ids[0][0]))
    for a_, b_ in zip(ring_ids[:-1], ring_ids[1:], strict=True):
        if flip:
            mb.strip(a_, b_, "skin")
        else:
            mb.strip(b_, a_, "skin")
    fan(ring_ids[-1][::-1], int(ids[-1][0]))
    out_ids = ids[1 + len(rs)]
    return {"outline": out_ids, "all": np.concatenate(ids), "phi": phi, "centre": centre * (MX if flip else 1)}


def mirror_map(V: np.ndarray, tol: float = 1e-5) -> np.ndarray:
    """(V,) index of each vertex's mirror image (x -> -x); raises if the mesh is not symmetric."""
    tree = cKDTree(V)
    d, idx = tree.query(V * MX, k=2)
    if np.any(d[:, 0] > tol):
        raise RuntimeError(f"head generator: mesh not mirror-symmetric (max error {d[:, 0].max():.3g} cm)")
    if np.any(d[:, 1] < tol):
        raise RuntimeError("head generator: coincident vertices make the mirror map ambiguous")
    return idx[:, 0]


def symmetrize(V: np.ndarray, m: np.ndarray) -> np.ndarray:
    """Make V exactly mirror-symmetric under the map m: the +x side is copied to the -x side."""
    V = V.copy()
    selfm = m == np.arange(len(V))
    V[selfm, 0] = 0.0
    pos = (~selfm) & (V[:, 0] > 0)
    V[m[pos]] = V[pos] * MX
    return V


def _hair_volume(V: np.ndarray, F: np.ndarray, P: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Lift the hair region off the scalp (thicker away from the hairline); returns the new V and the
    skull's top point before lifting (3,)."""
    hair = np.unique(F[P == PART_LIST.index("hair")].ravel())
    top = hair[np.argmax(V[hair, 1] - 1e3 * np.abs(V[hair, 0]))]
    skull_top = V[top].copy()
    th = np.arctan2(V[hair, 0], V[hair, 2] - HAIR_AXIS_Z)
    above = V[hair, 1] - hairline_height(th)
    lift = HAIR_THICKNESS * _smoothstep(above / 2.2)
    g = np.zeros((len(hair), 3))
    h = 0.05
    for i in range(3):
        e = np.zeros(3)
        e[i] = h
        g[:, i] = skin_sdf(V[hair] + e) - skin_sdf(V[hair] - e)
    V = V.copy()
    V[hair] += lift[:, None] * _unit(g)
    return V, skull_top


def build_head_geometry() -> HeadGeometry:
    """Build the whole neutral head (deterministic)."""
    mb, info = build_skin()
    eyes = {"L": build_eyeball(mb, EYE_CENTRE, "eyeball_L"), "R": build_eyeball(mb, EYE_CENTRE * MX, "eyeball_R")}
    teeth = {"upper": build_teeth(mb, True), "lower": build_teeth(mb, False)}
    tongue = build_tongue(mb)
    ears = {"L": build_ear(mb, "L"), "R": build_ear(mb, "R")}
    V, F, P, G = mb.arrays()
    V, skull_top = _hair_volume(V, F, P)
    # landmark vertices, in no triangle: the head's pivot and the top of the skull under the hair
    V = np.concatenate([V, PIVOT[None], skull_top[None]])
    G["landmarks"] = np.array([len(V) - 2, len(V) - 1])
    m = mirror_map(V)
    V = symmetrize(V, m)
    geo = HeadGeometry(V=V, F=F, part=P, mirror=m, groups=G, eye_shape=info["eye_shape"])
    geo.eye = {"L": info["eye_L"], "R": info["eye_R"]}
    geo.eye["L"]["centre"] = EYE_CENTRE.copy()
    geo.eye["R"]["centre"] = EYE_CENTRE * MX
    geo.eye["open_dir"] = info["eye_open_dir"]
    geo.mouth = dict(info["mouth"], u=info["mouth_u"], side=info["mouth_side"])
    geo.extra = {"eyeballs": eyes, "teeth": teeth, "tongue": tongue, "ears": ears, "brow": info["brow"],
                 "hairline": info["hairline"]}
    return geo
