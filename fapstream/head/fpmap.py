"""The built-in head's feature-point map: each MPEG-4 FDP point picked by what it means.

Points on structures the generator builds explicitly come from those structures (lid rims, lip rings,
brow outlines, eyeball poles, teeth, tongue, ears, hairline); the rest are found geometrically on the
skin (the nose tip is the front-most midline point, the chin bottom the lowest, ...). Right-side
points are the mirror images of the left ones.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from .geometry import HAIR_AXIS_Z, MOUTH_W, N_EYE, N_MOUTH, PART_LIST, HeadGeometry, cast_front
from .sdf import raycast, skin_sdf

# left point -> right point (the map is built for the left and mirrored)
_PAIRS = {"2.4": "2.5", "2.6": "2.7", "2.8": "2.9", "2.11": "2.12", "2.13": "2.14", "3.1": "3.2", "3.3": "3.4",
          "3.5": "3.6", "3.7": "3.12", "3.11": "3.8", "3.9": "3.10", "3.13": "3.14", "4.1": "4.2", "4.3": "4.4",
          "4.5": "4.6", "5.1": "5.2", "5.3": "5.4", "6.3": "6.4", "8.3": "8.4", "8.5": "8.6", "8.7": "8.8",
          "8.10": "8.9", "9.1": "9.2", "9.5": "9.4", "9.7": "9.6", "9.13": "9.14", "10.1": "10.2", "10.3": "10.4",
          "10.5": "10.6", "10.7": "10.8", "10.9": "10.10", "11.3": "11.2"}


def _vertex_parts(geo: HeadGeometry) -> np.ndarray:
    out = np.full(len(geo.V), -1, np.int16)
    out[geo.F[::-1].ravel()] = np.repeat(geo.part[::-1], 3)
    return out


def feature_points(geo: HeadGeometry) -> dict[str, int]:
    """FDP id -> vertex index for every FP the head has."""
    V = geo.V
    vp = _vertex_parts(geo)
    skin_like = np.isin(vp, [PART_LIST.index(p) for p in ("skin", "lips", "brows")])
    reg = np.zeros(len(V), bool)
    reg[geo.groups["regular"]] = True
    surf = np.nonzero(skin_like & reg)[0]
    tree = cKDTree(V[surf])
    mid = surf[V[surf, 0] == 0.0]

    def near(p):
        """The skin vertex nearest to point p (3,)."""
        return int(surf[tree.query(np.asarray(p, float))[1]])

    fp: dict[str, int] = {}
    # eyes (left): rim, lid folds, corners, pupil
    e = geo.eye["L"]
    rim = e["rim"]
    sh = geo.eye_shape
    px = e["centre"][0]
    ju = int(np.argmin(np.where(sh.upper, np.abs(V[rim, 0] - px), np.inf)))
    jl = int(np.argmin(np.where(sh.lower, np.abs(V[rim, 0] - px), np.inf)))
    fp["3.1"], fp["3.3"] = int(rim[ju]), int(rim[jl])
    fp["3.7"], fp["3.11"] = int(rim[0]), int(rim[N_EYE // 2])
    fold = e["skin"][-5]  # the fourth skin ring out from the margin: the lid fold / lower lid's outer edge
    fp["3.13"], fp["3.9"] = int(fold[ju]), int(fold[jl])
    fp["3.5"] = int(geo.extra["eyeballs"]["L"]["front"])
    # brows: the outline's inner end, top and tail
    brow_pts = cast_front(geo.extra["brow"]["xy"])
    bi = np.array([near(p) for p in brow_pts])
    fp["4.1"] = int(bi[np.argmin(V[bi, 0])])
    fp["4.3"] = int(bi[np.argmax(V[bi, 1])])
    fp["4.5"] = int(bi[np.argmax(V[bi, 0])])
    # mouth: outer (vermilion border) and inner (contact) contours
    r = geo.mouth
    q, h = N_MOUTH // 4, N_MOUTH // 2
    b, c = r["border"], r["contact"]
    fp["8.1"], fp["8.2"], fp["8.3"] = int(b[q]), int(b[3 * q]), int(b[0])
    fp["2.2"], fp["2.3"], fp["2.4"] = int(c[q]), int(c[3 * q]), int(c[0])
    up = np.arange(1, h)
    lo = np.arange(h + 1, N_MOUTH)
    upl, lol = up[V[b[up], 0] > 0], lo[V[b[lo], 0] > 0]
    fp["8.5"] = int(b[upl[np.argmin(np.abs(V[b[upl], 0] - MOUTH_W / 2))]])
    fp["8.7"] = int(b[lol[np.argmin(np.abs(V[b[lol], 0] - MOUTH_W / 2))]])
    peak = upl[V[b[upl], 0] > 0.15]
    fp["8.10"] = int(b[peak[np.argmax(V[b[peak], 1])]])
    wc = V[c[0], 0]
    fp["2.6"] = int(c[upl[np.argmin(np.abs(V[c[upl], 0] - wc / 2))]])
    fp["2.8"] = int(c[lol[np.argmin(np.abs(V[c[lol], 0] - wc / 2))]])
    # chin and jaw
    chin = mid[(V[mid, 2] > 6.0) & (V[mid, 1] < -8.0)]
    fp["2.1"] = int(chin[np.argmin(V[chin, 1])])
    boss = mid[(V[mid, 1] > -10.2) & (V[mid, 1] < -8.0)]
    fp["2.10"] = int(boss[np.argmax(V[boss, 2])])
    fp["2.11"] = near(cast_front(np.array([[1.6, -9.9]]))[0])
    o = np.array([[0.0, -8.3, 1.6]])
    t = raycast(o, np.array([[1.0, 0.0, 0.0]]), t_max=10.0, step=0.1)[0]
    fp["2.13"] = near(o[0] + [t, 0, 0])
    # cheeks
    fp["5.1"] = near(cast_front(np.array([[4.1, -4.3]]))[0])
    fp["5.3"] = near(cast_front(np.array([[4.5, -1.9]]))[0])
    # nose
    nose = mid[(V[mid, 1] > -4.0) & (V[mid, 1] < -1.0)]
    fp["9.3"] = int(nose[np.argmax(V[nose, 2])])
    fp["9.15"] = int(mid[np.argmin(np.linalg.norm(V[mid] - cast_front(np.array([[0.0, -3.9]]))[0], axis=1))])
    fp["9.12"] = int(mid[np.argmin(np.linalg.norm(V[mid] - cast_front(np.array([[0.0, -1.3]]))[0], axis=1))])
    fp["9.1"] = near(cast_front(np.array([[0.85, -3.7]]))[0])
    ala = surf[(np.abs(V[surf, 1] + 3.45) < 0.3) & (V[surf, 2] > 9.6) & (V[surf, 0] > 0) & (V[surf, 0] < 2.2)]
    fp["9.5"] = int(ala[np.argmax(V[ala, 0] - 0.0 * V[ala, 2])])
    fp["9.7"] = near(cast_front(np.array([[0.6, 0.5]]))[0])
    fp["9.13"] = near(cast_front(np.array([[0.7, -1.4]]))[0])
    # teeth (midline of the front teeth)
    for grp, top_id, bottom_id in (("teeth_upper", "9.8", "9.10"), ("teeth_lower", "9.11", "9.9")):
        ids = geo.groups[grp]
        m = ids[V[ids, 0] == 0.0]
        front = m[V[m, 2] > np.median(V[m, 2])]
        crown = front[vp[front] == PART_LIST.index("teeth")]
        fp[top_id] = int(crown[np.argmax(V[crown, 1])])
        fp[bottom_id] = int(crown[np.argmin(V[crown, 1])])
    # tongue
    tg = geo.extra["tongue"]
    fp["6.1"], fp["6.2"], fp["6.3"] = int(tg["front"]), int(tg["top_mid"]), int(tg["left"])
    # ears: top, back, lobe bottom; where the lobe and the upper ear meet the face
    ear = geo.groups["ear_L"]
    fp["10.1"] = int(ear[np.argmax(V[ear, 1])])
    fp["10.3"] = int(ear[np.argmin(V[ear, 2])])
    fp["10.5"] = int(ear[np.argmin(V[ear, 1])])
    outl = geo.extra["ears"]["L"]["outline"]
    cy = geo.extra["ears"]["L"]["centre"][1]
    low, high = outl[V[outl, 1] < cy - 1.2], outl[V[outl, 1] > cy + 1.0]
    fp["10.7"] = int(low[np.argmin(skin_sdf(V[low]))])
    fp["10.9"] = int(high[np.argmin(skin_sdf(V[high]))])
    # hairline and skull
    hair_pts = geo.extra["hairline"]
    hp = np.array([near(p) for p in hair_pts])
    fp["11.1"] = int(hp[np.argmin(np.abs(V[hp, 0]) - V[hp, 1] * 1e-3 + 10 * (V[hp, 2] < 0))])
    th = np.arctan2(V[hp, 0], V[hp, 2] - HAIR_AXIS_Z)
    fp["11.3"] = int(hp[np.argmin(np.abs(th - 0.98))])
    lm = geo.groups["landmarks"]
    fp["7.1"], fp["11.4"] = int(lm[0]), int(lm[1])
    allskin = np.nonzero(vp >= 0)[0]
    hair = allskin[vp[allskin] == PART_LIST.index("hair")]
    hm = hair[V[hair, 0] == 0.0]
    fp["11.5"] = int(hm[np.argmax(V[hm, 1])])
    back = np.concatenate([hm, mid])
    fp["11.6"] = int(back[np.argmin(V[back, 2])])
    # right side: mirror images
    for l_id, r_id in _PAIRS.items():
        if l_id in fp:
            fp[r_id] = int(geo.mirror[fp[l_id]])
    fp["3.6"] = int(geo.extra["eyeballs"]["R"]["front"])
    return dict(sorted(fp.items(), key=lambda kv: [int(x) for x in kv[0].split(".")]))
