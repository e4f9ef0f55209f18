"""Render settings: picture size, GL platform, antialiasing, background, camera, lights and materials."""

from __future__ import annotations

from dataclasses import dataclass, field, replace

from ..errors import ConfigError
from .gl import CHOICES as GL_CHOICES

SIZE_MULTIPLE = 16  # libx264 + yuv420p want even sizes; 16 keeps macroblocks whole, so nothing rescales
MSAA_CHOICES = (0, 2, 4, 8)
LIGHT_PRESETS = ("three-point", "headlight")
SHADINGS = ("skin", "fast", "pbr")


def check_size(width: int, height: int) -> tuple[int, int]:
    """Return (width, height) if both are positive multiples of 16, else raise :class:`ConfigError` naming them."""
    try:
        w, h = int(width), int(height)
    except (TypeError, ValueError):
        raise ConfigError(f"size {width!r}x{height!r}: width and height must be integers") from None
    if w != width or h != height or w <= 0 or h <= 0 or w % SIZE_MULTIPLE or h % SIZE_MULTIPLE:
        raise ConfigError(f"size {width}x{height}: width and height must be positive multiples of {SIZE_MULTIPLE}")
    return w, h


@dataclass(frozen=True)
class CameraSettings:
    """Where the camera looks from: angles about the target, distance (None = fit), field of view, target.

    MPEG-4 axes: x toward the face's own left, y up, z out of the face toward the viewer. Yaw 0, pitch 0
    looks along -z at the face. Positive yaw moves the camera toward +x (shows the face's left cheek),
    positive pitch moves it up (looks down on the face).
    """

    yaw_deg: float = 0.0
    pitch_deg: float = 0.0
    distance: float | None = None  # model units from the target; None frames the mesh automatically
    fov_deg: float = 25.0  # vertical field of view
    target: tuple[float, float, float] | None = None  # None = centre of the framed vertices' bounds
    margin: float = 1.12  # auto framing leaves this factor of room around the framed vertices

    def check(self) -> "CameraSettings":
        """Validate values, once (the settings are frozen: a later call returns at once); raise
        :class:`ConfigError` naming the field."""
        if _checked(self):
            return self
        if not 1.0 <= float(self.fov_deg) <= 150.0:
            raise ConfigError(f"render.camera.fov_deg: {self.fov_deg} must be between 1 and 150 degrees")
        if not -89.0 <= float(self.pitch_deg) <= 89.0:
            raise ConfigError(f"render.camera.pitch_deg: {self.pitch_deg} must be between -89 and 89 degrees")
        if self.distance is not None and not float(self.distance) > 0:
            raise ConfigError(f"render.camera.distance: {self.distance} must be positive")
        if self.target is not None and len(self.target) != 3:
            raise ConfigError(f"render.camera.target: {self.target!r} must be (x, y, z)")
        if not float(self.margin) >= 1.0:
            raise ConfigError(f"render.camera.margin: {self.margin} must be at least 1")
        return _mark_checked(self)


@dataclass(frozen=True)
class RenderSettings:
    """Everything a :class:`~fapstream.render.Renderer` needs besides the mesh. Colours are RGB floats 0..1."""

    width: int = 640
    height: int = 480
    gl: str = "auto"  # "auto", "egl" or "osmesa"
    msaa: int = 0  # multisample antialiasing samples: 0 (off, fastest) or 2, 4, 8
    background: tuple[float, float, float] = (0.16, 0.17, 0.19)
    camera: CameraSettings = field(default_factory=CameraSettings)
    lights: str = "three-point"  # or "headlight" (one light at the camera)
    light_intensity: float = 1.0  # scales every light of the preset
    ambient: float = 0.05  # ambient term, linear units (skin shading: a sky and a ground share, lights.HEMISPHERE)
    materials: dict | None = None  # part name -> Material or dict of Material fields, overriding the defaults
    # "skin" (default): wrapped diffuse, soft Fresnel specular per part, baked ambient occlusion (shaders/skin.*);
    # "fast": the lean Blinn-Phong shaders of the look before (shaders/mesh.*), about as fast;
    # "pbr": pyrender's own Cook-Torrance shaders, several times slower
    shading: str = "skin"
    ambient_occlusion: bool = True  # skin shading: bake per-vertex ambient occlusion once per mesh (cached)
    normals: str = "area"  # vertex-normal weighting: "area" or "angle"
    cull_back_faces: bool = True  # skip triangles facing away; the mesh must be wound counter-clockwise outward

    @property
    def size(self) -> tuple[int, int]:
        """(width, height) in pixels."""
        return (self.width, self.height)

    def with_(self, **changes) -> "RenderSettings":
        """A copy with some fields changed."""
        return replace(self, **changes)

    def check(self) -> "RenderSettings":
        """Validate every field, once (the settings are frozen: the play, the clip and the renderer each ask, a
        later call returns at once); raise :class:`ConfigError` naming the first wrong one."""
        if _checked(self):
            return self
        check_size(self.width, self.height)
        if str(self.gl).lower() not in GL_CHOICES:
            raise ConfigError(f"render.gl: {self.gl!r} is not a GL platform; choose one of {', '.join(GL_CHOICES)}")
        if self.msaa not in MSAA_CHOICES:
            raise ConfigError(f"render.msaa: {self.msaa!r}; choose one of {', '.join(map(str, MSAA_CHOICES))}")
        if len(self.background) != 3 or not all(0.0 <= float(c) <= 1.0 for c in self.background):
            raise ConfigError(f"render.background: {self.background!r} must be three floats in 0..1")
        if self.lights not in LIGHT_PRESETS:
            raise ConfigError(f"render.lights: {self.lights!r}; choose one of {', '.join(LIGHT_PRESETS)}")
        if not float(self.light_intensity) >= 0 or not float(self.ambient) >= 0:
            raise ConfigError("render.light_intensity and render.ambient must be non-negative")
        if self.shading not in SHADINGS:
            raise ConfigError(f"render.shading: {self.shading!r}; choose one of {', '.join(SHADINGS)}")
        from .normals import WEIGHTINGS

        if self.normals not in WEIGHTINGS:
            raise ConfigError(f"render.normals: {self.normals!r}; choose one of {', '.join(WEIGHTINGS)}")
        if not isinstance(self.camera, CameraSettings):
            raise ConfigError(f"render.camera must be CameraSettings, got {type(self.camera).__name__}")
        self.camera.check()
        return _mark_checked(self)


def _checked(settings) -> bool:
    return settings.__dict__.get("_checked", False)


def _mark_checked(settings):
    """Remember on a frozen settings object that it passed its check (a copy made by ``replace`` is new)."""
    object.__setattr__(settings, "_checked", True)
    return settings
