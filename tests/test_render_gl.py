"""GL platform choice (one per process, so each case runs in a fresh interpreter) and cross-process determinism."""

import json
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from fapstream.render import gl


def run_py(code: str, env: dict | None = None, check: bool = True) -> subprocess.CompletedProcess:
    """Run ``code`` in a fresh interpreter without PYOPENGL_PLATFORM unless ``env`` sets it."""
    e = {k: v for k, v in os.environ.items() if k != "PYOPENGL_PLATFORM"}
    e.update(env or {})
    proc = subprocess.run([sys.executable, "-c", textwrap.dedent(code)], capture_output=True, text=True, env=e)
    if check and proc.returncode != 0:
        raise AssertionError(f"subprocess failed:\n{proc.stdout}\n{proc.stderr}")
    return proc


RENDER_SNIPPET = """
import logging, sys, json, numpy as np
logging.basicConfig(level=logging.INFO, stream=sys.stderr)
from fapstream.render import Renderer, RenderSettings
from fapstream.testing import sphere_mesh, WobbleSource
faces, verts = sphere_mesh(3)
with Renderer(faces, verts, settings=RenderSettings(width=128, height=96, gl={gl!r})) as r:
    img = r.render(WobbleSource(verts, 10).positions(7))
    np.save({out!r}, img)
    print(json.dumps({{"platform": r.platform}}))
"""


def render_in_subprocess(tmp_path, name, gl="auto", env=None):
    out = str(tmp_path / f"{name}.npy")
    proc = run_py(RENDER_SNIPPET.format(gl=gl, out=out), env=env)
    return json.loads(proc.stdout.strip().splitlines()[-1])["platform"], np.load(out), proc.stderr


def test_importing_the_package_does_not_import_opengl():
    proc = run_py("""
        import sys, fapstream.render, fapstream.render.clip, fapstream.testing
        print(sorted(m for m in ("OpenGL", "pyrender") if m in sys.modules))
    """)
    assert proc.stdout.strip() == "[]"


@pytest.mark.slow
def test_auto_picks_a_working_platform_and_logs_it(tmp_path):
    platform, img, log = render_in_subprocess(tmp_path, "auto")
    assert platform in gl.PLATFORMS
    assert f"GL platform: {platform}" in log
    if gl.probe("egl") is None:
        assert platform == "egl"
        assert "(probed)" in log  # EGL first when it works
    assert img.shape == (96, 128, 3)


@pytest.mark.slow
@pytest.mark.skipif(gl.probe("osmesa") is not None, reason="OSMesa is not installed")
def test_existing_pyopengl_platform_is_honoured_and_platforms_agree(tmp_path):
    platform, img_osmesa, log = render_in_subprocess(tmp_path, "osmesa", env={"PYOPENGL_PLATFORM": "osmesa"})
    assert platform == "osmesa"
    assert "PYOPENGL_PLATFORM is set" in log
    if gl.probe("egl") is None:
        platform, img_egl, _ = render_in_subprocess(tmp_path, "egl", gl="egl")
        assert platform == "egl"
        # both are Mesa llvmpipe here: with MSAA off the pictures agree (fapstream.testing's tolerance covers
        # other Mesa builds)
        diff = np.abs(img_egl.astype(int) - img_osmesa).max(axis=2)
        assert (diff > 8).mean() < 0.002


@pytest.mark.slow
def test_renders_are_identical_across_processes_and_hash_seeds(tmp_path):
    _, a, _ = render_in_subprocess(tmp_path, "a", env={"PYTHONHASHSEED": "1"})
    _, b, _ = render_in_subprocess(tmp_path, "b", env={"PYTHONHASHSEED": "2"})
    _, c, _ = render_in_subprocess(tmp_path, "c", env={"PYTHONHASHSEED": "3"})
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(a, c)


def test_switching_platform_in_one_process_is_a_clear_error():
    proc = run_py("""
        from fapstream.render import select_platform
        from fapstream.errors import RenderError
        first = select_platform("auto")
        other = "osmesa" if first == "egl" else "egl"
        assert select_platform("auto") == first and select_platform(first) == first
        try:
            select_platform(other)
        except RenderError as e:
            print(e)
    """)
    assert "already initialised in this process" in proc.stdout
    assert "cannot switch" in proc.stdout


def test_no_working_platform_names_what_was_tried():
    proc = run_py("""
        from fapstream.render import gl
        from fapstream.errors import RenderError
        def broken(name):
            def probe():
                raise OSError(f"lib{name} missing")
            return probe
        gl._PROBES.update(egl=broken("EGL"), osmesa=broken("OSMesa"))
        try:
            gl.select_platform("auto")
        except RenderError as e:
            print(e)
        try:
            gl.select_platform("osmesa")
        except RenderError as e:
            print(e)
    """)
    lines = proc.stdout.strip().splitlines()
    assert "tried egl: libEGL missing; osmesa: libOSMesa missing" in lines[0]
    assert "'osmesa' does not work here: libOSMesa missing" in lines[1]


def test_falls_back_to_osmesa_when_egl_fails():
    proc = run_py("""
        from fapstream.render import gl
        def broken():
            raise OSError("no EGL device")
        gl._PROBES["egl"] = broken
        print(gl.select_platform("auto"))
    """)
    expected = "osmesa" if gl.probe("osmesa") is None else None
    if expected:
        assert proc.stdout.strip() == "osmesa"


def test_unknown_platform_names_are_config_errors():
    from fapstream.errors import ConfigError

    with pytest.raises(ConfigError, match="'glx' is not a GL platform"):
        gl.select_platform("glx")
    proc = run_py("""
        from fapstream.render import gl
        try:
            gl.select_platform("auto")
        except Exception as e:
            print(type(e).__name__, e)
    """, env={"PYOPENGL_PLATFORM": "glx"})
    assert "RenderError" in proc.stdout
    assert "PYOPENGL_PLATFORM='glx'" in proc.stdout


@pytest.mark.slow
@pytest.mark.skipif(gl.probe("osmesa") is not None, reason="OSMesa is not installed")
def test_osmesa_renders_do_not_leak():
    # pyrender's shader cache never hit on OSMesa (its context key changes on every call), compiling and
    # leaking programs every frame; the renderer's own cache fixes that
    proc = run_py("""
        from fapstream.render import Renderer, RenderSettings
        from fapstream.testing import parts_mesh
        def rss_mb():
            return int(open("/proc/self/statm").read().split()[1]) * 4096 / 2**20
        names = ("skin", "lips", "teeth")
        faces, verts, part = parts_mesh(names)
        with Renderer(faces, verts, part, names, settings=RenderSettings(width=64, height=48)) as r:
            r.render(verts)
            before = rss_mb()
            for _ in range(150):
                r.render(verts)
            print(r.platform, rss_mb() - before)
    """, env={"PYOPENGL_PLATFORM": "osmesa"})
    platform, growth = proc.stdout.split()
    assert platform == "osmesa"
    assert float(growth) < 20
