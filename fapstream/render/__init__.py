"""Offscreen rendering of a deforming triangle mesh to frames, images and video (pyrender, Mesa llvmpipe).

    from fapstream.render import Renderer, RenderSettings, open_writer, render_clip

    with Renderer(faces, neutral, face_part, part_names, RenderSettings(width=640, height=480)) as r, \
            open_writer("out.mp4", fps=25, size=(640, 480), audio="speech.wav", frames=len(frames)) as video:
        for positions in frames:              # (V, 3) each
            video.append(r.render(positions))  # (480, 640, 3) uint8

    # or, for a whole clip and optionally several processes:
    render_clip(source, faces, neutral, face_part, part_names, settings, "out.mp4", fps=25, workers=0)

Nothing here imports OpenGL or pyrender until a :class:`Renderer` is created: the GL platform must be
chosen first, once per process (see :mod:`fapstream.render.gl`; ``RenderSettings.gl`` = auto/egl/osmesa).
Logs go to the ``fapstream.render`` logger.

May import: :mod:`fapstream.errors` and :mod:`fapstream.util` only: the renderer knows meshes, not faces.
"""

from ..util.lazy import lazy_exports

# submodules load when a name is first used, so importing one piece (the GL choices, the settings) does not
# import the renderer, its sparse normals and the writers. ffmpeg is launched through :mod:`.ffmpeg` only.
_EXPORTS = {
    'ArraySource': 'clip',
    'CameraSettings': 'settings',
    'CameraView': 'camera',
    'ClipResult': 'clip',
    'DEFAULT_MATERIALS': 'materials',
    'FrameSource': 'clip',
    'FrameWriter': 'writers',
    'Material': 'materials',
    'RenderSettings': 'settings',
    'Renderer': 'renderer',
    'Target': 'writers',
    'VertexNormals': 'normals',
    'check_size': 'settings',
    'check_target': 'writers',
    'material_for': 'materials',
    'open_writer': 'writers',
    'render_clip': 'clip',
    'resolve_camera': 'camera',
    'resolve_platform': 'gl',
    'resolve_workers': 'clip',
    'save_png': 'writers',
    'select_platform': 'gl',
    'selected_platform': 'gl',
}


__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)


__all__ = [
    "ArraySource", "CameraSettings", "CameraView", "ClipResult", "DEFAULT_MATERIALS", "FrameSource", "FrameWriter",
    "Material", "RenderSettings", "Renderer", "Target", "VertexNormals", "check_size", "check_target",
    "material_for", "open_writer", "render_clip", "resolve_camera", "resolve_platform", "resolve_workers",
    "save_png", "select_platform", "selected_platform",
]
