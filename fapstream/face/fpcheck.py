"""Geometric sanity checks of a feature-point map: does each FP sit where its MPEG-4 meaning says?

Used by the tests of every rig and by importers, so a user's FP map with a swapped side or a
misplaced point is caught before it animates the wrong vertex.
"""

from __future__ import annotations

from typing import Mapping

import numpy as np

from ..mpeg4.fapu import fapu_from_points
from ..mpeg4.fdp import feature_point, mirror

# (upper, lower) pairs: the first must be higher (larger y) than the second
_ABOVE = [
    ("11.1", "4.3"), ("11.1", "4.4"),
    ("4.1", "3.1"), ("4.2", "3.2"), ("4.3", "3.13"), ("4.4", "3.14"), ("4.5", "3.7"), ("4.6", "3.12"),
    ("3.1", "3.3"), ("3.2", "3.4"), ("3.13", "3.9"), ("3.14", "3.10"),
    ("3.1", "3.5"), ("3.5", "3.3"), ("3.2", "3.6"), ("3.6", "3.4"),
    ("3.3", "9.3"), ("3.4", "9.3"), ("9.7", "9.3"), ("9.3", "9.15"),
    ("9.15", "8.1"), ("8.10", "8.1"), ("8.9", "8.1"), ("8.1", "2.2"), ("2.2", "2.3"), ("2.3", "8.2"),
    ("8.2", "2.10"), ("2.10", "2.1"), ("5.3", "5.1"), ("5.4", "5.2"), ("5.1", "8.3"), ("5.2", "8.4"),
]


def check_fp_map(points: Mapping[str, np.ndarray], symmetric: bool = True) -> list[str]:
    """Problems with an FP map given neutral positions ``{"9.3": (3,), ...}`` (MPEG-4 axes); [] if none.

    ``symmetric``: also require mirror pairs to be mirror images (for symmetric neutral faces).
    """
    P = {k: np.asarray(v, float) for k, v in points.items()}
    problems: list[str] = []
    try:
        fapu = fapu_from_points(P)
        scale = fapu.ES0
    except Exception as e:  # the map lacks what FAPU needs: report and use a rough scale
        problems.append(str(e))
        pts = np.array(list(P.values()))
        scale = float(np.ptp(pts[:, 0])) / 2 if len(pts) > 1 else 1.0
    mid_x = np.mean([P[k][0] for k in ("9.3", "2.1", "8.1", "2.2") if k in P] or [0.0])
    tol = 0.08 * scale

    for pid, p in P.items():
        side = feature_point(pid).side
        dx = p[0] - mid_x
        if side == "L" and dx <= tol * 0.5:
            problems.append(f"{pid} ({feature_point(pid).description}) should be at +x (face's left), x-mid = {dx:.3g}")
        elif side == "R" and dx >= -tol * 0.5:
            problems.append(f"{pid} ({feature_point(pid).description}) should be at -x (face's right), "
                            f"x-mid = {dx:.3g}")
        elif side == "M" and abs(dx) > tol:
            problems.append(f"{pid} ({feature_point(pid).description}) should be on the midline, x-mid = {dx:.3g}")
        if symmetric and side == "L":
            q = mirror(pid)
            if q in P:
                m = P[q] * np.array([-1, 1, 1]) + np.array([2 * mid_x, 0, 0])
                if np.linalg.norm(m - p) > 2 * tol:
                    problems.append(f"{pid} and {q} are not mirror images (off by {np.linalg.norm(m - p):.3g})")

    for a, b in _ABOVE:
        if a in P and b in P and not P[a][1] > P[b][1]:
            problems.append(f"{a} ({feature_point(a).description}) should be above "
                            f"{b} ({feature_point(b).description})")

    face = {k: v for k, v in P.items() if feature_point(k).group in (2, 3, 4, 5, 8, 9)}
    if "9.3" in P:
        front = max(face, key=lambda k: face[k][2])
        if front != "9.3" and face[front][2] - P["9.3"][2] > 1e-6:
            problems.append(f"9.3 (nose tip) should be the front-most face FP, but {front} is further forward")
    if "2.1" in P:
        low = min(face, key=lambda k: face[k][1])
        if low != "2.1":
            problems.append(f"2.1 (bottom of the chin) should be the lowest face FP, but {low} is lower")
    lips = {k: v for k, v in P.items() if feature_point(k).group in (2, 8) and k not in
            ("2.1", "2.10", "2.11", "2.12", "2.13", "2.14")}
    for corner, sign in (("8.3", 1), ("8.4", -1)):
        if corner in P and lips:
            extreme = max(lips, key=lambda k: sign * lips[k][0])
            if extreme != corner:
                problems.append(f"{corner} (outer lip corner) should be the lip point furthest to that side, "
                                f"not {extreme}")
    for pupil, inner, outer in (("3.5", "3.11", "3.7"), ("3.6", "3.8", "3.12")):
        if all(k in P for k in (pupil, inner, outer)):
            lo, hi = sorted((P[inner][0], P[outer][0]))
            if not lo < P[pupil][0] < hi:
                problems.append(f"{pupil} (pupil centre) should lie between the eye corners {inner} and {outer} in x")
            if not P[pupil][2] > min(P[inner][2], P[outer][2]):
                problems.append(f"{pupil} (pupil centre) should be in front of the eye corners")
    for ear, corner in (("10.1", "3.7"), ("10.2", "3.12")):
        if ear in P and corner in P and not abs(P[ear][0] - mid_x) > abs(P[corner][0] - mid_x):
            problems.append(f"{ear} (ear) should be further out than the eye corner {corner}")
    return problems
