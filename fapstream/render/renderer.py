"""The offscreen renderer: fixed topology in GL buffers, per frame only positions and normals change.

Each part's vertex buffer holds one row per vertex: position and normal (rewritten every frame), and with
the skin shading four more floats, pyrender's COLOR_0, whose red channel is the baked ambient occlusion
(:mod:`.ao`, set once); the upload rewrites whole rows, so the layout stays the one pyrender made.
"""

from __future__ import annotations

import logging
import threading
import time
import weakref

import numpy as np

from ..errors import ConfigError, RenderError
from . import ao as ao_bake
from . import gl
from .camera import CameraView, resolve_camera
from .lights import HEMISPHERE, light_pose, preset
from .materials import Material, material_for
from .normals import VertexNormals
from .settings import RenderSettings

log = logging.getLogger("fapstream.render")

_open_lock = threading.Lock()
_open_renderer: "weakref.ref[Renderer] | None" = None  # one GL context per process


def renderer_is_open() -> bool:
    """True if this process has an open :class:`Renderer` (there can be only one)."""
    with _open_lock:
        return _open_renderer is not None and _open_renderer() is not None


class _Part:
    """One drawable part: the vertices it uses (global ids), its rows in the upload buffer and its material."""

    def __init__(self, name: str, material: Material, vertex_ids: np.ndarray, local_faces: np.ndarray, row0: int,
                 index: int = 0):
        self.name = name
        self.index = index  # into the renderer's part_names
        self.material = material
        self.vertex_ids = vertex_ids  # (n,) indices into the full vertex array
        self.local_faces = local_faces  # (t, 3) uint32 indices into vertex_ids
        self.rows = slice(row0, row0 + len(vertex_ids))
        self.buffer_id: int | None = None


def split_parts(faces: np.ndarray, face_part: np.ndarray, part_names: tuple[str, ...], materials=None,
                glints: bool = False) -> list[_Part]:
    """Group (T, 3) triangles by part into drawable parts with compact local indices; hidden parts are dropped,
    except, with ``glints``, the glint parts (a material's ``glint``), which come after every other part."""
    drawn = []
    for p, name in enumerate(part_names):
        material = material_for(name, materials)
        mask = face_part == p
        if mask.any() and (material.visible or (glints and material.glint)):
            drawn.append((not material.visible, p, name, material, mask))
    parts = []
    row = 0
    for _, p, name, material, mask in sorted(drawn, key=lambda d: d[:2]):  # glints last, else part order
        tri = faces[mask]
        ids, local = np.unique(tri.ravel(), return_inverse=True)
        parts.append(_Part(name, material, ids, local.reshape(-1, 3).astype(np.uint32), row, p))
        row += len(ids)
    return parts


def winding_is_consistent(faces: np.ndarray) -> bool:
    """True if no directed edge of the (T, 3) triangles occurs twice: neighbours then traverse their shared
    edge in opposite directions, which is what consistent winding means (non-manifold edges also fail)."""
    f = np.asarray(faces, np.int64)
    a = f.ravel()
    b = f[:, [1, 2, 0]].ravel()
    directed = np.sort(a * (int(f.max()) + 1) + b)
    return not bool((directed[1:] == directed[:-1]).any())


def _warn_if_inconsistent_winding(faces: np.ndarray, culling: bool) -> None:
    """Log a warning if neighbouring triangles are wound in opposite directions (normals would cancel)."""
    if not winding_is_consistent(faces):
        log.warning("mesh triangles are not wound consistently: vertex normals cancel where neighbours disagree "
                    "(dark patches)%s; fix the mesh, e.g. trimesh.repair.fix_winding",
                    " and back-face culling drops the flipped triangles" if culling else "")


def _close_gl(state: dict) -> None:
    """Free the GL objects and context in ``state`` (safe to call twice, and from a finaliser)."""
    global _open_renderer
    renderer, ctx = state.pop("renderer", None), state.pop("ctx", None)
    try:
        if ctx is not None:
            ctx.make_current()
        if renderer is not None:
            renderer.delete()
    except Exception as e:  # closing must not mask the error that made us close
        log.debug("error freeing GL objects: %r", e)
    finally:
        if ctx is not None:
            try:
                ctx.delete_context()
            except Exception as e:
                log.debug("error deleting GL context: %r", e)
        with _open_lock:
            if state.get("owner_slot"):
                _open_renderer = None
                state["owner_slot"] = False


class Renderer:
    """Renders a triangle mesh with a fixed topology for a stream of vertex positions, offscreen.

    ``faces`` (T, 3) int, ``neutral`` (V, 3) float: the topology and the rest pose the camera is framed on.
    ``face_part`` (T,) int indexes ``part_names`` (default: every triangle is skin). ``frame_vertices`` are
    the vertex indices the automatic camera frames (default all). One renderer may be open per process;
    use it as a context manager or call :meth:`close`.
    """

    def __init__(self, faces: np.ndarray, neutral: np.ndarray, face_part: np.ndarray | None = None,
                 part_names: tuple[str, ...] = ("skin",), settings: RenderSettings | None = None,
                 frame_vertices: np.ndarray | None = None):
        global _open_renderer
        settings = (settings or RenderSettings()).check()
        self.settings = settings
        faces = np.asarray(faces)
        neutral = np.asarray(neutral, dtype=np.float64)
        if neutral.ndim != 2 or neutral.shape[1] != 3 or len(neutral) == 0:
            raise ConfigError(f"neutral must be (V, 3) vertex positions, got {neutral.shape}")
        if faces.ndim != 2 or faces.shape[1] != 3 or len(faces) == 0:
            raise ConfigError(f"faces must be (T, 3) triangles, got {faces.shape}")
        if not np.issubdtype(faces.dtype, np.integer):
            raise ConfigError(f"faces must be integers, got {faces.dtype}")
        V = len(neutral)
        if faces.min() < 0 or faces.max() >= V:
            raise ConfigError(f"face indices must be in 0..{V - 1}")
        if not np.isfinite(neutral).all():
            raise ConfigError("neutral has non-finite coordinates")
        part_names = tuple(part_names)
        if face_part is None:
            face_part = np.zeros(len(faces), np.int64)
        face_part = np.asarray(face_part)
        if face_part.shape != (len(faces),):
            raise ConfigError(f"face_part must be (T,) = ({len(faces)},), got {face_part.shape}")
        if face_part.min() < 0 or face_part.max() >= len(part_names):
            raise ConfigError(f"face_part values must index part_names ({len(part_names)} names)")
        if frame_vertices is not None:
            frame_vertices = np.asarray(frame_vertices)
            if frame_vertices.dtype == bool:
                frame_vertices = np.flatnonzero(frame_vertices)
            if frame_vertices.size and (frame_vertices.min() < 0 or frame_vertices.max() >= V):
                raise ConfigError(f"frame_vertices must be vertex indices in 0..{V - 1}")
        self.n_vertices = V
        self.n_faces = len(faces)
        self.part_names = part_names

        self._parts = split_parts(faces, face_part, part_names, settings.materials, glints=settings.shading == "skin")
        if not any(p.material.visible for p in self._parts):
            raise ConfigError("nothing to draw: every part is hidden or empty")
        _warn_if_inconsistent_winding(faces, settings.cull_back_faces)
        rows = np.concatenate([p.vertex_ids for p in self._parts])  # (R,) upload order
        self._rows = rows
        self._normals = VertexNormals(faces, V, weighting=settings.normals, rows=rows)
        self._skin = settings.shading == "skin"
        # (R, 6): position, normal, as the VBOs lay them out; skin shading (R, 10): + COLOR_0 (occlusion, 1, 1, 1)
        self._vbuf = np.ones((len(rows), 10 if self._skin else 6), np.float32)
        self._faces, self._face_part = faces, face_part  # for the occlusion bake once GL is open
        w, h = settings.size
        self.camera: CameraView = resolve_camera(settings.camera, neutral, frame_vertices, w / h)

        with _open_lock:
            other = _open_renderer() if _open_renderer is not None else None
            if other is not None:
                raise RenderError("a Renderer is already open in this process; close it first "
                                  "(one GL context per process — use worker processes to render in parallel)")
            self._state: dict = {"owner_slot": True}
            _open_renderer = weakref.ref(self)
        self._finalizer = weakref.finalize(self, _close_gl, self._state)
        try:
            self._platform = gl.select_platform(settings.gl)
            self._open_gl(neutral)
        except BaseException:
            self.close()
            raise

    def _open_gl(self, neutral: np.ndarray) -> None:
        t0 = time.perf_counter()
        from . import backend  # noqa: PLC0415 - imports pyrender, only now that the platform is fixed

        pyrender = backend.pyrender
        s = self.settings
        w, h = s.size
        ctx = backend.create_context(self._platform, w, h)
        self._state["ctx"] = ctx
        info = backend.gl_info()
        if s.msaa > int(info["max_samples"]):
            raise RenderError(f"render.msaa={s.msaa}: this GL ({info['renderer']}) supports at most "
                              f"{info['max_samples']} samples")
        renderer = backend.LeanRenderer(w, h, s.msaa, s.shading)
        self._state["renderer"] = renderer
        self._ctx, self._lean, self._backend = ctx, renderer, backend

        scene = pyrender.Scene(bg_color=tuple(s.background) + (1.0,), ambient_light=(s.ambient,) * 3)
        self._fill_buffer(neutral)
        if self._skin and s.ambient_occlusion:
            self._vbuf[:, 6] = self._bake_occlusion(neutral)
        primitives = []
        for part in self._parts:
            m = part.material
            glint = not m.visible  # a glint part: its highlights only, blended over what is behind
            kw = dict(baseColorFactor=m.linear_rgba(), metallicFactor=m.metallic, roughnessFactor=m.roughness,
                      alphaMode="BLEND" if glint else "OPAQUE", doubleSided=not s.cull_back_faces, name=part.name)
            data = self._vbuf[part.rows]
            if self._skin:
                wrap = np.array(m.wrap())
                look = {"wrap": wrap, "wrap_norm": 1.0 / (1.0 + wrap), "specular": m.specular, "ao": m.ao,
                        "glint": float(glint)}
                mat = backend.SkinMaterial(look, **kw)
                primitives.append(pyrender.Primitive(positions=data[:, :3], normals=data[:, 3:6], color_0=data[:, 6:],
                                                     indices=part.local_faces, material=mat, mode=4))
            else:
                mat = pyrender.MetallicRoughnessMaterial(**kw)
                primitives.append(pyrender.Primitive(positions=data[:, :3], normals=data[:, 3:6],
                                                     indices=part.local_faces, material=mat, mode=4))
        scene.add(pyrender.Mesh(primitives, name="mesh"))
        cam = self.camera
        scene.add(pyrender.PerspectiveCamera(yfov=cam.yfov, aspectRatio=cam.aspect, znear=cam.znear,
                                             zfar=cam.zfar), pose=cam.pose)
        for k, spec in enumerate(preset(s.lights)):
            light = pyrender.DirectionalLight(color=spec.color, intensity=spec.intensity * s.light_intensity,
                                              name=spec.name)
            # node names fix the order lights are bound in (see LeanRenderer._bind_lighting)
            scene.add(light, name=f"light-{k}-{spec.name}", pose=light_pose(spec.toward, cam.pose))
            renderer.light_wrap[f"light-{k}-{spec.name}"] = spec.wrap
        self._scene = scene
        renderer.n_directional_lights = len(scene.directional_light_nodes)
        sky, ground = HEMISPHERE[s.lights]
        renderer.hemisphere = (cam.pose[:3, 1].astype(np.float32), np.float32(s.ambient) * np.float32(sky),
                               np.float32(s.ambient) * np.float32(ground))
        self._flags = pyrender.RenderFlags.OFFSCREEN
        if not s.cull_back_faces:
            self._flags |= pyrender.RenderFlags.SKIP_CULL_FACES
        # the first render puts the primitives into GL; after that only their vertex buffers are rewritten
        renderer.render(scene, self._flags)
        for part, prim in zip(self._parts, primitives, strict=True):
            part.buffer_id = prim._buffers[0]  # pyrender's interleaved position+normal(+COLOR_0) VBO
            if len(prim.positions) * self._vbuf.shape[1] * 4 != backend.buffer_size(part.buffer_id):
                raise RenderError(f"internal error: part {part.name}'s vertex buffer is not the layout uploaded")
        log.info("renderer ready: %s, %s, %dx%d, msaa %s, %d vertices, %d triangles in %d parts (%.2f s)",
                 self._platform, info["renderer"], w, h, s.msaa or "off", self.n_vertices, self.n_faces,
                 len(self._parts), time.perf_counter() - t0)

    def _bake_occlusion(self, neutral: np.ndarray) -> np.ndarray:
        """(R,) baked ambient occlusion of the upload rows (:mod:`.ao`): each part within its ``ao_group``;
        glint parts receive occlusion but cast none (they are see-through)."""
        groups = sorted({p.material.ao_group for p in self._parts})
        receiver = np.full(len(self._faces), -1, np.int16)
        row_group = np.empty(len(self._rows), np.int64)
        for p in self._parts:
            g = groups.index(p.material.ao_group)
            receiver[self._face_part == p.index] = g
            row_group[p.rows] = g
        occluder = receiver.copy()
        for p in self._parts:
            if not p.material.visible:
                occluder[self._face_part == p.index] = -1
        values = ao_bake.baked(self._faces, neutral, occluder, receiver, self._backend.DepthViews)
        return values[row_group, self._rows]

    @property
    def ambient_occlusion(self) -> np.ndarray | None:
        """(V,) the baked occlusion each vertex renders with (1 = open; a vertex in several parts: the last
        part's), or None when the shading uses none."""
        if not (self._skin and self.settings.ambient_occlusion):
            return None
        out = np.ones(self.n_vertices, np.float32)
        out[self._rows] = self._vbuf[:, 6]
        return out

    @property
    def platform(self) -> str:
        """The GL platform in use ('egl' or 'osmesa')."""
        return self._platform

    @property
    def size(self) -> tuple[int, int]:
        """(width, height) of the frames."""
        return self.settings.size

    def _fill_buffer(self, positions: np.ndarray) -> None:
        p = np.asarray(positions, dtype=np.float32)
        self._vbuf[:, :3] = np.take(p, self._rows, axis=0)
        self._normals(p, out=self._vbuf[:, 3:6])

    def render(self, positions: np.ndarray) -> np.ndarray:
        """(H, W, 3) uint8 RGB image of the mesh with (V, 3) vertex ``positions``."""
        if "renderer" not in self._state:
            raise RenderError("render() on a closed Renderer")
        positions = np.asarray(positions)
        if positions.shape != (self.n_vertices, 3):
            raise ConfigError(f"positions must be ({self.n_vertices}, 3), got {positions.shape}")
        if not np.isfinite(positions).all():
            raise RenderError("positions contain NaN or infinite coordinates")
        self._fill_buffer(positions)
        self._ctx.make_current()
        upload = self._backend.upload_vertices
        for part in self._parts:
            upload(part.buffer_id, self._vbuf[part.rows])
        return self._lean.render(self._scene, self._flags)

    def close(self) -> None:
        """Free the GL context and buffers; safe to call more than once."""
        self._finalizer()

    @property
    def closed(self) -> bool:
        """True once :meth:`close` has run."""
        return not self._finalizer.alive

    def __enter__(self) -> "Renderer":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
