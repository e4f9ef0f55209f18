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
    """pyrender's shader cache, keyed without the GL context, optionally reading other file names.

    pyrender keys programs by ``OpenGL.contextdata.getContext()``, which on OSMesa is a new pointer object on
    every call and never equal to the last one: every frame compiled (and leaked) fresh programs, about
    1 MB and several milliseconds per part. A cache belongs to one renderer and so to one context.
    ``rename`` maps the file names pyrender asks for (``mesh.vert``, ``mesh.frag``) to the ones to load.
    """

    def __init__(self, shader_dir=None, rename: dict[str, str] | None = None):
        super().__init__(shader_dir=shader_dir)
        self._by_key = {}
        self._rename = dict(rename or {})

    def get_program(self, vertex_shader, fragment_shader, geometry_shader=None, defines=None):
        """The compiled program for these shader files and defines (compiled on first use)."""
        vertex_shader = self._rename.get(vertex_shader, vertex_shader)
        fragment_shader = self._rename.get(fragment_shader, fragment_shader)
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


# shading -> the mesh shader files in shaders/ (None: pyrender's own)
SHADER_FILES = {"skin": {"mesh.vert": "skin.vert", "mesh.frag": "skin.frag"}, "fast": {}, "pbr": None}


class SkinMaterial(pyrender.MetallicRoughnessMaterial):
    """pyrender's material plus the skin shading's per-part uniforms: ``look`` maps the names of the shader's
    ``look.NAME`` uniforms (without the prefix) to floats or 3-vectors, bound with the material for each
    primitive (:meth:`bind`)."""

    def __init__(self, look: dict, **kwargs):
        super().__init__(**kwargs)
        self.look = {k: np.atleast_1d(np.asarray(v, np.float32)) for k, v in look.items()}
        self._locations: dict[int, list] = {}  # program id -> [(location, glUniform*fv, value)]

    def bind(self, program) -> None:
        """Set the look uniforms in ``program`` (bound); their locations are looked up once per program, where
        pyrender's set_uniform asks GL on every call."""
        entry = self._locations.get(program._program_id)
        if entry is None:
            setters = {1: GL.glUniform1fv, 3: GL.glUniform3fv}
            entry = []
            for name, value in self.look.items():
                location = GL.glGetUniformLocation(program._program_id, "look." + name)
                if location != -1:  # a uniform the compiler dropped has no location
                    entry.append((location, setters[value.size], value))
            self._locations[program._program_id] = entry
        for location, setter, value in entry:
            setter(location, 1, value)


class LeanRenderer(pyrender.Renderer):
    """pyrender's forward renderer with a configurable sample count, colour-only read-back and lean shaders.

    pyrender always renders 4x multisampled and reads back depth too (converting it to metres in numpy);
    for video frames only colour matters, and MSAA costs llvmpipe a large share of each frame. The mesh
    shaders come from ``shaders/`` beside this file: ``shading="skin"`` the skin look (``skin.*``: per-part
    uniforms from :class:`SkinMaterial`, baked occlusion in COLOR_0, a hemisphere ambient set in
    :attr:`hemisphere`), ``"fast"`` the lean Blinn-Phong (``mesh.*``); ``"pbr"`` keeps pyrender's
    Cook-Torrance shaders.
    """

    def __init__(self, width: int, height: int, msaa: int, shading: str = "skin"):
        super().__init__(width, height)
        self._msaa = int(msaa)
        files = SHADER_FILES[shading]
        self._lean_shaders = files is not None
        self._skin = shading == "skin"
        self.n_directional_lights = 0  # set by the owner once the scene's lights are known
        # skin shading: (up, sky, ground) float32 (3,) each, world axes and linear colours, and each light's
        # wrap by node name; set by the owner
        self.hemisphere = (np.array([0, 1, 0], np.float32), np.zeros(3, np.float32), np.zeros(3, np.float32))
        self.light_wrap: dict[str, float] = {}
        self._program_cache = ProgramCache(shader_dir=SHADER_DIR if files is not None else None, rename=files)
        self._pixels = np.empty((height, width, 3), np.uint8)  # read-back target, bottom row first

    def _compute_max_n_lights(self, flags):
        # the lean shaders are compiled for exactly the scene's directional lights (see shaders/mesh.frag)
        if self._lean_shaders:
            return [max(1, self.n_directional_lights), 0, 0]
        return super()._compute_max_n_lights(flags)

    def _forward_pass(self, scene, flags, seg_node_map=None):
        self._lit_programs = set()  # skin shading: programs whose lights are bound in this frame
        return super()._forward_pass(scene, flags, seg_node_map)

    def _bind_lighting(self, scene, program, node, flags):
        # pyrender binds every light for every primitive; uniforms stay with their program, so the skin
        # shading binds them once per program and frame (the parts share one program)
        if self._skin:
            if program in self._lit_programs:
                return
            self._lit_programs.add(program)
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
            if self._skin:
                program.set_uniform(b + "wrap", float(self.light_wrap.get(n.name, 1.0)))
        if self._skin:
            up, sky, ground = self.hemisphere
            program.set_uniform("ambient_up", up)
            program.set_uniform("ambient_sky", sky)
            program.set_uniform("ambient_ground", ground)

    def _bind_and_draw_primitive(self, primitive, pose, program, flags):
        if self._skin and isinstance(primitive.material, SkinMaterial):
            primitive.material.bind(program)
        super()._bind_and_draw_primitive(primitive, pose, program, flags)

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


_DEPTH_VERT = """#version 330 core
layout(location = 0) in vec3 position;
uniform mat4 view;  // world -> clip, orthographic along one direction
void main() { gl_Position = view * vec4(position, 1.0); }
"""
_DEPTH_FRAG = """#version 330 core
void main() {}
"""


class DepthViews:
    """Orthographic depth maps of one fixed triangle set, from any direction, in the current GL context.

    For the ambient-occlusion bake (:mod:`fapstream.render.ao`): ``positions`` (N, 3) and ``triangles``
    (T, 3) go into GL once; :meth:`maps` draws them two-sided into ``size`` x ``size`` depth buffers, one
    per view, and reads each back, drawing the next view before handing out a map so that GL's threads
    rasterise it while the caller works on the last one. Use as a context manager: the GL objects are
    freed on exit.
    """

    def __init__(self, positions: np.ndarray, triangles: np.ndarray, size: int):
        from OpenGL.GL import shaders

        self.size = int(size)
        self._n = int(np.asarray(triangles).size)
        self._fbs, self._rbs = [], []
        self._program = shaders.compileProgram(shaders.compileShader(_DEPTH_VERT, GL.GL_VERTEX_SHADER),
                                               shaders.compileShader(_DEPTH_FRAG, GL.GL_FRAGMENT_SHADER))
        self._view_loc = GL.glGetUniformLocation(self._program, "view")
        self._vao = GL.glGenVertexArrays(1)
        GL.glBindVertexArray(self._vao)
        self._vbo, self._ebo = GL.glGenBuffers(2)
        GL.glBindBuffer(GL.GL_ARRAY_BUFFER, self._vbo)
        GL.glBufferData(GL.GL_ARRAY_BUFFER, np.ascontiguousarray(positions, np.float32), GL.GL_STATIC_DRAW)
        GL.glVertexAttribPointer(0, 3, GL.GL_FLOAT, GL.GL_FALSE, 12, None)
        GL.glEnableVertexAttribArray(0)
        GL.glBindBuffer(GL.GL_ELEMENT_ARRAY_BUFFER, self._ebo)
        GL.glBufferData(GL.GL_ELEMENT_ARRAY_BUFFER, np.ascontiguousarray(triangles, np.uint32), GL.GL_STATIC_DRAW)
        GL.glBindVertexArray(0)
        for _ in range(2):  # two targets: one is drawn while the other is read
            rb = GL.glGenRenderbuffers(1)
            self._rbs.append(rb)
            GL.glBindRenderbuffer(GL.GL_RENDERBUFFER, rb)
            GL.glRenderbufferStorage(GL.GL_RENDERBUFFER, GL.GL_DEPTH_COMPONENT32F, self.size, self.size)
            fb = GL.glGenFramebuffers(1)
            self._fbs.append(fb)
            GL.glBindFramebuffer(GL.GL_FRAMEBUFFER, fb)
            GL.glFramebufferRenderbuffer(GL.GL_FRAMEBUFFER, GL.GL_DEPTH_ATTACHMENT, GL.GL_RENDERBUFFER, rb)
            GL.glDrawBuffer(GL.GL_NONE)
            GL.glReadBuffer(GL.GL_NONE)
            status = GL.glCheckFramebufferStatus(GL.GL_FRAMEBUFFER)
            if status != GL.GL_FRAMEBUFFER_COMPLETE:
                self.delete()
                raise RenderError(f"depth framebuffer for the ambient-occlusion bake is incomplete "
                                  f"(status 0x{int(status):x})")
        GL.glBindFramebuffer(GL.GL_FRAMEBUFFER, 0)
        self._depth = [np.empty((self.size, self.size), np.float32) for _ in range(2)]

    def _draw(self, view: np.ndarray, slot: int) -> None:
        GL.glBindFramebuffer(GL.GL_FRAMEBUFFER, self._fbs[slot])
        GL.glViewport(0, 0, self.size, self.size)
        GL.glDisable(GL.GL_CULL_FACE)  # an occluder shades whichever side faces the light
        GL.glEnable(GL.GL_DEPTH_TEST)
        GL.glDepthMask(GL.GL_TRUE)
        GL.glDepthFunc(GL.GL_LESS)
        GL.glClearDepth(1.0)
        GL.glClear(GL.GL_DEPTH_BUFFER_BIT)
        GL.glUseProgram(self._program)
        GL.glUniformMatrix4fv(self._view_loc, 1, GL.GL_TRUE, np.ascontiguousarray(view, np.float32))
        GL.glBindVertexArray(self._vao)
        GL.glDrawElements(GL.GL_TRIANGLES, self._n, GL.GL_UNSIGNED_INT, None)
        GL.glBindVertexArray(0)
        GL.glUseProgram(0)
        GL.glFlush()  # start rasterising now

    def _read(self, slot: int) -> np.ndarray:
        GL.glBindFramebuffer(GL.GL_FRAMEBUFFER, self._fbs[slot])
        GL.glPixelStorei(GL.GL_PACK_ALIGNMENT, 4)
        GL.glReadPixels(0, 0, self.size, self.size, GL.GL_DEPTH_COMPONENT, GL.GL_FLOAT, self._depth[slot])
        return self._depth[slot]

    def maps(self, views):
        """For each (4, 4) world-to-clip view, yield the (size, size) float32 window depths 0..1 (1 = nothing
        drawn), row 0 at the bottom; a map is overwritten two views later."""
        views = list(views)
        if views:
            self._draw(views[0], 0)
        for k in range(len(views)):
            if k + 1 < len(views):
                self._draw(views[k + 1], (k + 1) % 2)
            yield self._read(k % 2)
        GL.glBindFramebuffer(GL.GL_FRAMEBUFFER, 0)

    def delete(self) -> None:
        """Free the GL objects (safe to call twice)."""
        if self._fbs:
            GL.glDeleteFramebuffers(len(self._fbs), self._fbs)
        if self._rbs:
            GL.glDeleteRenderbuffers(len(self._rbs), self._rbs)
        if getattr(self, "_vbo", None):
            GL.glDeleteBuffers(2, [self._vbo, self._ebo])
        if getattr(self, "_vao", None):
            GL.glDeleteVertexArrays(1, [self._vao])
        if getattr(self, "_program", None):
            GL.glDeleteProgram(self._program)
        self._fbs, self._rbs = [], []
        self._vbo = self._vao = self._program = None

    def __enter__(self) -> "DepthViews":
        return self

    def __exit__(self, *exc) -> None:
        self.delete()


def upload_vertices(buffer_id: int, data: np.ndarray) -> None:
    """Overwrite the start of an existing GL array buffer with (n, k) float32 ``data`` (C-contiguous)."""
    GL.glBindBuffer(GL.GL_ARRAY_BUFFER, buffer_id)
    GL.glBufferSubData(GL.GL_ARRAY_BUFFER, 0, data.nbytes, data)
    GL.glBindBuffer(GL.GL_ARRAY_BUFFER, 0)


def buffer_size(buffer_id: int) -> int:
    """Bytes GL holds in an array buffer."""
    GL.glBindBuffer(GL.GL_ARRAY_BUFFER, buffer_id)
    size = int(GL.glGetBufferParameteriv(GL.GL_ARRAY_BUFFER, GL.GL_BUFFER_SIZE))
    GL.glBindBuffer(GL.GL_ARRAY_BUFFER, 0)
    return size
