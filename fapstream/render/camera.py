"""Camera placement: orbit angles about a target, and automatic framing of the neutral mesh."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import ConfigError
from .settings import CameraSettings


@dataclass(frozen=True)
class CameraView:
    """A resolved camera: 4x4 camera-to-world pose (OpenGL: looks down its -z), vertical fov, clip planes."""

    pose: np.ndarray  # (4, 4) float64 camera-to-world
    yfov: float  # radians
    aspect: float  # width / height
    znear: float
    zfar: float
    target: np.ndarray  # (3,) the point looked at
    distance: float

    @property
    def position(self) -> np.ndarray:
        """(3,) camera position in world coordinates."""
        return self.pose[:3, 3]


def orbit_rotation(yaw_deg: float, pitch_deg: float) -> np.ndarray:
    """(3, 3) camera-to-world rotation for a camera on the +z side turned by yaw (about y) then pitch."""
    yaw, pitch = math.radians(yaw_deg), math.radians(pitch_deg)
    cy, sy, cp, sp = math.cos(yaw), math.sin(yaw), math.cos(pitch), math.sin(pitch)
    ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    rx = np.array([[1, 0, 0], [0, cp, sp], [0, -sp, cp]])  # tilts the camera's back axis up by `pitch`
    return ry @ rx


def fit_distance(points: np.ndarray, target: np.ndarray, rotation: np.ndarray, yfov: float, aspect: float,
                 margin: float) -> float:
    """Smallest distance along the view axis at which every (N, 3) point fits the view with ``margin`` room."""
    rel = (points - target) @ rotation  # (N, 3) in camera axes: x right, y up, z toward the camera
    tan_y = math.tan(yfov / 2) / margin
    tan_x = math.tan(yfov / 2) * aspect / margin
    need = np.maximum(np.abs(rel[:, 0]) / tan_x, np.abs(rel[:, 1]) / tan_y) + rel[:, 2]
    return float(max(need.max(initial=0.0), 1e-6))


def resolve_camera(settings: CameraSettings, neutral: np.ndarray, frame_vertices: np.ndarray | None,
                   aspect: float) -> CameraView:
    """Place the camera for a (V, 3) neutral mesh: frame ``frame_vertices`` (default all) unless told otherwise."""
    settings.check()
    neutral = np.asarray(neutral, dtype=np.float64)
    framed = neutral if frame_vertices is None else neutral[np.asarray(frame_vertices)]
    if len(framed) == 0:
        raise ConfigError("frame_vertices selects no vertices to frame")
    lo, hi = framed.min(axis=0), framed.max(axis=0)
    if settings.target is None:
        target = (lo + hi) / 2
    else:
        target = np.asarray(settings.target, dtype=np.float64)
    rotation = orbit_rotation(settings.yaw_deg, settings.pitch_deg)
    yfov = math.radians(settings.fov_deg)
    if settings.distance is None:
        distance = fit_distance(framed, target, rotation, yfov, aspect, settings.margin)
    else:
        distance = float(settings.distance)
    pose = np.eye(4)
    pose[:3, :3] = rotation
    pose[:3, 3] = target + rotation[:, 2] * distance
    # clip planes from the whole mesh (not only the framed part), with room for the animation to move
    radius = float(np.linalg.norm(neutral - target, axis=1).max(initial=0.0))
    radius = max(radius, 1e-3 * distance, float(np.linalg.norm(hi - lo)) / 2)
    znear = max(distance - 2.0 * radius, distance * 1e-2)
    zfar = distance + 2.0 * radius
    return CameraView(pose=pose, yfov=yfov, aspect=aspect, znear=znear, zfar=zfar, target=target, distance=distance)
