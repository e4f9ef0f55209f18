#!/usr/bin/env python
"""Benchmark the output half of the player: frames/s of pyrender's default path and of fapstream's paths.

For each mesh size (icospheres, deformed every frame) and resolution it measures, side by side in one run:

  pyrender    pyrender's default path: a new Mesh.from_trimesh every frame, OffscreenRenderer (4x MSAA on
              EGL), colour + depth read back, pyrender's PBR shader; same camera and lights as fapstream
  render-pbr  fapstream's Renderer with pyrender's PBR shader (shading="pbr"): fixed index buffers, only
              positions + normals re-uploaded, sparse float32 normals, MSAA off, colour-only read-back
  render      fapstream's Renderer as shipped (shading="skin": its skin shaders; the one-time occlusion bake is
              set-up, outside the rate; scripts/bench_look.py compares it with the old lean look on real faces)
  serial      render_clip(workers=1) to MP4: render + libx264 encode (ffmpeg fed through a pipe by a thread)
  parallel    render_clip(workers=N) to MP4: N processes (this one included) on contiguous ranges with work
              stealing, segments joined without re-encoding

Every measurement runs in a fresh process (one GL context per process, and a clean peak-RSS figure). The
first three are steady-state rates (set-up excluded); serial and parallel are wall clock for a whole clip,
set-up and worker start included, so parallel only wins on long clips (try --clip-frames 1200). The
ratios compare with pyrender's default path on the same mesh, size and machine: pbr/pyr and render/pyr
are render-only against render-only; mp4/pyr is fapstream's faster whole-clip path to MP4 (encoding
included) against pyrender rendering alone. --long adds serial against parallel on a 1200-frame clip.
Typical use:

    python scripts/bench_render.py                 # default: about 1.5-2 minutes on 2 cores
    python scripts/bench_render.py --long          # plus a long clip, where parallel pays off
    python scripts/bench_render.py --sizes 5k,20k,80k,320k --res 320x240,640x480,1280x720 --seconds 3
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time

import numpy as np

SUBDIVISIONS = {"1k": 3, "5k": 4, "20k": 5, "80k": 6, "320k": 7}  # icosphere subdivisions -> 20 * 4**s triangles
MODES = ("pyrender", "render-pbr", "render", "serial", "parallel")


class WobbleSource:
    """A frame source: an icosphere rippling over time, computed on demand (picklable, tiny to send)."""

    def __init__(self, subdivisions: int, n_frames: int):
        self.subdivisions = subdivisions
        self.n_frames = n_frames
        self._mesh = None

    def __getstate__(self):
        return {"subdivisions": self.subdivisions, "n_frames": self.n_frames}

    def __setstate__(self, state):
        self.__init__(state["subdivisions"], state["n_frames"])

    @property
    def mesh(self):
        """(faces (T, 3), vertices (V, 3)) of the undeformed sphere."""
        if self._mesh is None:
            import trimesh

            m = trimesh.creation.icosphere(subdivisions=self.subdivisions)
            self._mesh = (np.asarray(m.faces), np.asarray(m.vertices))
        return self._mesh

    def __len__(self) -> int:
        return self.n_frames

    def positions(self, i: int) -> np.ndarray:
        """(V, 3) vertex positions of frame ``i``."""
        v = self.mesh[1]
        return v * (1.0 + 0.06 * np.sin(0.25 * i + 3.0 * v[:, 1:2]) * np.cos(2.0 * v[:, 0:1]))


def _peak_rss_mb() -> tuple[float, float]:
    me = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    kids = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024.0
    return me, kids


def _steady(render_one, max_frames: int, seconds: float, warm: int = 3) -> tuple[int, float]:
    """Call ``render_one(i)`` for warm-up frames, then until ``seconds`` pass (at least 10 frames, at most
    ``max_frames``); return (frames timed, seconds)."""
    for i in range(warm):
        render_one(i)
    t0 = time.perf_counter()
    n = 0
    while n < max_frames and (n < 10 or time.perf_counter() - t0 < seconds):
        render_one(warm + n)
        n += 1
    return n, time.perf_counter() - t0


def child(mode: str, size: str, width: int, height: int, frames: int, workers: int, seconds: float) -> dict:
    """Run one measurement in this (fresh) process and return its figures."""
    src = WobbleSource(SUBDIVISIONS[size], frames)
    faces, neutral = src.mesh
    if mode == "pyrender":
        from fapstream.render.gl import resolve_platform

        os.environ["PYOPENGL_PLATFORM"] = resolve_platform("auto")  # the platform fapstream would pick
        import pyrender
        import trimesh

        from fapstream.render.camera import resolve_camera
        from fapstream.render.lights import light_pose, preset
        from fapstream.render.settings import CameraSettings

        # the same camera and lights as fapstream's, pyrender's default material and path
        cam = resolve_camera(CameraSettings(), neutral, None, width / height)
        scene = pyrender.Scene(bg_color=(0.16, 0.17, 0.19, 1.0), ambient_light=(0.05,) * 3)
        scene.add(pyrender.PerspectiveCamera(yfov=cam.yfov, aspectRatio=cam.aspect, znear=cam.znear,
                                             zfar=cam.zfar), pose=cam.pose)
        for spec in preset("three-point"):
            scene.add(pyrender.DirectionalLight(color=spec.color, intensity=spec.intensity),
                      pose=light_pose(spec.toward, cam.pose))
        r = pyrender.OffscreenRenderer(width, height)
        state = {"node": None}

        def one(i):
            tm = trimesh.Trimesh(src.positions(i), faces, process=False)
            if state["node"] is not None:
                scene.remove_node(state["node"])
            state["node"] = scene.add(pyrender.Mesh.from_trimesh(tm))
            color, depth = r.render(scene)

        n, took = _steady(one, frames, seconds)
        r.delete()
        platform = os.environ["PYOPENGL_PLATFORM"]
    elif mode in ("render", "render-pbr"):
        from fapstream.render import Renderer, RenderSettings

        settings = RenderSettings(width=width, height=height)
        if mode == "render-pbr":
            settings = settings.with_(shading="pbr")
        with Renderer(faces, neutral, settings=settings) as r:
            n, took = _steady(lambda i: r.render(src.positions(i)), frames, seconds)
            platform = r.platform
    else:
        from fapstream.render import RenderSettings, render_clip
        from fapstream.render.gl import resolve_platform

        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            render_clip(src, faces, neutral, settings=RenderSettings(width=width, height=height),
                        output=os.path.join(tmp, "clip.mp4"), fps=25, workers=1 if mode == "serial" else workers)
            n, took = frames, time.perf_counter() - t0
        platform = resolve_platform("auto")
    me, kids = _peak_rss_mb()
    return {"mode": mode, "size": size, "triangles": int(len(faces)), "res": f"{width}x{height}",
            "frames": n, "seconds": took, "fps": n / took, "rss_mb": me, "child_rss_mb": kids,
            "platform": platform}


def run_one(mode, size, width, height, frames, workers, seconds, env) -> dict:
    """Measure one mode in a fresh interpreter."""
    cmd = [sys.executable, os.path.abspath(__file__), "--_child", mode, size, str(width), str(height), str(frames),
           str(workers), str(seconds)]
    out = subprocess.run(cmd, capture_output=True, text=True, env=env)
    if out.returncode != 0:
        raise SystemExit(f"{mode} {size} {width}x{height} failed:\n{out.stderr}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def main(argv=None) -> int:
    """Run the benchmark table (or, with --_child, one measurement) and return the exit code."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sizes", default="5k,20k,80k", help=f"mesh sizes, from {','.join(SUBDIVISIONS)}")
    ap.add_argument("--res", default="320x240,640x480", help="resolutions WxH (multiples of 16)")
    ap.add_argument("--seconds", type=float, default=1.5,
                    help="time each steady-state rate (pyrender, render, render-pbr) for this long")
    ap.add_argument("--frames", type=int, default=400, help="at most this many frames per steady-state rate")
    ap.add_argument("--clip-frames", type=int, default=150,
                    help="length of the serial and parallel clips; parallel pays off from about 500 frames on "
                         "2 cores, try --clip-frames 1200")
    ap.add_argument("--workers", type=int, default=None, help="parallel workers (default: one per CPU)")
    ap.add_argument("--modes", default=",".join(MODES), help="which paths to measure")
    ap.add_argument("--gl", default=None, help="force a GL platform (egl or osmesa) for every path")
    ap.add_argument("--long", action="store_true",
                    help="also time serial against parallel on a 1200-frame clip (20k triangles, 640x480)")
    ap.add_argument("--json", default=None, help="also write the raw figures to this file")
    ap.add_argument("--_child", nargs=7, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args._child:
        mode, size, w, h, frames, workers, seconds = args._child
        print(json.dumps(child(mode, size, int(w), int(h), int(frames), int(workers), float(seconds))))
        return 0

    from fapstream.render.clip import cpu_count

    workers = args.workers or cpu_count()
    env = dict(os.environ)
    if args.gl:
        env["PYOPENGL_PLATFORM"] = args.gl
    modes = [m for m in args.modes.split(",") if m]
    sizes = [s for s in args.sizes.split(",") if s]
    resolutions = [tuple(int(x) for x in r.split("x")) for r in args.res.split(",") if r]
    pframes = args.clip_frames
    print(f"# fapstream render benchmark: {cpu_count()} CPUs, {workers} parallel processes, steady rates over "
          f"{args.seconds:g} s, {pframes}-frame clips for serial and parallel, GL {args.gl or 'auto'}", flush=True)
    rows = []
    t_start = time.perf_counter()
    ratios = [("pbr", "render-pbr"), ("render", "render"), ("mp4", None)]
    header = (f"{'mesh':>12} {'res':>9} | " + " | ".join(f"{m:>10}" for m in modes) + " | " +
              " ".join(f"{name + '/pyr':>10}" for name, _ in ratios) + " | peak RSS MB (" + " / ".join(modes) + ")")
    print(header)
    print("-" * len(header))
    for size in sizes:
        for w, h in resolutions:
            res = {}
            for mode in modes:
                n = pframes if mode in ("serial", "parallel") else args.frames
                res[mode] = run_one(mode, size, w, h, n, workers, args.seconds, env)
                rows.append(res[mode])
            tri = next(iter(res.values()))["triangles"]
            cells = " | ".join(f"{res[m]['fps']:10.1f}" for m in modes)
            shown = []
            for _name, mode in ratios:
                if "pyrender" not in res:
                    shown.append("")
                    continue
                if mode is None:  # whole clips to MP4 (encoding included), the faster of serial and parallel
                    ours = [res[m]["fps"] for m in ("serial", "parallel") if m in res]
                    value = max(ours) if ours else None
                else:
                    value = res[mode]["fps"] if mode in res else None
                shown.append(f"{value / res['pyrender']['fps']:9.2f}x" if value else "")
            rss = " / ".join(f"{res[m]['rss_mb']:.0f}" for m in modes)
            print(f"{tri:>8} tri {w:>4}x{h:<4} | {cells} | " + " ".join(f"{x:>10}" for x in shown) + f" | {rss}",
                  flush=True)
    if args.long:
        long_res = {m: run_one(m, "20k", 640, 480, 1200, workers, args.seconds, env) for m in ("serial", "parallel")}
        rows.extend(long_res.values())
        s_fps, p_fps = long_res["serial"]["fps"], long_res["parallel"]["fps"]
        print(f"# long clip, 1200 frames, 20480 tri 640x480 to MP4: serial {s_fps:.1f} fps, parallel ({workers} "
              f"processes) {p_fps:.1f} fps: {p_fps / s_fps:.2f}x")
    platform = rows[0]["platform"] if rows else "?"
    print(f"# GL platform {platform}; frames/s: pyrender, render-pbr, render are steady-state rates; serial and "
          f"parallel are wall clock for a whole clip written to MP4, set-up and process starts included; "
          f"total {time.perf_counter() - t_start:.0f} s")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
