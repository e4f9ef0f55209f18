"""A tiny synthetic face rig for fast bank and solver tests: a curved grid plus the FDP points at
plausible places, and local Gaussian action units (so a unit barely moves the far side of the face,
like a real, localised rig)."""

from __future__ import annotations

import numpy as np

from fapstream.face.rig import Rig

# neutral FP positions, cm, MPEG-4 axes (x = face's left)
_LEFT = {
    "3.5": (3.2, 0.0, 1.5), "3.1": (3.2, 0.55, 1.6), "3.3": (3.2, -0.55, 1.6), "3.7": (4.6, 0.0, 1.0),
    "3.11": (1.8, 0.0, 1.2), "3.13": (3.2, 0.75, 1.4), "3.9": (3.2, -0.75, 1.4),
    "4.1": (1.5, 1.5, 1.8), "4.3": (3.2, 2.0, 1.8), "4.5": (5.0, 1.5, 1.2),
    "5.3": (4.5, -1.5, 1.2), "5.1": (4.0, -4.0, 1.8),
    "9.1": (1.3, -3.6, 2.5), "9.7": (0.8, -0.5, 2.5),
    "8.3": (2.5, -6.0, 2.0), "8.5": (1.3, -5.4, 2.7), "8.7": (1.3, -6.6, 2.6), "8.10": (0.6, -5.1, 2.9),
    "2.4": (2.2, -5.9, 2.2), "2.6": (1.1, -5.75, 2.7), "2.8": (1.1, -5.85, 2.7),
}
_MID = {
    "9.3": (0.0, -3.0, 4.5), "9.15": (0.0, -4.0, 3.0), "8.1": (0.0, -5.2, 3.0), "8.2": (0.0, -6.8, 2.8),
    "2.2": (0.0, -5.7, 2.8), "2.3": (0.0, -5.8, 2.8), "2.10": (0.0, -8.0, 2.5), "2.1": (0.0, -9.5, 1.5),
    "11.1": (0.0, 6.0, 2.0),
}
_MIRROR = {"3.5": "3.6", "3.1": "3.2", "3.3": "3.4", "3.7": "3.12", "3.11": "3.8", "3.13": "3.14", "3.9": "3.10",
           "4.1": "4.2", "4.3": "4.4", "4.5": "4.6", "5.3": "5.4", "5.1": "5.2", "9.1": "9.2", "9.7": "9.6",
           "8.3": "8.4", "8.5": "8.6", "8.7": "8.8", "8.10": "8.9", "2.4": "2.5", "2.6": "2.7", "2.8": "2.9"}


def fp_positions() -> dict[str, np.ndarray]:
    """Neutral FP positions of the toy face."""
    pts = {k: np.array(v, float) for k, v in _MID.items()}
    for k, v in _LEFT.items():
        pts[k] = np.array(v, float)
        pts[_MIRROR[k]] = np.array(v, float) * [-1, 1, 1]
    return pts


def _gauss(P: np.ndarray, centre, sigma: float) -> np.ndarray:
    d2 = ((P - np.asarray(centre)) ** 2).sum(axis=1)
    return np.exp(-d2 / (2 * sigma * sigma))


def toy_rig(step: float = 0.5) -> Rig:
    """The toy rig: ~1,100 vertices, ~20 action units (sided ones mirrored)."""
    xs = np.arange(-7, 7 + 1e-9, step)
    ys = np.arange(-11, 7 + 1e-9, step)
    X, Y = np.meshgrid(xs, ys)
    Z = 2.5 - 0.03 * X**2 - 0.005 * Y**2
    grid = np.stack([X.ravel(), Y.ravel(), Z.ravel()], axis=1)
    nx = len(xs)
    quads = [(j * nx + i, j * nx + i + 1, (j + 1) * nx + i + 1, (j + 1) * nx + i)
             for j in range(len(ys) - 1) for i in range(nx - 1)]
    faces = np.array([(a, b, c) for a, b, c, d in quads] + [(a, c, d) for a, b, c, d in quads], np.int32)
    pts = fp_positions()
    ids = sorted(pts)
    V0 = len(grid)
    neutral = np.vstack([grid, np.array([pts[k] for k in ids])])
    fp = {k: V0 + i for i, k in enumerate(ids)}

    def field(centres, vec, sigma):
        w = sum(_gauss(neutral, pts[c], sigma) for c in centres)
        return (np.clip(w, 0, 1)[:, None] * np.asarray(vec, float)).astype(np.float32)

    left = {
        "AU1": field(["4.1"], (0.0, 0.8, 0.1), 1.0),
        "AU2": field(["4.5", "4.3"], (0.0, 0.7, 0.0), 1.0),
        "AU4": field(["4.1", "4.3"], (-0.3, -0.5, 0.1), 1.0),
        "AU5": field(["3.1"], (0.0, 0.25, 0.0), 0.45),
        "AU6": field(["5.3", "5.1", "3.3"], (0.05, 0.4, 0.2), 1.0),
        "AU12": field(["8.3", "2.4"], (0.4, 0.5, -0.1), 0.9),
        "AU15": field(["8.3", "2.4"], (0.1, -0.45, 0.0), 0.9),
        "AU43": field(["3.1"], (0.0, -1.1, 0.1), 0.4),
    }
    targets: dict[str, np.ndarray] = {}
    for name, d in left.items():
        targets[f"{name}_L"] = d
        # mirror: the right-side unit is the left one reflected in x, evaluated on mirrored positions
        mirrored_pts = neutral * [-1, 1, 1]
        idx = _mirror_index(neutral, mirrored_pts)
        targets[f"{name}_R"] = (d[idx] * np.array([-1, 1, 1], np.float32)).astype(np.float32)
    lower = np.clip((-5.75 - neutral[:, 1]) / 1.5, 0, 1)
    targets["AU26"] = (lower[:, None] * np.array([0.0, -1.2, -0.1])).astype(np.float32)
    targets["AU25"] = (np.clip((-5.75 - neutral[:, 1]) / 0.4, 0, 1) * _gauss(neutral, pts["2.3"], 1.5))[:, None] * \
        np.array([0.0, -0.3, 0.0], np.float32)
    mouth = _gauss(neutral, pts["2.2"], 1.6)
    toward = -(neutral - pts["2.2"]) * [0.25, 0.1, 0.0] + [0, 0, 0.5]
    targets["AU18"] = (mouth[:, None] * toward).astype(np.float32)
    for k in targets:
        targets[k] = np.asarray(targets[k], np.float32)
    return Rig(
        name="toy", neutral=neutral, faces=faces, targets=targets, fp=fp,
        face_part=np.zeros(len(faces), np.int16), part_names=("skin",),
        pivot=np.array([0.0, -9.0, -6.0]), skin_vertices=np.arange(V0), meta={"kind": "toy"},
    ).check()


def _mirror_index(P: np.ndarray, Q: np.ndarray) -> np.ndarray:
    """For each point of Q, the index of the nearest point of P."""
    from scipy.spatial import cKDTree

    return cKDTree(P).query(Q)[1]
