#!/usr/bin/env python
"""Regenerate ``fapstream/data/ict_fp.yaml``: the MPEG-4 FP map of the ICT-FaceKit topology.

Usage: ``python scripts/make_ict_fp_map.py [ICT_FOLDER] [-o OUT.yaml]`` (default folder
``../shared/facebanks/ict-facekit``, default output the package data file).

Every FDP point (all 84) is derived from ICT's 68 Multi-PIE landmark vertices (``vertex_indices.json``,
``idx_to_landmark_verts``), ICT's extended jawline (README) or the neutral geometry (eyeball, tongue,
teeth, ear and face-area vertex ranges of the README), with the rule written next to each point in the
YAML. Sides are the face's own (left = +x); every landmark's side is checked by its x, and every left
point is checked to be the mirror image of its right twin (ICT is symmetric to 0.03 cm).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from fapstream.face.fpcheck import check_fp_map  # noqa: E402
from fapstream.importers import ict  # noqa: E402
from fapstream.mpeg4.fapu import fapu_from_points  # noqa: E402
from fapstream.mpeg4.fdp import FP_IDS, feature_point  # noqa: E402
from fapstream.util.geometry import vertex_normals  # noqa: E402

# README_ICT-FaceKit.md, "Left/Right extended jawline" (left: chin -> ear, right: ear -> chin)
JAWLINE = {
    "L": [3041, 3661, 3042, 4390, 3880, 3022, 3085, 2484, 4102, 4036, 3061, 2253, 3466, 3490, 3493, 3496, 3498],
    "R": [1280, 1278, 1275, 1272, 1248, 12, 820, 1834, 1902, 243, 844, 781, 1673, 2199, 801, 1447, 800],
}
# README "Teeth Details": central incisors (vertex ranges, inclusive)
UPPER_INCISORS = [(18067, 18142), (18143, 18218)]
LOWER_INCISORS = [(20263, 20348), (20349, 20434)]
MID = 0.02  # cm: ICT's midline vertices have x = 0 exactly

# Multi-PIE 68-point markup (0-indexed), sides as the face's own: (left landmark, right landmark)
PAIRS = {
    "jaw_chin_corner": (9, 7), "brow_inner": (22, 21), "brow_outer": (26, 17), "eye_outer": (45, 36),
    "eye_inner": (42, 39), "nose_alar": (35, 31), "nose_bottom": (34, 32), "lip_corner": (54, 48),
    "bow_peak": (52, 50), "inner_corner": (64, 60), "inner_upper": (63, 61), "inner_lower": (65, 67),
}
BROW = {"L": [22, 23, 24, 25, 26], "R": [21, 20, 19, 18, 17]}
OUTER_UPPER = {"L": [54, 53, 52, 51], "R": [48, 49, 50, 51]}
OUTER_LOWER = {"L": [54, 55, 56, 57], "R": [48, 59, 58, 57]}


class Deriver:
    """Holds the neutral mesh and helpers; each ``fp_*`` method adds points with their reasons."""

    def __init__(self, folder: Path):
        self.meshes = ict.load_ict_meshes(folder)
        self.N = self.meshes.neutral.vertices  # (V, 3)
        with open(folder / "vertex_indices.json", encoding="utf-8") as fh:
            self.lm = json.load(fh)["idx_to_landmark_verts"]  # 68 vertex ids
        geo = ict.geometry_of(self.meshes.neutral.face_poly)
        faces = self.meshes.neutral.faces
        self.face_tris = faces[geo == list(ict.GEOMETRIES).index("face")]
        self.face_ids = np.arange(ict.FACE_AREA[0], ict.FACE_AREA[1] + 1)
        self.normals = vertex_normals(self.N, faces)  # (V, 3)
        self.fp: dict[str, int] = {}
        self.why: dict[str, str] = {}
        for name, (left, right) in PAIRS.items():  # ICT's landmark sides, checked rather than assumed
            assert self.N[self.lm[left], 0] > 0 > self.N[self.lm[right], 0], name

    def put(self, pid: str, v: int, why: str) -> None:
        """Map FDP point ``pid`` to vertex ``v``, with the reason written into the YAML."""
        assert pid in FP_IDS and pid not in self.fp, pid
        self.fp[pid] = int(v)
        self.why[pid] = why

    def lmv(self, i: int) -> int:
        """Vertex id of Multi-PIE landmark ``i`` (0-indexed)."""
        return int(self.lm[i])

    def P(self, pid: str) -> np.ndarray:
        """(3,) neutral position of an already mapped FP."""
        return self.N[self.fp[pid]]

    def midline(self, ids: np.ndarray | None = None) -> np.ndarray:
        """The face-area vertices (or ``ids``) on the midline x = 0."""
        ids = self.face_ids if ids is None else ids
        return ids[np.abs(self.N[ids, 0]) < MID]

    def front_vertex(self, x: float, y: float, radius: float = 0.25) -> int:
        """The front-most face vertex within ``radius`` of (x, y) seen from the front."""
        ids = self.face_ids
        d = np.hypot(self.N[ids, 0] - x, self.N[ids, 1] - y)
        near = ids[d < radius]
        return int(near[np.argmax(self.N[near, 2])])

    def nearest(self, p: np.ndarray, ids: np.ndarray) -> int:
        """The vertex of ``ids`` nearest the point ``p`` (3,)."""
        return int(ids[np.argmin(np.linalg.norm(self.N[ids] - p, axis=1))])

    def arc_midpoint(self, lms: list[int]) -> np.ndarray:
        """Point at half the arc length of the polyline through landmarks ``lms``."""
        pts = self.N[[self.lm[i] for i in lms]]
        seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
        half = seg.sum() / 2
        k = int(np.searchsorted(np.cumsum(seg), half))
        before = np.cumsum(seg)[k] - seg[k]
        return pts[k] + (half - before) / seg[k] * (pts[k + 1] - pts[k])

    # ----- the groups ---------------------------------------------------------------------------------

    def group8(self) -> None:
        """Outer lip contour."""
        lm = self.lmv
        self.put("8.1", lm(51), "Multi-PIE 51: middle of the outer upper lip")
        self.put("8.2", lm(57), "Multi-PIE 57: middle of the outer lower lip")
        self.put("8.3", lm(54), "Multi-PIE 54: left outer lip corner")
        self.put("8.4", lm(48), "Multi-PIE 48: right outer lip corner")
        self.put("8.10", lm(52), "Multi-PIE 52: left Cupid's bow peak")
        self.put("8.9", lm(50), "Multi-PIE 50: right Cupid's bow peak")
        for pid, _side, lms in (("8.5", "L", OUTER_UPPER["L"]), ("8.6", "R", OUTER_UPPER["R"]),
                               ("8.7", "L", OUTER_LOWER["L"]), ("8.8", "R", OUTER_LOWER["R"])):
            v = self.nearest(self.arc_midpoint(lms), self.face_ids)
            self.put(pid, v, f"face vertex nearest the half-arc-length point of the landmark contour "
                             f"{'-'.join(map(str, lms))} (corner to middle)")

    def group2(self) -> None:
        """Inner lips, chin and jaw."""
        lm = self.lmv
        self.put("2.2", lm(62), "Multi-PIE 62: middle of the inner upper lip")
        self.put("2.3", lm(66), "Multi-PIE 66: middle of the inner lower lip")
        self.put("2.4", lm(64), "Multi-PIE 64: left inner lip corner")
        self.put("2.5", lm(60), "Multi-PIE 60: right inner lip corner")
        self.put("2.6", lm(63), "Multi-PIE 63: inner upper lip between 2.2 and 2.4 (left)")
        self.put("2.7", lm(61), "Multi-PIE 61: inner upper lip between 2.2 and 2.5 (right)")
        self.put("2.8", lm(65), "Multi-PIE 65: inner lower lip between 2.3 and 2.4 (left)")
        self.put("2.9", lm(67), "Multi-PIE 67: inner lower lip between 2.3 and 2.5 (right)")
        mids = self.midline()
        chin = mids[(self.N[mids, 1] < self.P("8.2")[1] - 1.0) & (self.N[mids, 2] > self.P("8.2")[2] - 4.0)]
        # gnathion: the chin's most anterior-inferior point (furthest along (0, -1, 1))
        g = int(chin[np.argmax(self.N[chin, 2] - self.N[chin, 1])])
        note = " (= Multi-PIE 8)" if g == lm(8) else f" (Multi-PIE 8 is vertex {lm(8)})"
        self.put("2.1", g, "midline face vertex furthest along (0,-1,1) below the lower lip: the chin's "
                           "anterior-inferior point" + note)
        y82 = self.P("8.2")[1]
        below_lip = mids[(self.N[mids, 1] < y82) & (self.N[mids, 1] > y82 - 1.5) & (self.N[mids, 2] > self.P("2.1")[2])]
        fold = below_lip[np.argmin(self.N[below_lip, 2])]  # labiomental fold: within 1.5 cm below the lower lip
        boss = mids[(self.N[mids, 1] < self.N[fold, 1]) & (self.N[mids, 1] > self.P("2.1")[1])]
        self.put("2.10", int(boss[np.argmax(self.N[boss, 2])]),
                 "midline face vertex furthest forward between the labiomental fold and 2.1 (pogonion)")
        self.put("2.11", lm(9), "Multi-PIE 9: left chin corner (jaw landmark beside the menton)")
        self.put("2.12", lm(7), "Multi-PIE 7: right chin corner")
        for pid, side in (("2.13", "L"), ("2.14", "R")):
            jl = JAWLINE[side]
            P = self.N[jl][:, [2, 1]]  # the jawline seen from the side (z, y)
            a, b = P[0], P[-1]
            n = np.array([b[1] - a[1], a[0] - b[0]]) / np.linalg.norm(b - a)
            k = int(np.argmax(np.abs((P - a) @ n)))
            self.put(pid, jl[k], f"ICT {'left' if side == 'L' else 'right'} extended jawline point #{k}: the one "
                                 "furthest from the chord joining its two ends in the side view (the jaw angle)")

    def group3(self) -> None:
        """Eyes: pupils, lid margins, lid creases, corners."""
        lm = self.lmv
        for side, (pupil, up, low, up_out, low_out) in {
            "L": ("3.5", "3.1", "3.3", "3.13", "3.9"), "R": ("3.6", "3.2", "3.4", "3.14", "3.10"),
        }.items():
            pv = ict.pupil_vertex(self.N, side)
            self.put(pupil, pv, "cornea vertex on the axis of the iris disk (the pupil is a hole in the iris; "
                                "this is its centre as seen through the cornea)")
            p = self.N[pv]
            ids = self.face_ids
            col = ids[(np.abs(self.N[ids, 0] - p[0]) < 0.12) & (self.N[ids, 2] > p[2] - 1.0)]
            above = col[(self.N[col, 1] > p[1]) & (self.N[col, 1] < p[1] + 1.5)]
            below = col[(self.N[col, 1] < p[1]) & (self.N[col, 1] > p[1] - 1.5)]
            vu = int(above[np.argmin(self.N[above, 1])])
            vl = int(below[np.argmax(self.N[below, 1])])
            self.put(up, vu, "upper lid margin above the pupil: lowest face vertex above 3.5/3.6 within 1.2 mm of "
                             "its x")
            self.put(low, vl, "lower lid margin below the pupil: highest face vertex below 3.5/3.6 within 1.2 mm of "
                              "its x")
            front = col[self.normals[col, 2] > 0.3]  # the outside of the lids, not their inner surfaces
            yu, yl = self.N[vu, 1], self.N[vl, 1]
            crease = front[(self.N[front, 1] > yu + 0.15) & (self.N[front, 1] < yu + 1.2)]
            self.put(up_out, int(crease[np.argmin(self.N[crease, 2])]),
                     "upper lid crease above 3.1/3.2: deepest front-facing vertex 1.5-12 mm above the lid margin")
            trough = front[(self.N[front, 1] < yl - 0.15) & (self.N[front, 1] > yl - 1.0)]
            self.put(low_out, int(trough[np.argmin(self.N[trough, 2])]),
                     "lower lid / cheek junction below 3.3/3.4: deepest front-facing vertex 1.5-10 mm below the margin")
        self.put("3.7", lm(45), "Multi-PIE 45: outer corner of the left eye")
        self.put("3.11", lm(42), "Multi-PIE 42: inner corner of the left eye")
        self.put("3.12", lm(36), "Multi-PIE 36: outer corner of the right eye")
        self.put("3.8", lm(39), "Multi-PIE 39: inner corner of the right eye")

    def group4(self) -> None:
        """Eyebrows."""
        lm = self.lmv
        self.put("4.1", lm(22), "Multi-PIE 22: inner end of the left brow")
        self.put("4.2", lm(21), "Multi-PIE 21: inner end of the right brow")
        for pid, side in (("4.3", "L"), ("4.4", "R")):
            best = max(BROW[side], key=lambda i: self.N[self.lm[i], 1])
            self.put(pid, lm(best), f"Multi-PIE {best}: highest of the {'left' if side == 'L' else 'right'} "
                                    f"brow landmarks {BROW[side]}")
        self.put("4.5", lm(26), "Multi-PIE 26: outer end of the left brow")
        self.put("4.6", lm(17), "Multi-PIE 17: outer end of the right brow")

    def group5(self) -> None:
        """Cheeks (proportional estimates: the mesh has no marks there)."""
        for _side, _s, bone, cheek, outer, low_lid, corner in (
            ("L", 1, "5.3", "5.1", "3.7", "3.3", "8.3"), ("R", -1, "5.4", "5.2", "3.12", "3.4", "8.4"),
        ):
            y_lid, y_nose = self.P(low_lid)[1], self.P("9.15")[1]
            v = self.front_vertex(self.P(outer)[0], y_lid - 0.45 * (y_lid - y_nose))
            self.put(bone, v, "cheek bone: front-most face vertex below the outer eye corner, 45% of the way "
                              "from the lower lid margin down to the nose bottom (9.15)")
            x = self.P(corner)[0] + 0.5 * (self.P(outer)[0] - self.P(corner)[0])
            v = self.front_vertex(x, 0.5 * (self.P(corner)[1] + y_nose))
            self.put(cheek, v, "cheek centre: front-most face vertex halfway (in x) from the lip corner to the outer "
                               "eye corner, at mid height between the lip corner and the nose bottom")

    def group6(self) -> None:
        """Tongue."""
        tongue = ict.tongue_vertices(self.N, self.meshes.shapes)
        mids = tongue[np.abs(self.N[tongue, 0]) < MID]
        top_y = self.N[mids, 1].max()
        top = mids[self.N[mids, 1] >= top_y - 0.02]
        body = int(top[np.argsort(self.N[top, 2])[len(top) // 2]])
        self.put("6.2", body, "highest midline tongue vertex (the middle one along z if several): the tongue body "
                              "(tongue = jaw-borne gum/tongue vertices > 4.5 mm from the teeth)")
        dorsum = mids[self.N[mids, 1] > top_y - 1.0]  # the upper surface, not the floor of the mouth
        self.put("6.1", int(dorsum[np.argmax(self.N[dorsum, 2])]),
                 "front-most midline tongue vertex within 1 cm below the dorsum top: the tongue tip")
        zb, yb = self.N[body, 2], self.N[body, 1]
        band = tongue[(np.abs(self.N[tongue, 2] - zb) < 0.3) & (self.N[tongue, 1] > yb - 0.8)]
        self.put("6.3", int(band[np.argmax(self.N[band, 0])]), "left-most (+x) tongue vertex level with 6.2 "
                                                                "(within 3 mm in z, 8 mm below its top)")
        self.put("6.4", int(band[np.argmin(self.N[band, 0])]), "right-most (-x) tongue vertex level with 6.2")

    def group7(self) -> None:
        """Top of the spine."""
        pivot = ict.estimate_pivot(self.N)
        keep = np.ones(len(self.N), bool)
        for g in ict.EXCLUDED_GEOMETRIES:
            keep[ict.GEOMETRIES[g][0]:ict.GEOMETRIES[g][1] + 1] = False
        ids = np.where(keep & (np.abs(self.N[:, 0]) < MID))[0]
        v = self.nearest(pivot, ids)
        self.put("7.1", v, f"midline vertex nearest the estimated top of the spine {np.round(pivot, 2).tolist()} "
                           f"(2 cm below, 0.8 cm behind the ear canals; Rig.pivot holds the point itself; "
                           f"this vertex is {np.linalg.norm(self.N[v] - pivot):.2f} cm from it)")

    def group9(self) -> None:
        """Nose and teeth."""
        lm = self.lmv
        ids = self.face_ids
        self.put("9.3", int(ids[np.argmax(self.N[ids, 2])]), "front-most face vertex (nose tip)")
        mids = self.midline()
        y81, y93 = self.P("8.1")[1], self.P("9.3")[1]
        sub = mids[(self.N[mids, 1] > y81) & (self.N[mids, 1] < y93)]
        self.put("9.15", int(sub[np.argmin(self.N[sub, 2])]),
                 f"subnasale: deepest midline vertex between 8.1 and 9.3 (Multi-PIE 33, vertex {lm(33)}, "
                 "is higher up the columella)")
        self.put("9.1", lm(35), "Multi-PIE 35: left nostril (alar base) border")
        self.put("9.2", lm(31), "Multi-PIE 31: right nostril (alar base) border")
        self.put("9.5", lm(34), "Multi-PIE 34: bottom left edge of the nose")
        self.put("9.4", lm(32), "Multi-PIE 32: bottom right edge of the nose")
        brows = 0.5 * (self.P("4.1")[1] + self.P("4.2")[1])
        bridge = mids[(self.N[mids, 1] < brows) & (self.N[mids, 1] > y93)]
        nasion = bridge[np.argmin(self.N[bridge, 2])]
        yn = self.N[nasion, 1]
        y12 = 0.5 * (yn + y93)
        dorsum = mids[self.N[mids, 2] > self.P("9.15")[2]]  # the nose's front, not the philtrum below
        v12 = dorsum[np.argmin(np.abs(self.N[dorsum, 1] - y12))]
        self.put("9.12", int(v12), "midline front vertex halfway in height between the nasion (deepest midline "
                                   "point between the brows and the tip) and the nose tip: end of the nose bone")
        for pid, _s, canthus in (("9.7", 1, "3.11"), ("9.6", -1, "3.8")):
            self.put(pid, self.front_vertex(0.5 * self.P(canthus)[0], yn),
                     "front-most vertex at the nasion height, halfway from the midline to the inner eye corner")
        for pid, _s, alar in (("9.13", 1, "9.1"), ("9.14", -1, "9.2")):
            self.put(pid, self.front_vertex(0.5 * self.P(alar)[0], self.N[v12, 1]),
                     "front-most vertex at the height of 9.12, halfway from the midline to the nostril border")
        self._teeth()

    def _visible(self, ids: np.ndarray) -> np.ndarray:
        """(len(ids),) bool: no gum or mouth-socket triangle lies in front (+z) of the vertex."""
        lo, hi = ict.GEOMETRIES["mouth_socket"][2], ict.GEOMETRIES["gums_tongue"][3]
        poly = self.meshes.neutral.face_poly
        A = self.N[self.meshes.neutral.faces[(poly >= lo) & (poly <= hi)]]  # (K, 3, 3)
        out = []
        for p in self.N[ids]:
            e1, e2, q = A[:, 1, :2] - A[:, 0, :2], A[:, 2, :2] - A[:, 0, :2], p[:2] - A[:, 0, :2]
            det = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
            det = np.where(det == 0, 1e-12, det)
            u = (q[:, 0] * e2[:, 1] - q[:, 1] * e2[:, 0]) / det
            w = (e1[:, 0] * q[:, 1] - e1[:, 1] * q[:, 0]) / det
            z = A[:, 0, 2] + u * (A[:, 1, 2] - A[:, 0, 2]) + w * (A[:, 2, 2] - A[:, 0, 2])
            out.append(not ((u >= 0) & (w >= 0) & (u + w <= 1) & (z > p[2] + 1e-4)).any())
        return np.array(out)

    def _teeth(self) -> None:
        """9.8-9.11 on the labial (front) face of the central incisors near the midline.

        ICT's teeth include their roots inside the gums, so 'top of the upper teeth' is the gum line: the
        top of the run of labial vertices, counted from the biting edge, that no gum lies in front of.
        """
        for (edge, gumline), rngs, up in ((("9.10", "9.8"), UPPER_INCISORS, True),
                                          (("9.11", "9.9"), LOWER_INCISORS, False)):
            teeth = np.concatenate([np.arange(a, b + 1) for a, b in rngs])
            lab = teeth[(np.abs(self.N[teeth, 0]) < 0.3) & (self.normals[teeth, 2] > 0.5)]
            lab = lab[np.argsort(self.N[lab, 1])[:: 1 if up else -1]]  # from the biting edge toward the root
            vis = self._visible(lab)
            run = int(np.argmin(vis)) if not vis.all() else len(vis)
            which = "upper" if up else "lower"
            self.put(edge, int(lab[0]), f"biting edge of the {which} central incisors: extreme-y labial incisor "
                                        "vertex within 3 mm of the midline (README teeth #7/#8, #23/#24)")
            self.put(gumline, int(lab[run - 1]), f"gum line of the {which} central incisors: last labial vertex, "
                                                 "going from the biting edge toward the root, with no gum in front")

    def _ear_ring(self, side: str) -> np.ndarray:
        a, b = ict.EARS[side]
        F = self.face_tris[((self.face_tris >= a) & (self.face_tris <= b)).all(axis=1)]
        e = np.sort(np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1)
        u, c = np.unique(e, axis=0, return_counts=True)
        return np.unique(u[c == 1])

    def group10(self) -> None:
        """Ears."""
        for side, _s, (top, back, lobe, lobe_face, upper_face) in (
            ("L", 1, ("10.1", "10.3", "10.5", "10.7", "10.9")), ("R", -1, ("10.2", "10.4", "10.6", "10.8", "10.10")),
        ):
            ids = np.arange(ict.EARS[side][0], ict.EARS[side][1] + 1)
            ring = self._ear_ring(side)
            P = self.N
            self.put(top, int(ids[np.argmax(P[ids, 1])]), "highest auricle vertex (auricle = ICT vertex run "
                                                          f"{ict.EARS[side][0]}-{ict.EARS[side][1]})")
            self.put(back, int(ids[np.argmin(P[ids, 2])]), "rearmost auricle vertex")
            self.put(lobe_face, int(ring[np.argmin(P[ring, 1])]),
                     "lowest vertex of the auricle's attachment line (boundary of the auricle run)")
            free = np.setdiff1d(ids, ring)
            self.put(lobe, int(free[np.argmin(P[free, 1])]),
                     "lowest auricle vertex off the attachment line (ICT's lobe is attached, so 10.5/10.7 are close)")
            self.put(upper_face, int(ring[np.argmax(P[ring, 1] + P[ring, 2])]),
                     "upper-front corner of the attachment line (furthest along (0,1,1)): the helix root")

    def group11(self) -> None:
        """Hairline and skull."""
        loops = _boundary_loops(self.face_tris)
        outer = max(loops, key=len)  # the face area's outer edge (eye and mouth openings are small loops)
        P = self.N
        top = outer[np.abs(P[outer, 0]) < MID]
        v = int(top[np.argmax(P[top, 1])])
        self.put("11.1", v, "ICT has no hair: the top midline vertex of the face-area (scan) boundary, "
                            f"{P[v, 1] - 0.5 * (self.P('4.1')[1] + self.P('4.2')[1]):.1f} cm above the inner brows, "
                            "taken as the hairline")
        y_top = P[v, 1]
        for pid, brow in (("11.3", "4.5"), ("11.2", "4.6")):
            x, y_brow = self.P(brow)[0], self.P(brow)[1]
            self.put(pid, self.front_vertex(x, y_top - 0.3 * (y_top - y_brow)),
                     "temple end of the hairline: front-most vertex above the outer brow end, 30% of the way down "
                     "from 11.1's height to the brow (an estimate: ICT has no hair)")
        skull = np.arange(0, ict.GEOMETRIES["head_neck"][1] + 1)
        v = int(skull[np.argmax(P[skull, 1])])
        self.put("11.4", v, "highest skin vertex (top of the skull)")
        self.put("11.5", v, "= 11.4: the ICT head has no hair, so zero hair thickness")
        mids = skull[(np.abs(P[skull, 0]) < MID) & (P[skull, 1] > ict.ear_canal(P, "L")[1])]
        self.put("11.6", int(mids[np.argmin(P[mids, 2])]), "rearmost midline skin vertex above the ear canals "
                                                           "(back of the skull)")

    def derive(self) -> dict[str, int]:
        """Map all 84 points (groups in dependency order) and check left/right mirror pairs."""
        for g in (self.group8, self.group2, self.group3, self.group4, self.group9, self.group5, self.group6,
                  self.group7, self.group10, self.group11):
            g()
        self._check_mirror()
        return self.fp

    def _check_mirror(self) -> None:
        from fapstream.mpeg4.fdp import mirror

        for pid in self.fp:
            if feature_point(pid).side == "L":
                q = mirror(pid)
                d = np.linalg.norm(self.P(pid) * [-1, 1, 1] - self.P(q))
                assert d < 0.05, f"{pid}/{q} are not mirror images ({d:.3f} cm)"


def _boundary_loops(F: np.ndarray) -> list[np.ndarray]:
    e = np.sort(np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1)
    u, c = np.unique(e, axis=0, return_counts=True)
    adj: dict[int, list[int]] = {}
    for a, b in u[c == 1]:
        adj.setdefault(int(a), []).append(int(b))
        adj.setdefault(int(b), []).append(int(a))
    seen, loops = set(), []
    for s in adj:
        if s in seen:
            continue
        loop, prev, cur = [s], None, s
        seen.add(s)
        while True:
            nxt = [n for n in adj[cur] if n != prev and n not in seen]
            if not nxt:
                break
            prev, cur = cur, nxt[0]
            loop.append(cur)
            seen.add(cur)
        loops.append(np.array(loop))
    return loops


def _sort_key(pid: str) -> tuple[int, int]:
    g, i = pid.split(".")
    return int(g), int(i)


def render_yaml(fp: dict[str, int], why: dict[str, str], N: np.ndarray) -> str:
    """The YAML text: header, then one ``"id": vertex  # reason`` line per point."""
    fapu = fapu_from_points({k: N[v] for k, v in fp.items()})
    lines = [
        "# MPEG-4 FDP feature points on the ICT-FaceKit topology (ICT Face Model Light, generic_neutral_mesh.obj:",
        "# 26,719 vertices in the OBJ's v-line order, 0-based). Generated by scripts/make_ict_fp_map.py from ICT's",
        "# 68 Multi-PIE landmark vertices (vertex_indices.json idx_to_landmark_verts, 0-indexed markup), its",
        "# extended jawline and the neutral geometry; do not edit by hand, change the script and rerun it.",
        "# Left/right are the face's own (left = +x). Ids are quoted text: 2.1 and 2.10 differ.",
        "# FAPU measured from these points (cm): " + ", ".join(f"{k} {v:.3f}" for k, v in fapu.as_dict().items()),
        "vertices: 26719",
        "fp:",
    ]
    for pid in sorted(fp, key=_sort_key):
        lines.append(f'  "{pid}": {fp[pid]:<6d} # {feature_point(pid).description}: {why[pid]}')
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    """Derive the map, write the YAML, print the check result; exit status 1 if the checks fail."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("folder", nargs="?", default=str(ROOT.parent / "shared" / "facebanks" / "ict-facekit"))
    ap.add_argument("-o", "--out", default=str(ROOT / "fapstream" / "data" / "ict_fp.yaml"))
    args = ap.parse_args(argv)
    d = Deriver(Path(args.folder))
    fp = d.derive()
    problems = check_fp_map({k: d.N[v] for k, v in fp.items()})
    text = render_yaml(fp, d.why, d.N)
    Path(args.out).write_text(text, encoding="utf-8")
    print(f"wrote {len(fp)} feature points to {args.out}")
    print("check_fp_map:", problems or "no problems")
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
