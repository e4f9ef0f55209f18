"""Find the MPEG-4 feature points on a face nobody annotated: an avatar's neutral mesh, its ARKit-named targets
(their canonical names in ``rig.meta["arkit"]``), its parts, eyeballs and head bone (:func:`find_fps`). No vertex
numbers and no FP map of any other face are used: every rule is geometric or a motion of a named shape, measured
in the face's own size (the eyes' distance).

The frame: the symmetry plane of the skin, fitted by pairing each vertex with the one nearest its mirror image
(from the plane between the eyes, or x = 0), gives x; y is up, z forward. Then, in order (later steps measure
from earlier FPs; an FP the rig's ``fp`` already holds is kept and measured from):

- eyes (3.x): pupils 3.5/3.6 where the iris's front disk's axis meets the cornea; upper lids 3.1/3.2 the lowest of
  the lid above the pupil that ``eyeBlink*`` moves down most; lower lids 3.3/3.4 the highest skin below the pupil;
  corners 3.7/3.8/3.11/3.12 the ends of the opening through which the eyeball is seen from the front (a depth
  buffer of skin and eyeball, :func:`zbuffer`), snapped to the lid margin; 3.9/3.10 and 3.13/3.14 the deepest
  front-facing skin below and above the lid margins;
- lips: 2.2/2.3 the closest pair of midline vertices that ``jawOpen`` pulls apart (the lips' contact), the inner
  corners 2.4/2.5 at the ``mouthStretch*`` motion peak and the outer 8.3/8.4 at the ``mouthSmile*`` peak (each
  within reach of the lips), 2.6-2.9 halfway along the contact, 8.1/8.2 the upper and lower lip's front-most
  midline points, 8.5-8.8 halfway along each lip's front line, 8.9/8.10 its highest points beside the middle;
- nose (9.x): tip 9.3 the most forward midline skin between the eyes and the mouth, 9.15 the deepest midline skin
  between it and the upper lip, 9.1/9.2 the deepest groove beside the nose's base, 9.4/9.5, 9.6/9.7 and
  9.12-9.14 the front-most skin at heights and halfway points between those and the nasion;
  9.10/9.11 the biting edges of the teeth part's incisors (``jawOpen`` tells the lower);
- chin: 2.1 the jaw-borne (``jawOpen``) midline point furthest down and forward, 2.10 the most forward midline
  skin between the fold under the lip and 2.1;
- brows (4.x): the highest point 4.3/4.4 at the ``browDown*`` motion peak, the inner ends 4.1/4.2 on the brow
  ridge above the alar crease, the outer ends 4.5/4.6 on the ridge where the forehead turns to the temple;
- cheeks (5.x): the front-most skin at points set by the eye corners, lower lids, lip corners and 9.15 (the
  ``cheekPuff`` and ``cheekSquint*`` peaks lie at the lip corners and beside the eyes, not at these points);
- tongue (6.x): the tongue part (else what ``tongueOut`` moves): its highest, front-most and widest points;
- 7.1: the midline vertex nearest the head bone; ears 10.1-10.4: the skin that stands out of a smooth fit to the
  side of the head, its highest and rearmost points; 11.4-11.6: the highest skin, the hair over it (or 11.4), the
  rearmost midline skin.

Placed on an ARKit avatar with eyeballs, teeth, a tongue and a head bone (:data:`PLACEABLE`, 69 FPs; every FP a
low-level FAP moves and every FP the FAPU are measured from among them): all but the jaw's outline 2.11-2.14
(jawOpen moves the neck too), the gum lines 9.8/9.9, the ear lobes and where the ears meet the head 10.5-10.10
and the hairline 11.1-11.3, which are reported missing with the reason. ``scripts/fp_accuracy.py`` measures the
placement on held-out avatars (docs/eval/fp_accuracy.md).

``landmarks`` (the bank layer's MediaPipe FaceMesh on a frontal render, :mod:`fapstream.bank.fplandmarks`) place
an FP the steps cannot (a missing target, say) and cross-check the rest: ``how`` says how far apart they are.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Mapping

import numpy as np

from ..errors import BankError
from ..mpeg4.faps import FAPS, HIGH_LEVEL
from ..mpeg4.fapu import REQUIRED_FPS
from ..mpeg4.fdp import FP_IDS
from .rig import Rig

# the FPs a low-level FAP moves (or turns about), and those the FAPU are measured between
FAP_FPS = tuple(sorted({p for f in FAPS if f.kind != HIGH_LEVEL for p in f.fps} | set(REQUIRED_FPS),
                       key=FP_IDS.index))

SKIN_PARTS = ("skin", "lips", "brows")
# what an ARKit avatar with eyeballs, teeth, a tongue and a head bone gets placed (see the module docstring)
PLACEABLE = ("2.1", "2.2", "2.3", "2.4", "2.5", "2.6", "2.7", "2.8", "2.9", "2.10",
             "3.1", "3.2", "3.3", "3.4", "3.5", "3.6", "3.7", "3.8", "3.9", "3.10", "3.11", "3.12", "3.13", "3.14",
             "4.1", "4.2", "4.3", "4.4", "4.5", "4.6", "5.1", "5.2", "5.3", "5.4", "6.1", "6.2", "6.3", "6.4", "7.1",
             "8.1", "8.2", "8.3", "8.4", "8.5", "8.6", "8.7", "8.8", "8.9", "8.10",
             "9.1", "9.2", "9.3", "9.4", "9.5", "9.6", "9.7", "9.10", "9.11", "9.12", "9.13", "9.14", "9.15",
             "10.1", "10.2", "10.3", "10.4", "11.4", "11.5", "11.6")

Landmarks = Mapping[str, int] | Callable[[Rig], Mapping[str, int]]
LANDMARK_HOW = "FaceMesh landmark on a frontal render"


@dataclass
class FpResult:
    """What :func:`find_fps` found: ``fp`` FDP id -> vertex, ``how`` FDP id -> a short phrase saying where it came
    from, ``missing`` FDP id -> why it could not be placed."""

    fp: dict[str, int] = field(default_factory=dict)
    how: dict[str, str] = field(default_factory=dict)
    missing: dict[str, str] = field(default_factory=dict)
    frame: str = ""  # the symmetry plane found


# ----------------------------------------------------------------------------------------------------------
# small geometry


def zbuffer(xy: np.ndarray, z: np.ndarray, tris: np.ndarray, lo: np.ndarray, step: float, shape: tuple[int, int]
            ) -> tuple[np.ndarray, np.ndarray]:
    """(owner, depth) of an orthographic view down -z: the front-most triangle (index into ``tris``, -1 none) at
    each pixel of a grid (rows: y from ``lo[1]`` up, columns: x from ``lo[0]``), and its z."""
    H, W = shape
    owner = np.full(H * W, -1, np.int64)
    depth = np.full(H * W, -np.inf)
    uv = (np.asarray(xy, float) - lo) / step
    A, B, C = uv[tris[:, 0]], uv[tris[:, 1]], uv[tris[:, 2]]
    det = (B[:, 0] - A[:, 0]) * (C[:, 1] - A[:, 1]) - (C[:, 0] - A[:, 0]) * (B[:, 1] - A[:, 1])
    corners = np.stack([A, B, C])
    x0 = np.clip(np.floor(corners[..., 0].min(0)), 0, W - 1).astype(np.int64)
    x1 = np.clip(np.ceil(corners[..., 0].max(0)), 0, W - 1).astype(np.int64)
    y0 = np.clip(np.floor(corners[..., 1].min(0)), 0, H - 1).astype(np.int64)
    y1 = np.clip(np.ceil(corners[..., 1].max(0)), 0, H - 1).astype(np.int64)
    nx, ny = x1 - x0 + 1, y1 - y0 + 1
    counts = np.where(np.abs(det) > 1e-12, nx * ny, 0)
    t = np.repeat(np.arange(len(tris)), counts)  # (triangle, pixel of its box) pairs
    k = np.arange(len(t)) - np.repeat(np.cumsum(counts) - counts, counts)
    gx, gy = x0[t] + k % nx[t], y0[t] + k // nx[t]
    a, dt = A[t], det[t]
    l1 = ((gx - a[:, 0]) * (C[t, 1] - a[:, 1]) - (C[t, 0] - a[:, 0]) * (gy - a[:, 1])) / dt
    l2 = ((B[t, 0] - a[:, 0]) * (gy - a[:, 1]) - (gx - a[:, 0]) * (B[t, 1] - a[:, 1])) / dt
    l0 = 1 - l1 - l2
    inside = (l0 >= -1e-9) & (l1 >= -1e-9) & (l2 >= -1e-9)
    tt = tris[t[inside]]
    zz = l0[inside] * z[tt[:, 0]] + l1[inside] * z[tt[:, 1]] + l2[inside] * z[tt[:, 2]]
    pix = (gy * W + gx)[inside]
    order = np.lexsort((zz, pix))  # by pixel, then depth: the last of each pixel's run is the front-most
    last = order[np.r_[pix[order][1:] != pix[order][:-1], True]]
    owner[pix[last]] = t[inside][last]
    depth[pix[last]] = zz[last]
    return owner.reshape(H, W), depth.reshape(H, W)


# ----------------------------------------------------------------------------------------------------------
# the finder


class _Finder:
    """The state of one search: the rig in its face frame (x across the symmetry plane, y up, z forward), its
    motions, and the FPs placed so far."""

    def __init__(self, rig: Rig, anchors: Mapping[str, int]):
        from scipy.spatial import cKDTree

        self.rig = rig
        self.anchors = dict(anchors)
        self.fp: dict[str, int] = {}
        self.how: dict[str, str] = {}
        self.missing: dict[str, str] = {}
        self.P = np.asarray(rig.neutral, float)
        part_of = np.asarray(rig.part_names)[np.maximum(rig.vertex_part(), 0)]
        self.part = part_of
        self.arkit = {c: n for c, n in (rig.meta.get("arkit") or {}).items() if n in rig.targets}
        skin = rig.skin_vertices
        if skin is None or not len(skin):
            skin = np.flatnonzero(np.isin(part_of, SKIN_PARTS))
        self.skin = np.asarray(skin, np.int64)
        eye_ids = {s: np.asarray(v, np.int64) for s, v in rig.eye_vertices.items() if len(v)}
        self.eyes = {s: (eye_ids[s], np.asarray(rig.eye_centres[s], float)) for s in eye_ids}
        self.cKDTree = cKDTree

    def check_face_like(self, landmarks: Landmarks | None) -> None:
        """Refuse a rig with neither ARKit-named targets that move it nor eyeballs (nor, when given, landmarks)."""
        moving = any(np.abs(self.rig.targets[n]).max() > 0 for n in self.arkit.values())
        if len(self.skin) >= 10 and (moving or self.eyes):
            return
        self.landmarks = landmarks
        if landmarks is not None and len(self.skin) >= 10 and self.landmark_map():
            return
        where = self.rig.meta.get("source", self.rig.name)
        seen = ", no face FaceMesh sees" if landmarks is not None else ""
        raise BankError(f"{where}: nothing face-like to place the MPEG-4 feature points on (no ARKit-named targets "
                        f"such as jawOpen or eyeBlinkLeft, no eyeballs{seen}); give the points in an FP map YAML "
                        "(\"9.3\": VERTEX, one line per point)")

    # -- bookkeeping --------------------------------------------------------------------------------

    def put(self, pid: str, v: int, how: str) -> None:
        if pid in self.anchors:
            return
        self.fp[pid] = int(v)
        self.how[pid] = how
        self.missing.pop(pid, None)

    def miss(self, pid: str, why: str) -> None:
        if pid not in self.fp and pid not in self.anchors:
            self.missing.setdefault(pid, why)

    def has(self, *pids: str) -> bool:
        return all(p in self.fp or p in self.anchors for p in pids)

    def vertex(self, pid: str) -> int:
        return self.anchors.get(pid, self.fp.get(pid))

    def X(self, pid: str) -> np.ndarray:
        """Face-frame position of a placed FP."""
        return self.F[self.vertex(pid)]

    def motion(self, name: str) -> np.ndarray | None:
        """(V, 3) face-frame displacement of the ARKit shape ``name`` (canonical), or None if the rig lacks it or it
        moves nothing."""
        t = self.arkit.get(name)
        if t is None:
            return None
        d = np.asarray(self.rig.targets[t], float) @ self.R.T
        return d if np.abs(d).max() > 0 else None

    # -- the frame ------------------------------------------------------------------------------------

    def frame(self) -> None:
        """Scale, symmetry plane and face frame."""
        P, skin = self.P, self.skin
        if len(self.eyes) == 2:
            self.u = float(np.linalg.norm(self.eyes["L"][1] - self.eyes["R"][1]))
            x0 = 0.5 * (self.eyes["L"][1][0] + self.eyes["R"][1][0])
        else:
            self.u = 0.4 * float(np.ptp(P[skin, 0]))
            x0 = float(np.median(P[skin, 0]))
        n, d, resid = self._mirror_plane(P[skin[:: max(1, len(skin) // 6000)]], x0)
        ey = np.array([0.0, 1.0, 0.0]) - n[1] * n
        ey /= np.linalg.norm(ey)
        ez = np.cross(n, ey)
        self.R = np.stack([n, ey, ez])  # rows: the frame's axes in rig coordinates
        self.origin = d * n
        self.F = (P - self.origin) @ self.R.T
        self.plane = (n, d, resid)
        tilt = float(np.degrees(np.arccos(min(1.0, abs(n[0])))))
        self.frame_note = (f"symmetry plane x = {d:.4g} {self.rig.units}, tilted {tilt:.2g} degrees from the yz "
                           f"plane; mirror images {resid:.2g} {self.rig.units} apart (median)")
        X = self.F
        for tol in (0.004, 0.008, 0.016):
            mid = skin[np.abs(X[skin, 0]) < tol * self.u]
            if len(mid) >= 40:
                break
        self.mid = mid
        self.tree = self.cKDTree(X[skin])
        front_z = np.percentile(X[skin, 2], 90)
        self.face = skin[X[skin, 2] > front_z - 1.2 * self.u]  # the skin facing the camera: not the back of the head

    def _mirror_plane(self, Q: np.ndarray, x0: float) -> tuple[np.ndarray, float, float]:
        """(normal, offset, residual) of the plane the points ``Q`` are most nearly mirror images about, from the
        plane x = ``x0``: pair each point with the point nearest its mirror image, refit, repeat."""
        tree = self.cKDTree(Q)
        n, d = np.array([1.0, 0.0, 0.0]), x0
        resid = 0.0
        for _ in range(8):
            M = Q - 2 * (Q @ n - d)[:, None] * n
            dist, j = tree.query(M)
            resid = float(np.median(dist))
            keep = dist < 3 * resid + 1e-12
            p, q = Q[keep], Q[j[keep]]
            diff = p - q
            big = np.linalg.norm(diff, axis=1) > 0.05 * self.u
            if big.sum() < 10:
                break
            w = diff[big] * np.sign(diff[big] @ n)[:, None]
            n_new = w.sum(0)
            n_new /= np.linalg.norm(n_new)
            d_new = float(np.mean((p + q) @ n_new) / 2)
            done = np.linalg.norm(n_new - n) < 1e-6 and abs(d_new - d) < 1e-6 * self.u
            n, d = n_new, d_new
            if done:
                break
        return n, d, resid

    # -- helpers in the face frame ----------------------------------------------------------------------

    def near(self, p: np.ndarray, ids: np.ndarray | None = None) -> int:
        """The skin vertex (or vertex of ``ids``) nearest the face-frame point ``p``."""
        if ids is None:
            return int(self.skin[self.tree.query(p)[1]])
        return int(ids[np.argmin(np.linalg.norm(self.F[ids] - p, axis=1))])

    def front(self, x: float, y: float, radius: float | None = None, ids: np.ndarray | None = None) -> int | None:
        """The front-most skin vertex (or of ``ids``) within ``radius`` of (x, y) seen from the front."""
        ids = self.face if ids is None else ids
        r = 0.04 * self.u if radius is None else radius
        X = self.F[ids]
        k = np.flatnonzero(np.hypot(X[:, 0] - x, X[:, 1] - y) < r)
        if not len(k):
            return None
        return int(ids[k[np.argmax(X[k, 2])]])

    def side_ids(self, ids: np.ndarray, s: int) -> np.ndarray:
        return ids[self.F[ids, 0] * s > 0]

    def peak(self, d: np.ndarray, ids: np.ndarray, frac: float = 0.97) -> np.ndarray:
        """Face-frame centroid of the vertices of ``ids`` a motion ``d`` moves at least ``frac`` of its most."""
        m = np.linalg.norm(d[ids], axis=1)
        top = ids[m >= frac * m.max()]
        return self.F[top].mean(0)

    # -- eyes -----------------------------------------------------------------------------------------

    EYE_FPS = {"L": ("3.5", "3.1", "3.3", "3.7", "3.11", "3.13", "3.9"),
               "R": ("3.6", "3.2", "3.4", "3.12", "3.8", "3.14", "3.10")}

    def eye_group(self) -> None:
        from ..util.geometry import vertex_normals

        self.normals = vertex_normals(self.P, self.rig.faces) @ self.R.T
        for s, sign in (("L", 1), ("R", -1)):
            pupil, up, low, outer, inner, up_out, low_out = self.EYE_FPS[s]
            if s not in self.eyes:
                for pid in self.EYE_FPS[s]:
                    self.miss(pid, "no eyeball on this side (no eye mesh found)")
                continue
            ids, c = self.eyes[s]
            cF = (c - self.origin) @ self.R.T
            parts = self.part[ids]
            disk = ids[np.isin(parts, ("iris", "pupil"))]
            shell = ids[parts == "cornea"] if (parts == "cornea").sum() >= 8 else ids
            if len(disk) >= 8:  # the iris's front disk: its centroid sets the axis, the axis the disk
                axis = np.array([0.0, 0.0, 1.0])
                for _ in range(3):
                    t = (self.F[disk] - cF) @ axis
                    front = disk[t > t.max() - 0.02 * self.u]
                    centre = self.F[front].mean(0)
                    axis = (centre - cF) / np.linalg.norm(centre - cF)
                normal = np.linalg.svd(self.F[front] - centre, full_matrices=False)[2][2]
                axis = normal * np.sign(normal @ axis)
                how = "the cornea on the axis of the iris's front disk"
            else:
                centre, axis, how = cF, np.array([0.0, 0.0, 1.0]), "the eyeball's front along +z (no iris part)"
            rel = self.F[shell] - centre
            along = rel @ axis
            off = np.linalg.norm(rel - np.outer(along, axis), axis=1) + np.where(along > 0, 0.0, np.inf)
            self.put(pupil, shell[np.argmin(off)], how)
            self.eye_frame = getattr(self, "eye_frame", {})
            white = ids[parts == "sclera"] if (parts == "sclera").sum() >= 8 else ids
            radius = float(np.median(np.linalg.norm(self.F[white] - cF, axis=1)))
            self.eye_frame[s] = (cF, axis, radius)
            self.lids(s, sign)
            self.eye_corners(s, sign, ids, cF, radius)

    def lids(self, s: str, sign: int) -> None:
        pupil, up, low, outer, inner, up_out, low_out = self.EYE_FPS[s]
        X, u = self.F, self.u
        p = self.X(pupil)
        col = self.skin[(np.abs(X[self.skin, 0] - p[0]) < 0.02 * u) & (X[self.skin, 2] > p[2] - 0.17 * u)
                        & (np.abs(X[self.skin, 1] - p[1]) < 0.3 * u)]
        above, below = col[X[col, 1] > p[1]], col[X[col, 1] < p[1]]
        blink = self.motion("eyeBlink" + ("Left" if s == "L" else "Right"))
        if not len(above) or not len(below):
            self.miss(up, "no skin above and below the pupil")
            self.miss(low, "no skin above and below the pupil")
            return
        if blink is not None and (-blink[above, 1]).max() > 0.05 * u:
            down = -blink[above, 1]
            moving = above[down >= 0.85 * down.max()]
            self.put(up, moving[np.argmin(X[moving, 1])], f"eyeBlink{'Left' if s == 'L' else 'Right'} motion: the "
                     "lowest of the lid above the pupil moving down most")
        else:
            self.miss(up, f"no eyeBlink{'Left' if s == 'L' else 'Right'} target to find the upper lid by")
        self.put(low, below[np.argmax(X[below, 1])], "the lower lid margin: the highest skin below the pupil")
        if not self.has(up):
            for pid in (up_out, low_out):
                self.miss(pid, f"needs {up}")
            return
        yu, yl = X[self.vertex(up), 1], X[self.vertex(low), 1]
        front = col[self.normals[col, 2] > 0.3]
        crease = front[(X[front, 1] > yu + 0.025 * u) & (X[front, 1] < yu + 0.2 * u)]
        if len(crease):
            self.put(up_out, crease[np.argmin(X[crease, 2])], "the upper lid crease: the deepest front-facing skin "
                     "above the lid margin")
        self.miss(up_out, "no front-facing skin above the lid margin")
        trough = front[(X[front, 1] < yl - 0.025 * u) & (X[front, 1] > yl - 0.17 * u)]
        if len(trough):
            self.put(low_out, trough[np.argmin(X[trough, 2])], "the lower lid's fold: the deepest front-facing skin "
                     "below the lid margin")
        self.miss(low_out, "no front-facing skin below the lid margin")

    def eye_corners(self, s: str, sign: int, ids: np.ndarray, cF: np.ndarray, radius: float) -> None:
        """The eye's corners: the ends of the opening through which the eyeball is seen from the front."""
        from scipy import ndimage

        pupil, up, low, outer, inner, up_out, low_out = self.EYE_FPS[s]
        X, u = self.F, self.u
        half = 1.7 * radius
        lo = cF[:2] - half
        step = 0.003 * u
        n = int(np.ceil(2 * half / step)) + 1
        is_eye = np.zeros(len(X), bool)
        is_eye[ids] = True
        usable = is_eye.copy()
        usable[self.skin] = True
        tris = self.rig.faces[usable[self.rig.faces].all(axis=1)]
        cen = X[tris].mean(axis=1)
        facing = np.cross(X[tris[:, 1]] - X[tris[:, 0]], X[tris[:, 2]] - X[tris[:, 0]])[:, 2] > 0
        keep = (np.abs(cen[:, :2] - cF[:2]) < half).all(axis=1) & (cen[:, 2] > cF[2] - 0.5 * radius) & facing
        tris = tris[keep]
        owner, depth = zbuffer(X[:, :2], X[:, 2], tris, lo, step, (n, n))
        shown = np.ones(owner.shape, bool)  # not covered by skin
        hit = owner >= 0
        shown[hit] = is_eye[tris[owner[hit], 0]]
        lab, _ = ndimage.label(shown)
        pj, pi = np.round((X[self.vertex(pupil), :2] - lo) / step).astype(int)
        if not (0 <= pi < n and 0 <= pj < n) or lab[pi, pj] == 0:
            self.miss(outer, "the eyeball is not seen through an opening in the skin")
            self.miss(inner, "the eyeball is not seen through an opening in the skin")
            return
        hole = lab == lab[pi, pj]
        rows, cols = np.nonzero(hole)
        pts = lo + step * np.c_[cols, rows]
        # the lid margin: skin seen from the front beside the opening
        rim = ndimage.binary_dilation(hole, iterations=3) & ~hole
        near = self.skin[(np.abs(X[self.skin, :2] - cF[:2]) < half).all(axis=1)]
        ij = np.round((X[near, :2] - lo) / step).astype(int)
        ok = (ij >= 0).all(axis=1) & (ij < n).all(axis=1)
        near, ij = near[ok], ij[ok]
        seen = X[near, 2] >= depth[ij[:, 1], ij[:, 0]] - 0.005 * u
        margin = near[seen & rim[ij[:, 1], ij[:, 0]]]
        if not len(margin):
            margin = near[seen]
        c2 = pts.mean(0)
        _, _, vt = np.linalg.svd(pts - c2, full_matrices=False)
        ax = vt[0] * np.sign(vt[0][0] * sign or 1.0)  # toward the face's outside
        t = (pts - c2) @ ax
        ends = (pts[t >= t.max() - 0.01 * u].mean(0), pts[t <= t.min() + 0.01 * u].mean(0))
        for pid, end in zip((outer, inner), ends, strict=True):
            v = margin[np.argmin(np.linalg.norm(X[margin, :2] - end, axis=1))]
            self.put(pid, v, "an end of the eye opening seen from the front")

    # -- lips -----------------------------------------------------------------------------------------

    def lip_group(self) -> None:
        X, u, skin = self.F, self.u, self.skin
        J = self.motion("jawOpen")
        if J is None:
            self.lips_missing("no jawOpen target to tell the lips apart by")
            return
        g = np.linalg.norm(J, axis=1)
        g /= g[skin].max()
        self.jaw = g
        # the lips' contact: vertices side by side that the jaw pulls apart
        sel = skin[(g[skin] > 0.005) & (X[skin, 1] < self.eye_y())]
        pairs = self.cKDTree(X[sel]).query_pairs(0.025 * u, output_type="ndarray")
        a, b = sel[pairs[:, 0]], sel[pairs[:, 1]]
        apart = np.abs(g[a] - g[b]) > 0.3
        a, b = a[apart], b[apart]
        up, low = np.where(g[a] < g[b], a, b), np.where(g[a] < g[b], b, a)
        gap = np.linalg.norm(X[up] - X[low], axis=1)
        self.contact = (up, low, gap)
        mid = (np.abs(X[up, 0]) < 0.01 * u) & (np.abs(X[low, 0]) < 0.01 * u)
        if not mid.any():
            self.lips_missing("jawOpen parts no lips on the midline")
            return
        k = np.flatnonzero(mid)
        k = k[gap[k] <= 1.5 * gap[k].min() + 1e-12]
        k = k[np.argmax(X[up[k], 2] + X[low[k], 2])]
        self.put("2.2", up[k], "jawOpen motion: the upper of the closest pair of midline vertices the jaw parts")
        self.put("2.3", low[k], "jawOpen motion: the lower of the closest pair of midline vertices the jaw parts")

    def lips_missing(self, why: str) -> None:
        for pid in ("2.2", "2.3", "2.6", "2.7", "2.8", "2.9", "8.1", "8.2", "8.5", "8.6", "8.7", "8.8", "8.9", "8.10"):
            self.miss(pid, why)

    def lip_corners(self) -> None:
        """The corners: where mouthStretch (inner) and mouthSmile (outer) move the skin most, near the lips."""
        lips = np.unique(np.r_[self.contact[0], self.contact[1]]) if hasattr(self, "contact") else None
        for s, sign, inner, outer in (("Left", 1, "2.4", "8.3"), ("Right", -1, "2.5", "8.4")):
            side = self.side_ids(self.skin, sign)
            for pid, name, what in ((inner, "mouthStretch" + s, "inner"), (outer, "mouthSmile" + s, "outer")):
                d = self.motion(name)
                if d is None:
                    self.miss(pid, f"no {name} target to find the {what} lip corner by")
                    continue
                p = self.peak(d, side)
                if lips is not None and len(lips) and np.linalg.norm(self.F[lips] - p, axis=1).min() > 0.15 * self.u:
                    self.miss(pid, f"{name} moves the skin most away from the lips")
                    continue
                self.put(pid, self.near(p), f"{name} motion peak")

    def eye_z(self) -> float:
        if hasattr(self, "eye_frame") and self.eye_frame:
            return float(np.mean([f[0][2] for f in self.eye_frame.values()]))
        return float(np.percentile(self.F[self.skin, 2], 75))

    def eye_y(self) -> float:
        if hasattr(self, "eye_frame") and self.eye_frame:
            return float(np.mean([f[0][1] for f in self.eye_frame.values()]))
        return float(np.percentile(self.F[self.skin, 1], 75))

    def contact_at(self, x: float, upper: bool) -> int | None:
        """The upper (or lower) vertex of the closest contact pair in the column at ``x``."""
        up, low, gap = self.contact
        px = 0.5 * (self.F[up, 0] + self.F[low, 0])
        k = np.flatnonzero(np.abs(px - x) < 0.012 * self.u)
        if not len(k):
            return None
        k = k[gap[k] <= 1.6 * gap[k].min() + 1e-12]  # the lips touch along a band: its front edge
        k = k[np.argmax(self.F[up[k], 2] + self.F[low[k], 2])]
        return int(up[k] if upper else low[k])

    def inner_contour(self) -> None:
        X = self.F
        if not hasattr(self, "contact"):
            return
        for corner, upper_mid, lower_mid in (("2.4", "2.6", "2.8"), ("2.5", "2.7", "2.9")):
            if not self.has(corner, "2.2", "2.3"):
                for pid in (upper_mid, lower_mid):
                    self.miss(pid, f"needs {corner}, 2.2 and 2.3")
                continue
            xc = X[self.vertex(corner), 0]
            for pid, upper, middle in ((upper_mid, True, "2.2"), (lower_mid, False, "2.3")):
                line = [self.contact_at(x, upper) for x in np.linspace(0.0, xc, 24)[1:-1]]
                line = [self.vertex(middle)] + [v for v in line if v is not None] + [self.vertex(corner)]
                self.put(pid, self.near(self.halfway(X[line])), f"jawOpen motion: halfway along the lips' contact "
                         f"from {middle} to {corner}")

    @staticmethod
    def halfway(pts: np.ndarray) -> np.ndarray:
        """The point at half the length of the polyline ``pts``."""
        seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
        cum = np.cumsum(seg)
        k = int(np.searchsorted(cum, cum[-1] / 2))
        return pts[k] + (cum[-1] / 2 - (cum[k] - seg[k])) / max(seg[k], 1e-12) * (pts[k + 1] - pts[k])

    def lip_line(self, upper: bool, x_end: float) -> np.ndarray:
        """(k, 3) the front-most vertex of the upper (lower) lip in columns from the midline to ``x_end``."""
        X, u, g = self.F, self.u, self.jaw
        out = []
        for x in np.linspace(0.0, x_end, 24):
            c = self.contact_at(x, upper)
            if c is None:
                continue
            y0 = X[c, 1]
            col = self.skin[np.abs(X[self.skin, 0] - x) < 0.02 * u]
            if upper:
                col = col[(g[col] < 0.5) & (X[col, 1] >= y0) & (X[col, 1] < y0 + 0.17 * u)]
            else:
                col = col[(g[col] >= 0.5) & (X[col, 1] <= y0) & (X[col, 1] > y0 - 0.25 * u)]
            if len(col):
                out.append(col[np.argmax(X[col, 2])])
        return np.array(out, np.int64)

    def outer_contour(self) -> None:
        X = self.F
        if not hasattr(self, "contact"):
            return
        for upper, middle in ((True, "8.1"), (False, "8.2")):
            line = self.lip_line(upper, 0.0)
            if len(line):
                self.put(middle, line[0], f"the {'upper' if upper else 'lower'} lip's front-most midline vertex")
        for corner, up_mid, low_mid, bow in (("8.3", "8.5", "8.7", "8.10"), ("8.4", "8.6", "8.8", "8.9")):
            if not self.has(corner, "8.1", "8.2"):
                for pid in (up_mid, low_mid, bow):
                    self.miss(pid, f"needs {corner}, 8.1 and 8.2")
                continue
            xc = self.X(corner)[0]
            for pid, upper, middle in ((up_mid, True, "8.1"), (low_mid, False, "8.2")):
                line = self.lip_line(upper, xc)
                pts = np.r_[X[[self.vertex(middle)]], X[line[1:]], X[[self.vertex(corner)]]]
                which = "upper" if upper else "lower"
                self.put(pid, self.near(self.halfway(pts)), f"halfway along the {which} lip's front line from "
                         f"{middle} to {corner}")
                if upper:
                    xs = X[line, 0] * np.sign(xc)
                    k = np.flatnonzero((xs > 0.1 * abs(xc)) & (xs < 0.6 * abs(xc)))
                    if len(k):
                        self.put(bow, line[k[np.argmax(X[line[k], 1])]], "the highest point of the upper lip's "
                                 "front line beside the middle (Cupid's bow)")

    # -- nose and chin ----------------------------------------------------------------------------------

    def concavity(self, ids: np.ndarray, radius: float) -> np.ndarray:
        """How far the skin within ``radius`` of each vertex lies in front of it, along its normal (a groove: +)."""
        X = self.F
        near = self.tree.query_ball_point(X[ids], radius)
        return np.array([self.normals[v] @ (X[self.skin[j]].mean(0) - X[v]) for v, j in zip(ids, near, strict=True)])

    def nose_group(self) -> None:
        X, u, mid = self.F, self.u, self.mid
        low_end = X[self.vertex("2.2"), 1] if self.has("2.2") else np.percentile(X[self.skin, 1], 30)
        m = mid[(X[mid, 1] < self.eye_y()) & (X[mid, 1] > low_end)]
        if not len(m):
            self.miss("9.3", "no midline skin between the eyes and the mouth")
            return
        self.put("9.3", m[np.argmax(X[m, 2])], "symmetry plane: the most forward midline skin between the eyes and "
                 "the mouth")
        y93 = X[self.vertex("9.3"), 1]
        if self.has("8.1"):
            sub = mid[(X[mid, 1] < y93) & (X[mid, 1] > X[self.vertex("8.1"), 1]) & (X[mid, 2] > X[self.vertex("8.1"), 2]
                                                                                   - 0.2 * u)]
            if len(sub):
                self.put("9.15", sub[np.argmin(X[sub, 2])], "symmetry plane: the deepest midline skin between the "
                         "nose tip and the upper lip")
            else:
                self.miss("9.15", "no midline skin between the nose tip (9.3) and the upper lip (8.1)")
        else:
            self.miss("9.15", "needs 8.1 (the upper lip)")
        if self.has("9.15"):
            s15 = X[self.vertex("9.15")]
            for sign, ala, bottom in ((1, "9.1", "9.5"), (-1, "9.2", "9.4")):
                xs = X[self.skin, 0] * sign
                reg = self.skin[(xs > 0.07 * u) & (xs < 0.42 * u) & (X[self.skin, 1] > s15[1] - 0.07 * u)
                                & (X[self.skin, 1] < s15[1] + 0.17 * u) & (X[self.skin, 2] > s15[2] - 0.34 * u)]
                if not len(reg):
                    self.miss(ala, "no skin beside the nose's base")
                    continue
                v = reg[np.argmax(self.concavity(reg, 0.025 * u))]
                self.put(ala, v, "the deepest groove beside the nose's base (the alar crease)")
                v = self.front(0.48 * X[v, 0], X[v, 1], 0.015 * u)
                if v is not None:
                    self.put(bottom, v, "the front-most skin halfway from the midline to the alar crease at its height")
                else:
                    self.miss(bottom, "no skin halfway from the midline to the alar crease")
        else:
            for pid in ("9.1", "9.2", "9.4", "9.5"):
                self.miss(pid, "needs 9.15 (the nose's bottom)")
        # the bridge: nasion, the nose bone's end and the edges beside them
        brow_y = self.eye_y() + 0.4 * u
        bridge = mid[(X[mid, 1] < brow_y) & (X[mid, 1] > y93) & (X[mid, 2] > self.eye_z())]
        if len(bridge):
            nasion = bridge[np.argmin(X[bridge, 2])]
            yn = X[nasion, 1]
            y12 = 0.5 * (yn + y93)
            dorsum = bridge[X[bridge, 2] > (X[self.vertex("9.15"), 2] if self.has("9.15") else -np.inf)]
            if len(dorsum):
                v12 = dorsum[np.argmin(np.abs(X[dorsum, 1] - y12))]
                self.put("9.12", v12, "symmetry plane: the midline halfway in height from the nasion to the nose tip")
                for pid, ala in (("9.13", "9.1"), ("9.14", "9.2")):
                    if self.has(ala):
                        v = self.front(0.5 * X[self.vertex(ala), 0], X[v12, 1])
                        if v is not None:
                            self.put(pid, v, "the front-most skin at 9.12's height halfway to the alar crease")
                    else:
                        self.miss(pid, f"needs {ala}")
            for pid, canthus in (("9.7", "3.11"), ("9.6", "3.8")):
                if self.has(canthus):
                    v = self.front(0.5 * X[self.vertex(canthus), 0], yn)
                    if v is not None:
                        self.put(pid, v, "the front-most skin at the nasion's height halfway to the inner eye corner")
                else:
                    self.miss(pid, f"needs {canthus}")
        else:
            for pid in ("9.6", "9.7", "9.12", "9.13", "9.14"):
                self.miss(pid, "no midline skin between the nose tip and the brows (no nasion)")

    def chin_group(self) -> None:
        X, u, mid = self.F, self.u, self.mid
        for pid in ("2.11", "2.12", "2.13", "2.14"):
            self.miss(pid, "the jaw's outline is marked by neither the geometry nor the targets (jawOpen moves the "
                      "neck too)")
        if not hasattr(self, "jaw") or not self.has("8.2"):
            for pid in ("2.1", "2.10"):
                self.miss(pid, "needs jawOpen and the lower lip (8.2)")
            return
        p82 = X[self.vertex("8.2")]
        chin = mid[(self.jaw[mid] > 0.5) & (X[mid, 1] < p82[1] - 0.17 * u) & (X[mid, 2] > p82[2] - 0.68 * u)]
        if not len(chin):
            self.miss("2.1", "no jaw-borne midline skin below the lower lip")
            return
        self.put("2.1", chin[np.argmax(X[chin, 2] - X[chin, 1])], "jawOpen motion and the symmetry plane: the jaw's "
                 "midline point furthest down and forward")
        p21 = X[self.vertex("2.1")]
        below = mid[(X[mid, 1] < p82[1]) & (X[mid, 1] > p82[1] - 0.25 * u) & (X[mid, 2] > p21[2])]
        if len(below):
            fold = below[np.argmin(X[below, 2])]
            boss = mid[(X[mid, 1] < X[fold, 1]) & (X[mid, 1] > p21[1])]
            if len(boss):
                self.put("2.10", boss[np.argmax(X[boss, 2])], "symmetry plane: the most forward midline skin between "
                         "the fold under the lip and 2.1")
        self.miss("2.10", "no midline skin between the fold under the lip and 2.1")

    # -- brows and cheeks -------------------------------------------------------------------------------

    def brow_group(self) -> None:
        X, u, skin = self.F, self.u, self.skin
        for s, sign, (inner, top, outer), ala, corner in (("Left", 1, ("4.1", "4.3", "4.5"), "9.1", "3.7"),
                                                          ("Right", -1, ("4.2", "4.4", "4.6"), "9.2", "3.12")):
            side = self.side_ids(skin, sign)
            side = side[X[side, 1] > self.eye_y()]
            d = self.motion("browDown" + s)
            if d is not None:
                self.put(top, self.near(self.peak(d, side)), f"browDown{s} motion peak")
            else:
                self.miss(top, f"no browDown{s} target to find the brow by")
            if self.has(ala):
                x = X[self.vertex(ala), 0]
                y = self.ridge_y(x)
                v = None if y is None else self.front(x, y)
                if v is not None:
                    self.put(inner, v, "the brow ridge above the alar crease")
                else:
                    self.miss(inner, "no brow ridge above the alar crease")
            else:
                self.miss(inner, f"needs {ala}")
            if self.has(top, corner):
                y = X[self.vertex(top), 1]
                x = self.temple_x(y - 0.1 * u, X[self.vertex(corner), 0], sign)
                y = None if x is None else self.ridge_y(x)
                v = None if y is None else self.front(x, y, 0.012 * u) or self.front(x, y)
                if v is not None:
                    self.put(outer, v, "the brow ridge where the forehead turns to the temple")
                else:
                    self.miss(outer, "no brow ridge where the forehead turns to the temple")
            else:
                self.miss(outer, f"needs {top} and {corner}")

    def ridge_y(self, x: float) -> float | None:
        """The height of the brow ridge in the column at ``x``: the most forward skin between the eye and the
        forehead (front-most depth per 1 mm of height, smoothed over 3 mm)."""
        X, u, ey = self.F, self.u, self.eye_y()
        col = self.skin[(np.abs(X[self.skin, 0] - x) < 0.025 * u) & (X[self.skin, 1] > ey + 0.13 * u)
                        & (X[self.skin, 1] < ey + 0.75 * u) & (X[self.skin, 2] > self.eye_z() - 0.7 * u)]
        if len(col) < 5:
            return None
        ys = np.arange(ey + 0.13 * u, ey + 0.75 * u, 0.017 * u)
        zs = np.array([X[col[np.abs(X[col, 1] - y) < 0.025 * u], 2].max(initial=-np.inf) for y in ys])
        return float(ys[np.argmax(zs)])

    def temple_x(self, y: float, x0: float, sign: int) -> float | None:
        """The first column beyond ``x0`` (outward) where the skin at height ``y`` turns 65 degrees from facing
        forward: where the forehead turns to the temple."""
        X, u = self.F, self.u
        row = self.skin[(np.abs(X[self.skin, 1] - y) < 0.04 * u) & (X[self.skin, 2] > self.eye_z() - 1.2 * u)]
        xs = x0 + sign * np.arange(0.0, 0.8 * u, 0.017 * u)
        angle = np.full(len(xs), np.nan)
        for i, x in enumerate(xs):
            c = row[np.abs(X[row, 0] - x) < 0.025 * u]
            if len(c):
                nrm = self.normals[c[np.argsort(X[c, 2])[-3:]]].mean(0)  # the front-most skin's facing
                angle[i] = np.degrees(np.arctan2(sign * nrm[0], nrm[2]))
        if np.isfinite(angle).sum() < 5:
            return None
        smooth = np.array([np.nanmedian(angle[max(0, i - 2):i + 3]) if np.isfinite(angle[max(0, i - 2):i + 3]).any()
                           else np.nan for i in range(len(angle))])
        k = np.flatnonzero(smooth > 65)
        return float(xs[k[0]]) if len(k) else None


    def cheek_group(self) -> None:
        X = self.F
        for bone, cheek, outer, low_lid, corner in (("5.3", "5.1", "3.7", "3.3", "8.3"),
                                                   ("5.4", "5.2", "3.12", "3.4", "8.4")):
            if not self.has(outer, low_lid, corner, "9.15"):
                for pid in (bone, cheek):
                    self.miss(pid, f"needs {outer}, {low_lid}, {corner} and 9.15")
                continue
            y_lid, y_nose = X[self.vertex(low_lid), 1], X[self.vertex("9.15"), 1]
            v = self.front(X[self.vertex(outer), 0], y_lid - 0.45 * (y_lid - y_nose))
            if v is not None:
                self.put(bone, v, f"the front-most skin below the outer eye corner, 45% of the way from {low_lid} "
                         "down to the nose's bottom")
            else:
                self.miss(bone, "no skin below the outer eye corner")
            pc, po = X[self.vertex(corner)], X[self.vertex(outer)]
            v = self.front(pc[0] + 0.5 * (po[0] - pc[0]), 0.5 * (pc[1] + y_nose))
            if v is not None:
                self.put(cheek, v, "the front-most skin halfway from the lip corner to the outer eye corner, level "
                         "between the lip corner and the nose's bottom")
            else:
                self.miss(cheek, "no skin between the lip corner and the outer eye corner")

    # -- tongue, spine, ears, skull ---------------------------------------------------------------------

    def tongue_group(self) -> None:
        X, u = self.F, self.u
        tongue = np.flatnonzero(self.part == "tongue")
        how = "the tongue part"
        if len(tongue) < 20:
            d = self.motion("tongueOut")
            if d is None:
                for pid in ("6.1", "6.2", "6.3", "6.4"):
                    self.miss(pid, "no tongue: no tongue part and no tongueOut target")
                return
            m = np.linalg.norm(d, axis=1)
            inside = np.ones(len(X), bool)
            inside[self.skin] = False
            for ids, _ in self.eyes.values():
                inside[ids] = False
            tongue = np.flatnonzero(inside & (m > 0.5 * m[inside].max()))
            how = "what tongueOut moves"
        for tol in (0.005, 0.01, 0.02):
            mids = tongue[np.abs(X[tongue, 0]) < tol * u]
            if len(mids) >= 5:
                break
        else:
            for pid in ("6.1", "6.2", "6.3", "6.4"):
                self.miss(pid, "the tongue does not cross the symmetry plane")
            return
        top_y = X[mids, 1].max()
        top = mids[X[mids, 1] >= top_y - 0.0035 * u]
        body = top[np.argsort(X[top, 2])[len(top) // 2]]
        self.put("6.2", body, f"{how}: its highest midline point")
        dorsum = mids[X[mids, 1] > top_y - 0.17 * u]
        self.put("6.1", dorsum[np.argmax(X[dorsum, 2])], f"{how}: its front-most midline point near the top")
        band = tongue[(np.abs(X[tongue, 2] - X[body, 2]) < 0.05 * u) & (X[tongue, 1] > X[body, 1] - 0.135 * u)]
        self.put("6.3", band[np.argmax(X[band, 0])], f"{how}: its left-most point level with 6.2")
        self.put("6.4", band[np.argmin(X[band, 0])], f"{how}: its right-most point level with 6.2")

    def spine_group(self) -> None:
        pivot = self.rig.pivot
        if pivot is None:
            self.miss("7.1", "no head bone to place the top of the spine by")
            return
        X = self.F
        p = (np.asarray(pivot, float) - self.origin) @ self.R.T
        body = np.ones(len(X), bool)
        for ids, _ in self.eyes.values():
            body[ids] = False
        for tol in (0.005, 0.01, 0.02):
            mids = np.flatnonzero(body & (np.abs(X[:, 0]) < tol * self.u))
            if len(mids):
                break
        v = mids[np.argmin(np.linalg.norm(X[mids] - p, axis=1))]
        self.put("7.1", v, f"the midline vertex nearest the head bone ({1000 * np.linalg.norm(X[v] - p):.0f} mm "
                 "from it)" if self.rig.units == "m" else "the midline vertex nearest the head bone")

    def ear_group(self) -> None:
        """Ears: on each side of the head, the skin that stands out of a smooth fit to the head's side."""
        from scipy.sparse import coo_matrix
        from scipy.sparse.csgraph import connected_components

        X, u, ey, ez = self.F, self.u, self.eye_y(), self.eye_z()
        for sign, (top, back, lobe) in ((1, ("10.1", "10.3", "10.5")), (-1, ("10.2", "10.4", "10.6"))):
            reg = self.skin[(sign * X[self.skin, 0] > 0.5 * u) & (X[self.skin, 1] > ey - 1.2 * u)
                            & (X[self.skin, 1] < ey + 0.6 * u) & (X[self.skin, 2] > ez - 2.6 * u)
                            & (X[self.skin, 2] < ez - 0.5 * u)]
            if len(reg) < 50:
                for pid in (top, back, lobe):
                    self.miss(pid, "no skin on the side of the head")
                continue
            Y, Z, W = (X[reg, 1] - ey) / u, (X[reg, 2] - ez) / u, sign * X[reg, 0] / u
            A = np.c_[np.ones_like(Y), Y, Z, Y * Y, Y * Z, Z * Z, Y ** 3, Z ** 3, Y * Y * Z, Y * Z * Z]
            keep = np.ones(len(reg), bool)
            for _ in range(8):
                coef = np.linalg.lstsq(A[keep], W[keep], rcond=None)[0]
                resid = W - A @ coef
                keep = resid < 0.03
            out = np.zeros(len(X), bool)
            out[reg[resid > 0.07]] = True
            tris = self.rig.faces[out[self.rig.faces].all(axis=1)]
            if len(tris) < 20:
                for pid in (top, back, lobe):
                    self.miss(pid, "nothing stands out of the side of the head (no ear)")
                continue
            e = np.r_[tris[:, [0, 1]], tris[:, [1, 2]]]
            n, lab = connected_components(coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(len(X),) * 2),
                                          directed=False)
            sizes = np.bincount(lab[tris[:, 0]], minlength=n)
            ear = np.unique(tris[lab[tris[:, 0]] == np.argmax(sizes)])
            how = "the ear: the skin standing out of a smooth fit to the side of the head"
            self.put(top, ear[np.argmax(X[ear, 1])], how + ", its highest point")
            self.put(back, ear[np.argmin(X[ear, 2])], how + ", its rearmost point")
            self.miss(lobe, "an ear lobe joins the head: it does not stand out of it")
        for pid in ("10.7", "10.8", "10.9", "10.10"):
            self.miss(pid, "where the ear meets the head is not measured")

    def skull_group(self) -> None:
        X, skin, mid = self.F, self.skin, self.mid
        top = skin[np.argmax(X[skin, 1])]
        self.put("11.4", top, "the highest skin")
        hair = np.flatnonzero(self.part == "hair")
        hair = hair[np.hypot(X[hair, 0] - X[top, 0], X[hair, 2] - X[top, 2]) < 0.05 * self.u] if len(hair) else hair
        if len(hair) and X[hair, 1].max() > X[top, 1]:
            self.put("11.5", hair[np.argmax(X[hair, 1])], "the hair's top over 11.4")
        else:
            self.put("11.5", top, "= 11.4: no hair over the top of the skull")
        back = mid[X[mid, 1] > self.eye_y() - 0.3 * self.u]
        if len(back):
            self.put("11.6", back[np.argmin(X[back, 2])], "symmetry plane: the rearmost midline skin above the ears")
        else:
            self.miss("11.6", "no midline skin at the back of the head")
        for pid in ("11.1", "11.2", "11.3"):
            self.miss(pid, "the hairline is not in the geometry (no hair part meets the forehead)")


    def teeth_group(self) -> None:
        """The central incisors' biting edges (the teeth part; jawOpen tells the upper from the lower)."""
        X, u = self.F, self.u
        teeth = np.flatnonzero(self.part == "teeth")
        if len(teeth) < 20 or not hasattr(self, "jaw"):
            for pid in ("9.8", "9.9", "9.10", "9.11"):
                self.miss(pid, "no teeth part (or no jawOpen to tell the upper from the lower teeth)")
            return
        front = teeth[(np.abs(X[teeth, 0]) < 0.05 * u) & (self.normals[teeth, 2] > 0.5)]
        for edge, gumline, lower in (("9.10", "9.8", False), ("9.11", "9.9", True)):
            lab = front[(self.jaw[front] >= 0.5) == lower]
            if not len(lab):
                self.miss(edge, "no front face of the incisors")
                self.miss(gumline, "no front face of the incisors")
                continue
            lab = lab[np.argsort(X[lab, 1])[::-1 if lower else 1]]  # from the biting edge toward the root
            which = "lower" if lower else "upper"
            self.put(edge, lab[0], f"the teeth part: the biting edge of the {which} central incisors")
            self.miss(gumline, "the gum line: where the gums cover the teeth is not measured")

    # -- the search -------------------------------------------------------------------------------------

    STEPS = (  # (method, the FPs it places): in order, as later steps measure from earlier FPs
        ("eye_group", ("3.5", "3.6", "3.1", "3.2", "3.3", "3.4", "3.7", "3.8", "3.9", "3.10", "3.11", "3.12",
                       "3.13", "3.14")),
        ("lip_group", ("2.2", "2.3")),
        ("lip_corners", ("2.4", "2.5", "8.3", "8.4")),
        ("inner_contour", ("2.6", "2.7", "2.8", "2.9")),
        ("outer_contour", ("8.1", "8.2", "8.5", "8.6", "8.7", "8.8", "8.9", "8.10")),
        ("nose_group", ("9.1", "9.2", "9.3", "9.4", "9.5", "9.6", "9.7", "9.12", "9.13", "9.14", "9.15")),
        ("chin_group", ("2.1", "2.10", "2.11", "2.12", "2.13", "2.14")),
        ("brow_group", ("4.1", "4.2", "4.3", "4.4", "4.5", "4.6")),
        ("cheek_group", ("5.1", "5.2", "5.3", "5.4")),
        ("tongue_group", ("6.1", "6.2", "6.3", "6.4")),
        ("spine_group", ("7.1",)),
        ("ear_group", ("10.1", "10.2", "10.3", "10.4", "10.5", "10.6", "10.7", "10.8", "10.9", "10.10")),
        ("skull_group", ("11.1", "11.2", "11.3", "11.4", "11.5", "11.6")),
        ("teeth_group", ("9.8", "9.9", "9.10", "9.11")),
    )

    def run(self, landmarks: Landmarks | None) -> None:
        self.frame()
        self.landmarks = landmarks
        for step, ids in self.STEPS:
            getattr(self, step)()
            for pid in ids:  # what a step could not place, the landmarks may
                if not self.has(pid):
                    self.from_landmarks(pid)
                    self.miss(pid, "not found")
        if self.landmarks is not None:
            for pid in list(self.fp):
                lm = self.landmark_map().get(pid)
                if lm is not None and not self.how[pid].startswith(LANDMARK_HOW):
                    d = float(np.linalg.norm(self.P[lm] - self.P[self.fp[pid]]))
                    self.how[pid] += f"; FaceMesh {1000 * d:.1f} mm away" if self.rig.units == "m" else \
                        f"; FaceMesh {d:.3g} {self.rig.units} away"

    def landmark_map(self) -> dict[str, int]:
        """The landmark model's FPs (asked once, when first needed)."""
        if not hasattr(self, "_landmark_fps"):
            lm = self.landmarks
            self._landmark_fps = dict((lm(self.rig) if callable(lm) else lm) or {}) if lm is not None else {}
        return self._landmark_fps

    def from_landmarks(self, pid: str) -> None:
        if self.landmarks is None or pid in self.anchors:
            return
        v = self.landmark_map().get(pid)
        if v is not None:
            why = self.missing.get(pid)
            self.put(pid, v, LANDMARK_HOW + (f" ({why})" if why else ""))


def find_fps(rig: Rig, *, skip=frozenset(), landmarks: Landmarks | None = None) -> FpResult:
    """Place the MPEG-4 FPs on ``rig`` (see the module docstring): its ``fp`` entries are kept as they are and
    measured from; ``skip``: FDP ids not to report; ``landmarks``: FPs of a landmark model (a mapping FDP id ->
    vertex, or a callable of the rig giving one, called once), which place what the rest cannot and cross-check
    the rest (the distance in ``how``). Raises :class:`BankError` when the rig is nothing like a face."""
    f = _Finder(rig, rig.fp)
    f.check_face_like(landmarks)
    f.run(landmarks)
    keep = [p for p in FP_IDS if p not in skip and p not in rig.fp]
    return FpResult({p: f.fp[p] for p in keep if p in f.fp}, {p: f.how[p] for p in keep if p in f.fp},
                    {p: f.missing.get(p, "not found") for p in keep if p not in f.fp}, f.frame_note)
