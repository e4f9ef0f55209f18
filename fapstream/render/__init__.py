"""Offscreen rendering of a deforming triangle mesh to frames, images and video (pyrender, Mesa llvmpipe).

    from fapstream.render import Renderer, RenderSettings, open_writer, render_clip

    with Renderer(faces, neutral, face_part, part_names, RenderSettings(width=640, height=480)) as r, \
            open_writer("out.mp4", fps=25, size=(640, 480), audio="speech.wav") as video:
        for positions in frames:              # (V, 3) each
            video.append(r.render(positions))  # (480, 640, 3) uint8

    # or, for a whole clip and optionally several processes:
    render_clip(source, faces, neutral, face_part, part_names, settings, "out.mp4", fps=25, workers=0)

Nothing here imports OpenGL or pyrender until a :class:`Renderer` is created: the GL platform must be
chosen first, once per process (see :mod:`fapstream.render.gl`; ``RenderSettings.gl`` = auto/egl/osmesa).
Logs go to the ``fapstream.render`` logger.

May import: :mod:`fapstream.errors` and :mod:`fapstream.util` only: the renderer knows meshes, not faces.
"""

from .camera import CameraView, resolve_camera
from .clip import ArraySource, ClipResult, FrameSource, render_clip, resolve_workers
from .gl import resolve_platform, select_platform, selected_platform
from .materials import DEFAULT_MATERIALS, Material, material_for
from .normals import VertexNormals
from .renderer import Renderer
from .settings import CameraSettings, RenderSettings, check_size
from .video import FrameWriter, MediaInfo, open_writer, probe_media, read_video_frames, save_png

__all__ = [
    "ArraySource", "CameraSettings", "CameraView", "ClipResult", "DEFAULT_MATERIALS", "FrameSource", "FrameWriter",
    "Material", "MediaInfo", "RenderSettings", "Renderer", "VertexNormals", "check_size", "material_for",
    "open_writer", "probe_media", "read_video_frames", "render_clip", "resolve_camera", "resolve_platform",
    "resolve_workers", "save_png", "select_platform", "selected_platform",
]
