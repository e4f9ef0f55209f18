"""Rigid motion of a face: the head rotation of FAPs 48-50 about the pivot (FP 7.1) and the eyeball
rotations of FAPs 23-26 about the eye centres, in MPEG-4 axes.

The head rotation is R = Ry(yaw) Rx(pitch) Rz(roll): positive pitch tilts the nose down (-y),
positive yaw turns it toward the face's own left (+x), positive roll tips the top of the head
toward the face's right (-x), as the FAP table's directions say.
"""

from __future__ import annotations

import numpy as np


def rotation_matrix(pitch: float, yaw: float, roll: float) -> np.ndarray:
    """(3, 3) head rotation from FAP 48-50 angles in radians."""
    cp, sp = np.cos(pitch), np.sin(pitch)
    cy, sy = np.cos(yaw), np.sin(yaw)
    cr, sr = np.cos(roll), np.sin(roll)
    Rx = np.array([[1.0, 0.0, 0.0], [0.0, cp, -sp], [0.0, sp, cp]])
    Ry = np.array([[cy, 0.0, sy], [0.0, 1.0, 0.0], [-sy, 0.0, cy]])
    Rz = np.array([[cr, -sr, 0.0], [sr, cr, 0.0], [0.0, 0.0, 1.0]])
    return Ry @ Rx @ Rz


def head_angles(R: np.ndarray) -> np.ndarray:
    """(pitch, yaw, roll) radians of a rotation built by :func:`rotation_matrix`."""
    pitch = np.arcsin(np.clip(-R[1, 2], -1.0, 1.0))
    yaw = np.arctan2(R[0, 2], R[2, 2])
    roll = np.arctan2(R[1, 0], R[1, 1])
    return np.array([pitch, yaw, roll])


def eye_rotation(yaw: float, pitch: float) -> np.ndarray:
    """(3, 3) eyeball rotation from FAP 23-26 angles: the gaze (+z) turns toward +x / -y for positive values."""
    return rotation_matrix(pitch, yaw, 0.0)


def rigid_rotation(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The rotation R (3, 3) that best maps point set a (N, 3) onto b (N, 3), centroids removed (Kabsch)."""
    A = a - a.mean(axis=0)
    B = b - b.mean(axis=0)
    U, _, Vt = np.linalg.svd(A.T @ B)
    d = np.sign(np.linalg.det(U @ Vt))
    return (U @ np.diag([1.0, 1.0, d]) @ Vt).T


def neck_weights(positions: np.ndarray, pivot: np.ndarray, scale: float, chin: np.ndarray | None = None,
                 front: np.ndarray | None = None) -> np.ndarray:
    """(V,) share of the head rotation each vertex follows: 1 on the head, easing to 0 down the neck.

    The head turns on the top of the spine; the neck's skin follows less the further it is from the
    head, so the shoulders of a bust stay put. The head is everything above the pivot and everything
    in front of (above) the line from the chin (``chin``, FP 2.1) to the pivot, seen from the side;
    the rest eases to 0 over one ``scale`` (the eye separation ES0). ``front`` (e.g. the nose tip)
    says which side of that line is the face.
    """
    y, z = positions[:, 1], positions[:, 2]
    depth = pivot[1] - y  # how far below the pivot
    if chin is not None:
        line = np.array([pivot[1] - chin[1], pivot[2] - chin[2]])
        normal = np.array([-line[1], line[0]]) / max(float(np.hypot(*line)), 1e-12)
        ref = front if front is not None else chin + np.array([0.0, 0.0, 1.0])
        if normal @ np.array([ref[1] - chin[1], ref[2] - chin[2]]) < 0:
            normal = -normal
        beyond = -((y - chin[1]) * normal[0] + (z - chin[2]) * normal[1])  # > 0 below/behind the line
        depth = np.minimum(depth, beyond)
    t = np.clip(depth / scale, 0.0, 1.0)
    return 1.0 - t * t * (3.0 - 2.0 * t)


def _axis_angle(R: np.ndarray) -> tuple[np.ndarray, float]:
    angle = float(np.arccos(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0)))
    if angle < 1e-12:
        return np.array([0.0, 0.0, 1.0]), 0.0
    axis = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]]) / (2.0 * np.sin(angle))
    return axis / np.linalg.norm(axis), angle


def _rotate_partial(points: np.ndarray, axis: np.ndarray, angles: np.ndarray) -> np.ndarray:
    """Rotate each point (N, 3) about ``axis`` (through the origin) by its own angle (N,) (Rodrigues)."""
    c, s = np.cos(angles)[:, None], np.sin(angles)[:, None]
    return points * c + np.cross(axis, points) * s + axis * (points @ axis)[:, None] * (1.0 - c)


def apply_pose(positions: np.ndarray, pivot: np.ndarray, head: np.ndarray, eyes: np.ndarray | None = None,
               eye_vertices: dict | None = None, eye_centres: dict | None = None,
               follow: np.ndarray | None = None, linear: bool = False) -> np.ndarray:
    """Rotate eyeballs about their centres, then the head about the pivot; returns new (V, 3).

    ``head``: (3,) pitch, yaw, roll; ``eyes``: (2, 2) [left, right] x [yaw, pitch], radians;
    ``follow``: (V,) share of the head rotation per vertex (:func:`neck_weights`; None = all of it): that share
    of the angle, or with ``linear`` that share of the way from the unturned to the turned position (as linear
    blend skinning moves a vertex weighted to a turning and a resting bone: an avatar's own skin).
    """
    out = np.array(positions, dtype=np.float64, copy=True)
    if eyes is not None and eye_vertices:
        for row, side in enumerate(("L", "R")):
            if side in eye_vertices and (eyes[row] != 0).any():
                idx = eye_vertices[side]
                c = eye_centres[side]
                out[idx] = (out[idx] - c) @ eye_rotation(eyes[row, 0], eyes[row, 1]).T + c
    if np.any(head):
        R = rotation_matrix(*head)
        if follow is None:
            return (out - pivot) @ R.T + pivot
        full = follow >= 1.0
        part = (follow > 0.0) & ~full
        out[full] = (out[full] - pivot) @ R.T + pivot
        if part.any() and linear:
            f = follow[part, None]
            out[part] = f * ((out[part] - pivot) @ R.T + pivot) + (1.0 - f) * out[part]
        elif part.any():
            axis, angle = _axis_angle(R)
            out[part] = _rotate_partial(out[part] - pivot, axis, angle * follow[part]) + pivot
    return out
