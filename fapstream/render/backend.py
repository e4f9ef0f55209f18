"""The pyrender side of the renderer: GL context creation, a lean framebuffer path and buffer re-uploads.

Imported only after :func:`fapstream.render.gl.select_platform` has fixed the platform, because importing
pyrender imports OpenGL, which binds the platform for the life of the process.
"""

from __future__ import annotations

import os

import numpy as np

from ..errors import RenderError
from .gl import load_pyrender, selected_platform

if selected_platform() is None:  # pragma: no cover - guarded by Renderer
    raise RenderError("internal error: fapstream.render.backend imported before a GL platform was chosen")

pyrender = load_pyrender(selected_platform())

from OpenGL import GL  # noqa: E402  (after the platform choice, on purpose)

SHADER_DIR = os.path.join(os.path.dirname(os.path.abspath(__file__)), "shaders")


def create_context(platform: str, width: int, height: int):
    """Create, initialise and make current a pyrender offscreen platform object (EGL or OSMesa)."""
    try:
        if platform == "egl":
            from pyrender.platforms import egl

            device = egl.get_device_by_index(int(os.environ.get("EGL_DEVICE_ID", "0")))
            ctx = egl.EGLPlatform(width, height, device=device)
        elif platform == "osmesa":
            from pyrender.platforms.osmesa import OSMesaPlatform

            ctx = OSMesaPlatform(width, height)
        else:  # pragma: no cover - select_platform only returns the two above
            raise RenderError(f"unsupported GL platform {platform!r}")
        ctx.init_context()
        ctx.make_current()
    except RenderError:
        raise
    except Exception as e:
        raise RenderError(f"could not create an OpenGL context with {platform}: {e!r}") from e
    return ctx


def gl_info() -> dict[str, str]:
    """Renderer, version and sample limit of the current context."""
    def s(name):
        v = GL.glGetString(name)
        return v.decode("ascii", "replace") if isinstance(v, bytes) else str(v)

    return {"renderer": s(GL.GL_RENDERER), "version": s(GL.GL_VERSION),
            "max_samples": str(int(GL.glGetIntegerv(GL.GL_MAX_SAMPLES)))}


class ProgramCache(pyrender.shader_program.ShaderProgramCache):
    """pyrender's shader cache, keyed without the GL context.

    pyrender keys programs by ``OpenGL.contextdata.getContext()``, which on OSMesa is a new pointer object on
    every call and never equal to the last one: every frame compiled (and leaked) fresh programs, about
    1 MB and several milliseconds per part. A cache belongs to one renderer and so to one context.
    """

    def __init__(self, shader_dir=None):
        super().__init__(shader_dir=shader_dir)
        self._by_key = {}

    def get_program(self, vertex_shader, fragment_shader, geometry_shader=None, defines=None):
        """The compiled program for these shader files and defines (compiled on first use)."""
        key = (vertex_shader, fragment_shader, geometry_shader, tuple(sorted((defines or {}).items())))
        program = self._by_key.get(key)
        if program is None:
            program = super().get_program(vertex_shader, fragment_shader, geometry_shader, defines)
            self._by_key[key] = program
        return program

    def clear(self):
        """Delete every program."""
        super().clear()
        self._by_key = {}


class LeanRenderer(pyrender.Renderer):
    """pyrender's forward renderer with a configurable sample count, colour-only read-back and lean shaders.

    pyrender always renders 4x multisampled and reads back depth too (converting it to metres in numpy);
    for video frames only colour matters, and MSAA costs llvmpipe a large share of each frame. With
    ``shading="fast"`` the mesh shaders come from ``shaders/`` beside this file (directional Blinn-Phong),
    ``"pbr"`` keeps pyrender's Cook-Torrance shaders.
    """

    def __init__(self, width: int, height: int, msaa: int, shading: str = "fast"):
        super().__init__(width, height)
        self._msaa = int(msaa)
        self._lean_shaders = shading == "fast"
        self.n_directional_lights = 0  # set by the owner once the scene's lights are known
        self._program_cache = ProgramCache(shader_dir=SHADER_DIR if shading == "fast" else None)
        self._pixels = np.empty((height, width, 3), np.uint8)  # read-back target, bottom row first

    def _compute_max_n_lights(self, flags):
        # the lean shader is compiled for exactly the scene's directional lights (see shaders/mesh.frag)
        if self._lean_shaders:
            return [max(1, self.n_directional_lights), 0, 0]
        return super()._compute_max_n_lights(flags)

    def _bind_lighting(self, scene, program, node, flags):
        # pyrender walks scene.light_nodes, a set whose order changes from process to process; the shader
        # sums lights in that order, so float rounding made frames differ between runs. Bind them by name.
        lights = sorted(scene.directional_light_nodes, key=lambda n: n.name or "")
        lights = lights[:self._compute_max_n_lights(flags)[0]]
        program.set_uniform("ambient_light", scene.ambient_light)
        program.set_uniform("n_directional_lights", len(lights))
        program.set_uniform("n_spot_lights", 0)
        program.set_uniform("n_point_lights", 0)
        for i, n in enumerate(lights):
            b = f"directional_lights[{i}]."
            program.set_uniform(b + "direction", -scene.get_pose(n)[:3, 2])
            program.set_uniform(b + "color", n.light.color)
            program.set_uniform(b + "intensity", n.light.intensity)

    def _configure_main_framebuffer(self):
        w, h = self.viewport_width, self.viewport_height
        if self._main_fb is not None and self._main_fb_dims == (w, h):
            return
        self._delete_main_framebuffer()
        self._main_cb, self._main_db = GL.glGenRenderbuffers(2)
        GL.glBindRenderbuffer(GL.GL_RENDERBUFFER, self._main_cb)
        GL.glRenderbufferStorage(GL.GL_RENDERBUFFER, GL.GL_RGBA8, w, h)
        GL.glBindRenderbuffer(GL.GL_RENDERBUFFER, self._main_db)
        GL.glRenderbufferStorage(GL.GL_RENDERBUFFER, GL.GL_DEPTH_COMPONENT24, w, h)
        self._main_fb = _framebuffer(self._main_cb, self._main_db)
        if self._msaa:
            self._main_cb_ms, self._main_db_ms = GL.glGenRenderbuffers(2)
            GL.glBindRenderbuffer(GL.GL_RENDERBUFFER, self._main_cb_ms)
            GL.glRenderbufferStorageMultisample(GL.GL_RENDERBUFFER, self._msaa, GL.GL_RGBA8, w, h)
            GL.glBindRenderbuffer(GL.GL_RENDERBUFFER, self._main_db_ms)
            GL.glRenderbufferStorageMultisample(GL.GL_RENDERBUFFER, self._msaa, GL.GL_DEPTH_COMPONENT24, w, h)
            self._main_fb_ms = _framebuffer(self._main_cb_ms, self._main_db_ms)
        else:
            # pyrender draws into _main_fb_ms; without MSAA that is the single-sample buffer itself
            self._main_fb_ms = self._main_fb
        self._main_fb_dims = (w, h)

    def _delete_main_framebuffer(self):
        fbs = [b for b in {self._main_fb, self._main_fb_ms} if b is not None]
        rbs = [b for b in {self._main_cb, self._main_db, self._main_cb_ms, self._main_db_ms} if b is not None]
        if fbs:
            GL.glDeleteFramebuffers(len(fbs), fbs)
        if rbs:
            GL.glDeleteRenderbuffers(len(rbs), rbs)
        self._main_fb = self._main_cb = self._main_db = None
        self._main_fb_ms = self._main_cb_ms = self._main_db_ms = None
        self._main_fb_dims = (None, None)

    def _read_main_framebuffer(self, scene, flags):
        w, h = self._main_fb_dims
        if self._msaa:
            GL.glBindFramebuffer(GL.GL_READ_FRAMEBUFFER, self._main_fb_ms)
            GL.glBindFramebuffer(GL.GL_DRAW_FRAMEBUFFER, self._main_fb)
            GL.glBlitFramebuffer(0, 0, w, h, 0, 0, w, h, GL.GL_COLOR_BUFFER_BIT, GL.GL_NEAREST)
        GL.glBindFramebuffer(GL.GL_READ_FRAMEBUFFER, self._main_fb)
        GL.glPixelStorei(GL.GL_PACK_ALIGNMENT, 1)
        GL.glReadPixels(0, 0, w, h, GL.GL_RGB, GL.GL_UNSIGNED_BYTE, self._pixels)
        return self._pixels[::-1].copy()  # GL rows run bottom-up


def _framebuffer(color_rb, depth_rb):
    fb = GL.glGenFramebuffers(1)
    GL.glBindFramebuffer(GL.GL_DRAW_FRAMEBUFFER, fb)
    GL.glFramebufferRenderbuffer(GL.GL_DRAW_FRAMEBUFFER, GL.GL_COLOR_ATTACHMENT0, GL.GL_RENDERBUFFER, color_rb)
    GL.glFramebufferRenderbuffer(GL.GL_DRAW_FRAMEBUFFER, GL.GL_DEPTH_ATTACHMENT, GL.GL_RENDERBUFFER, depth_rb)
    status = GL.glCheckFramebufferStatus(GL.GL_DRAW_FRAMEBUFFER)
    if status != GL.GL_FRAMEBUFFER_COMPLETE:
        raise RenderError(f"offscreen framebuffer is incomplete (status 0x{int(status):x})")
    return fb


def upload_vertices(buffer_id: int, data: np.ndarray) -> None:
    """Overwrite the start of an existing GL array buffer with (n, k) float32 ``data`` (C-contiguous)."""
    GL.glBindBuffer(GL.GL_ARRAY_BUFFER, buffer_id)
    GL.glBufferSubData(GL.GL_ARRAY_BUFFER, 0, data.nbytes, data)
    GL.glBindBuffer(GL.GL_ARRAY_BUFFER, 0)
