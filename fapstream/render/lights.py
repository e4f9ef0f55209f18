"""Light presets, fixed to the camera so that every view angle is lit the same way.

Directions are toward the light, in camera axes (x right, y up, z from the subject toward the camera).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import ConfigError


@dataclass(frozen=True)
class DirectionalLightSpec:
    """A directional light: unit direction toward the light (camera axes), linear RGB colour, intensity."""

    name: str
    toward: tuple[float, float, float]
    color: tuple[float, float, float]
    intensity: float


def _unit(v) -> tuple[float, float, float]:
    a = np.asarray(v, dtype=np.float64)
    return tuple(a / np.linalg.norm(a))


# Key: high on the viewer's left, the main modelling light. Fill: low on the right at about a third of the
# key, so the shadow side keeps detail. Rim: behind and above, drawing a bright edge that separates the
# head from the background.
PRESETS: dict[str, tuple[DirectionalLightSpec, ...]] = {
    "three-point": (
        DirectionalLightSpec("key", _unit((-0.80, 0.60, 0.62)), (1.0, 0.96, 0.90), 4.2),
        DirectionalLightSpec("fill", _unit((0.75, -0.05, 0.66)), (0.88, 0.93, 1.0), 0.8),
        DirectionalLightSpec("rim", _unit((0.45, 0.70, -0.75)), (1.0, 1.0, 1.0), 2.4),
    ),
    "headlight": (DirectionalLightSpec("head", (0.0, 0.0, 1.0), (1.0, 1.0, 1.0), 3.0),),
}


def preset(name: str) -> tuple[DirectionalLightSpec, ...]:
    """The lights of a named preset."""
    try:
        return PRESETS[name]
    except KeyError:
        raise ConfigError(f"render.lights: {name!r}; choose one of {', '.join(PRESETS)}") from None


def light_pose(toward_camera_axes, camera_pose: np.ndarray) -> np.ndarray:
    """(4, 4) world pose of a directional light shining from ``toward`` (camera axes); pyrender lights along -z."""
    z = camera_pose[:3, :3] @ np.asarray(toward_camera_axes, dtype=np.float64)
    z /= np.linalg.norm(z)
    helper = np.array([0.0, 1.0, 0.0]) if abs(z[1]) < 0.9 else np.array([1.0, 0.0, 0.0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    pose = np.eye(4)
    pose[:3, 0], pose[:3, 1], pose[:3, 2] = x, y, z
    pose[:3, 3] = camera_pose[:3, 3]
    return pose
