"""Provenance: what an output was made from (library versions, GL platform, input hashes) and the JSON
manifest written beside every output."""

from __future__ import annotations

import os
import platform
import re

from .. import __version__

# distribution of each library a render depends on, by the key manifests use
LIBRARIES = (("numpy", "numpy"), ("scipy", "scipy"), ("numba", "numba"), ("trimesh", "trimesh"),
             ("pyrender", "pyrender2"), ("PyOpenGL", "PyOpenGL"), ("imageio-ffmpeg", "imageio-ffmpeg"))
FALLBACK_DISTRIBUTIONS = {"pyrender": "pyrender"}  # the original pyrender installed instead of the fork


def versions() -> dict:
    """Versions of fapstream and the libraries a render depends on (read from package metadata, so
    nothing is imported: importing pyrender here would bind PyOpenGL before a GL platform is chosen)."""
    from importlib import metadata

    out = {"fapstream": __version__, "python": platform.python_version()}
    for key, dist in LIBRARIES:
        for name in (dist, FALLBACK_DISTRIBUTIONS.get(key)):
            if name is None:
                continue
            try:
                out[key] = metadata.version(name)
                break
            except metadata.PackageNotFoundError:
                continue
    from ..render.ffmpeg import ffmpeg_version

    # from the banner of the launch that listed the encoders (one launch per process, shared with the render)
    version = ffmpeg_version()
    if version is not None:  # no ffmpeg is not this function's problem; rendering reports it
        out["ffmpeg"] = version
    return out


def gl_platform() -> str | None:
    """The GL platform this process rendered with (None if it rendered nothing)."""
    try:
        from ..render.gl import selected_platform

        return selected_platform()
    except Exception:
        return None


def manifest_path_for(output: str) -> str:
    """Where the JSON manifest of an output goes: ``clip.mp4`` -> ``clip.mp4.json``; for a frame pattern
    the number field is dropped: ``frames/f_%04d.png`` -> ``frames/f.png.json``."""
    return re.sub(r"[_.-]?%0?\d*d", "", output) + ".json"


def play_manifest(prepared, output: str | None, workers: int, timings: dict) -> dict:
    """The manifest of a play: input, output, options, solver, bank, stream, frames, platform, versions, timings."""
    opts, info = prepared.options, prepared.info
    return {
        "input": os.path.abspath(prepared.fap),
        "output": None if output is None else os.path.abspath(output),
        "export_meshes": None if not opts.export_meshes else os.path.abspath(opts.export_meshes),
        "options": opts.record(),
        "seed": opts.seed,
        "solver": opts.solver,
        "bank": {"spec": opts.bank, **prepared.bank_record()},
        "stream": {"version": info.version, "fps": info.fps, "frames": info.frames,
                   "faps_used": info.faps_used, "warnings": info.warnings},
        "ignored_faps": {str(k): v for k, v in prepared.ignored.items()},
        "frames": prepared.n,
        "frame_range": [prepared.start, prepared.end],
        "fps": prepared.fps,
        "workers": workers,
        "gl_platform": gl_platform(),
        "versions": versions(),
        "timings_s": {k: round(v, 3) for k, v in timings.items()},
    }
