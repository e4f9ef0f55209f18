"""GL platform selection: the one place that sets ``PYOPENGL_PLATFORM`` and imports pyrender.

PyOpenGL binds its platform (EGL, OSMesa, GLX...) the first time ``OpenGL.platform`` is imported and can
never switch afterwards, so the choice is made here, once per process, before anything imports OpenGL.
Every other module of ``fapstream.render`` gets pyrender through :func:`load_pyrender`.

``auto`` honours an existing ``PYOPENGL_PLATFORM``; otherwise it probes EGL (headless, surfaceless, the
fast path on Mesa) with a throw-away context made through ctypes, which costs a few milliseconds and does
not touch PyOpenGL, and falls back to OSMesa.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import logging
import os
import sys
import threading

from ..errors import ConfigError, RenderError

log = logging.getLogger("fapstream.render")

PLATFORMS = ("egl", "osmesa")  # in the order auto tries them
CHOICES = ("auto",) + PLATFORMS

_lock = threading.Lock()
_selected: str | None = None  # platform fixed for this process, once chosen


def selected_platform() -> str | None:
    """The GL platform this process has committed to, or None if none was chosen yet."""
    return _selected


def _normalise(requested: str | None) -> str:
    name = "auto" if requested is None else str(requested).strip().lower()
    if name not in CHOICES:
        raise ConfigError(f"render.gl: {requested!r} is not a GL platform; choose one of {', '.join(CHOICES)}")
    return name


def _opengl_bound_platform() -> str | None:
    """Which platform an already-imported PyOpenGL is bound to ('egl', 'osmesa', 'other'), None if not imported."""
    mod = sys.modules.get("OpenGL.platform")
    if mod is None or getattr(mod, "PLATFORM", None) is None:
        return None
    name = type(mod.PLATFORM).__name__.lower()
    for p in PLATFORMS:
        if p in name:
            return p
    return "other"


def _load_lib(names: tuple[str, ...]) -> ctypes.CDLL:
    errors = []
    for name in names:
        path = ctypes.util.find_library(name) if "." not in name else name
        if not path:
            errors.append(f"{name}: not found")
            continue
        try:
            return ctypes.CDLL(path)
        except OSError as e:
            errors.append(f"{path}: {e}")
    raise OSError("; ".join(errors))


def _probe_egl() -> None:
    """Create and destroy an OpenGL 4.1 core EGL context the way pyrender will; raise OSError if that fails."""
    egl = _load_lib(("libEGL.so.1", "EGL"))
    vp = ctypes.c_void_p
    egl.eglGetProcAddress.restype = vp
    egl.eglGetProcAddress.argtypes = [ctypes.c_char_p]
    egl.eglGetDisplay.restype = vp
    egl.eglGetDisplay.argtypes = [vp]
    egl.eglInitialize.argtypes = [vp, ctypes.POINTER(ctypes.c_int), ctypes.POINTER(ctypes.c_int)]
    egl.eglChooseConfig.argtypes = [vp, ctypes.POINTER(ctypes.c_int), ctypes.POINTER(vp), ctypes.c_int,
                                    ctypes.POINTER(ctypes.c_int)]
    egl.eglBindAPI.argtypes = [ctypes.c_uint]
    egl.eglCreateContext.restype = vp
    egl.eglCreateContext.argtypes = [vp, vp, vp, ctypes.POINTER(ctypes.c_int)]
    egl.eglDestroyContext.argtypes = [vp, vp]
    egl.eglTerminate.argtypes = [vp]
    egl.eglGetError.restype = ctypes.c_int

    display = None
    query_addr = egl.eglGetProcAddress(b"eglQueryDevicesEXT")
    platform_addr = egl.eglGetProcAddress(b"eglGetPlatformDisplayEXT")
    if query_addr and platform_addr:
        # same display pyrender picks: the first EGL device, no X server needed
        query = ctypes.CFUNCTYPE(ctypes.c_uint, ctypes.c_int, ctypes.POINTER(vp), ctypes.POINTER(ctypes.c_int))(
            query_addr)
        get_platform_display = ctypes.CFUNCTYPE(vp, ctypes.c_uint, vp, vp)(platform_addr)
        n = ctypes.c_int(0)
        if not query(0, None, ctypes.byref(n)) or n.value < 1:
            raise OSError("EGL reports no devices")
        devices = (vp * n.value)()
        query(n.value, devices, ctypes.byref(n))
        display = get_platform_display(0x313F, devices[0], None)  # EGL_PLATFORM_DEVICE_EXT
    else:
        display = egl.eglGetDisplay(None)
    if not display:
        raise OSError("no EGL display")
    major, minor = ctypes.c_int(), ctypes.c_int()
    if not egl.eglInitialize(display, ctypes.byref(major), ctypes.byref(minor)):
        raise OSError(f"eglInitialize failed (error 0x{egl.eglGetError():x})")
    try:
        attrs = (ctypes.c_int * 17)(0x3033, 0x0001,  # EGL_SURFACE_TYPE, EGL_PBUFFER_BIT
                                    0x3022, 8, 0x3024, 8, 0x3023, 8,  # blue, red, green sizes
                                    0x3025, 24,  # EGL_DEPTH_SIZE
                                    0x303F, 0x308E,  # EGL_COLOR_BUFFER_TYPE, EGL_RGB_BUFFER
                                    0x3040, 0x0008,  # EGL_RENDERABLE_TYPE, EGL_OPENGL_BIT
                                    0x3042, 0x0008,  # EGL_CONFORMANT, EGL_OPENGL_BIT
                                    0x3038)  # EGL_NONE
        config = vp()
        count = ctypes.c_int(0)
        if not egl.eglChooseConfig(display, attrs, ctypes.byref(config), 1, ctypes.byref(count)) or count.value < 1:
            raise OSError("no EGL config with OpenGL, RGB8 and 24-bit depth")
        if not egl.eglBindAPI(0x30A2):  # EGL_OPENGL_API
            raise OSError("eglBindAPI(EGL_OPENGL_API) failed")
        ctx_attrs = (ctypes.c_int * 7)(0x3098, 4, 0x30FB, 1,  # context major 4, minor 1
                                       0x30FD, 0x0001,  # profile mask: core
                                       0x3038)
        ctx = egl.eglCreateContext(display, config, None, ctx_attrs)
        if not ctx:
            raise OSError(f"eglCreateContext (OpenGL 4.1 core) failed (error 0x{egl.eglGetError():x})")
        egl.eglDestroyContext(display, ctx)
    finally:
        egl.eglTerminate(display)


def _probe_osmesa() -> None:
    """Create and destroy an OpenGL 3.3 core OSMesa context; raise OSError if that fails."""
    lib = _load_lib(("OSMesa", "libOSMesa.so.8", "libOSMesa.so.6"))
    if not hasattr(lib, "OSMesaCreateContextAttribs"):
        raise OSError("libOSMesa has no OSMesaCreateContextAttribs (too old for a core profile)")
    lib.OSMesaCreateContextAttribs.restype = ctypes.c_void_p
    lib.OSMesaCreateContextAttribs.argtypes = [ctypes.POINTER(ctypes.c_int), ctypes.c_void_p]
    lib.OSMesaDestroyContext.argtypes = [ctypes.c_void_p]
    attrs = (ctypes.c_int * 11)(0x22, 0x1908,  # OSMESA_FORMAT, OSMESA_RGBA
                                0x30, 24,  # OSMESA_DEPTH_BITS
                                0x33, 0x34,  # OSMESA_PROFILE, OSMESA_CORE_PROFILE
                                0x36, 3, 0x37, 3,  # context version 3.3
                                0)
    ctx = lib.OSMesaCreateContextAttribs(attrs, None)
    if not ctx:
        raise OSError("OSMesaCreateContextAttribs (OpenGL 3.3 core) failed")
    lib.OSMesaDestroyContext(ctx)


_PROBES = {"egl": _probe_egl, "osmesa": _probe_osmesa}


def probe(platform: str) -> str | None:
    """Try a platform without committing to it: None if it works, else the reason it does not."""
    try:
        _PROBES[platform]()
    except Exception as e:  # a probe must never take the process down with an odd exception type
        return str(e) or type(e).__name__
    return None


def _decide(name: str) -> tuple[str, str]:
    """The platform ``name`` ('auto' or explicit) resolves to in this process, and why; commits nothing."""
    env = os.environ.get("PYOPENGL_PLATFORM", "").strip().lower() or None
    bound = _opengl_bound_platform()
    if name != "auto":
        if bound is not None and bound != name:
            raise RenderError(f"gl={name!r} requested, but OpenGL is already bound to {bound!r} in this process")
        if env is not None and env != name and bound is None:
            log.warning("gl=%s overrides PYOPENGL_PLATFORM=%s from the environment", name, env)
        reason = probe(name) if bound is None else None
        if reason is not None:
            raise RenderError(f"GL platform {name!r} does not work here: {reason}")
        return name, "requested"
    if bound is not None:
        if bound == "other":
            raise RenderError("OpenGL was imported before fapstream.render chose a GL platform and is bound to a "
                              "windowing platform; import fapstream.render first or set PYOPENGL_PLATFORM=egl|osmesa")
        return bound, "OpenGL was already imported with it"
    if env is not None:
        if env not in PLATFORMS:
            raise RenderError(f"PYOPENGL_PLATFORM={env!r} is set, but fapstream renders only with "
                              f"{' or '.join(PLATFORMS)}")
        return env, "PYOPENGL_PLATFORM is set"
    reasons = {}
    for candidate in PLATFORMS:
        reason = probe(candidate)
        if reason is None:
            why = "probed" if not reasons else f"probed; {', '.join(reasons)} unavailable"
            return candidate, why
        reasons[candidate] = reason
        log.info("GL platform %s unavailable: %s", candidate, reason)
    tried = "; ".join(f"{k}: {v}" for k, v in reasons.items())
    raise RenderError(f"no offscreen GL platform works (tried {tried}); install Mesa's EGL "
                      "(libegl1, libgl1-mesa-dri) or OSMesa (libosmesa6)")


def _already_selected(name: str) -> str:
    """The committed platform if ``name`` is compatible with it; else the error (a process cannot switch)."""
    if name in ("auto", _selected):
        return _selected
    raise RenderError(f"GL platform {_selected!r} is already initialised in this process; "
                      f"cannot switch to {name!r} (render in a new process instead)")


def resolve_platform(requested: str | None = "auto") -> str:
    """The platform :func:`select_platform` would use for ``requested``, without committing this process."""
    name = _normalise(requested)
    with _lock:
        if _selected is not None:
            return _already_selected(name)
        return _decide(name)[0]


def select_platform(requested: str | None = "auto") -> str:
    """Commit this process to a GL platform ('auto', 'egl' or 'osmesa') and return the one in use."""
    global _selected
    name = _normalise(requested)
    with _lock:
        if _selected is not None:
            return _already_selected(name)
        chosen, why = _decide(name)
        os.environ["PYOPENGL_PLATFORM"] = chosen
        _selected = chosen
    log.info("GL platform: %s (%s)", chosen, why)
    return chosen


def load_pyrender(requested: str | None = "auto"):
    """Select the platform (see :func:`select_platform`) and return the imported ``pyrender`` module."""
    select_platform(requested)
    import pyrender  # noqa: PLC0415 - must follow the platform choice

    return pyrender
