"""Light presets, fixed to the camera so that every view angle is lit the same way.

Directions are toward the light, in camera axes (x right, y up, z from the subject toward the camera).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import ConfigError


@dataclass(frozen=True)
class DirectionalLightSpec:
    """A directional light: unit direction toward the light (camera axes), linear RGB colour, intensity, and
    whether the skin shading wraps it past the terminator: 0 plain Lambert, 1 each part's wrapped diffuse."""

    name: str
    toward: tuple[float, float, float]
    color: tuple[float, float, float]
    intensity: float
    wrap: float = 1.0


def _unit(v) -> tuple[float, float, float]:
    a = np.asarray(v, dtype=np.float64)
    return tuple(a / np.linalg.norm(a))


# Key: high on the viewer's left, the main modelling light, near enough the view axis (about 40 degrees) that
# its reflection in the eyes lands on the iris: the catchlight. Fill: low on the right at a tenth of the key,
# so the shadow side keeps detail without flattening the face (the skin's wrap lifts it too). Rim: behind
# and above, drawing a bright edge that separates the head from the background; it does not wrap, since
# its terminator runs down the visible side of the face, where a wrapped one draws a red line.
PRESETS: dict[str, tuple[DirectionalLightSpec, ...]] = {
    "three-point": (
        DirectionalLightSpec("key", _unit((-0.52, 0.47, 0.71)), (1.0, 0.96, 0.90), 4.3),
        DirectionalLightSpec("fill", _unit((0.75, -0.05, 0.66)), (0.88, 0.93, 1.0), 0.4),
        DirectionalLightSpec("rim", _unit((0.45, 0.70, -0.75)), (1.0, 1.0, 1.0), 2.4, wrap=0.0),
    ),
    "headlight": (DirectionalLightSpec("head", (0.0, 0.0, 1.0), (1.0, 1.0, 1.0), 3.0),),
}


# The skin shading's ambient, relative to RenderSettings.ambient: a sky colour from the camera's up and a
# darker, warmer bounce from below (the other shadings have a flat ambient of RenderSettings.ambient).
HEMISPHERE: dict[str, tuple[tuple[float, float, float], tuple[float, float, float]]] = {
    "three-point": ((1.0, 1.03, 1.15), (0.50, 0.42, 0.38)),
    "headlight": ((1.0, 1.0, 1.0), (1.0, 1.0, 1.0)),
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
