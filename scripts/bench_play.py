#!/usr/bin/env python
"""End-to-end player benchmark: fapplay against the render-only ceiling and a naive pipeline.

Side by side in one run, on the same clip, mesh (the built-in head and bank) and picture size:

- ``fapplay``: ``play()`` wall clock, everything included (reading, solving, render workers, encoding);
- ``ceiling``: the project's renderer alone with the same worker count, frames discarded (no solve,
  no encode; the loop time of the slowest worker): what the machine can render;
- ``naive``: a straightforward serial pipeline: pyrender's default path (a new Mesh.from_trimesh per
  frame, 4x MSAA, colour and depth read back) and imageio's writer, one frame after another.

Then peak memory (RSS, the largest process) of ``fapplay`` on a short and a long stream (by default
45,000 frames: 30 minutes at 25 fps, rendered small so it finishes in minutes).

Every measurement runs in its own process (one GL context per process). Run from the repo root:
``python scripts/bench_play.py`` (``--quick`` for a short run).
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
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
# the warm path everywhere here (bench_firstrun measures the first run after install on its own caches)
os.environ.setdefault("FAPSTREAM_KERNELS", "compiled")


def make_clip(path: str, frames: int) -> None:
    """A long stream made of the samples back to back (renumbered), cut to ``frames``."""
    from fapstream.mpeg4 import FapFrame, read_fap, write_fap

    pool = []
    for name in ("speech", "smile", "blink_turn", "surprise", "expressions", "visemes"):
        pool += read_fap(ROOT / "samples" / f"{name}.fap").frames

    def gen():
        for i in range(frames):
            f = pool[i % len(pool)]
            yield FapFrame(i, f.mask, f.values, f.viseme, f.expression)

    write_fap(path, gen(), 25, name="bench", nframes=frames)


def child(argv: list[str]) -> dict:
    """Run one measurement in a fresh interpreter; returns its JSON result plus its peak RSS (MB)."""
    r = subprocess.run([sys.executable, __file__, "--child", *argv], capture_output=True, text=True, cwd=ROOT)
    if r.returncode != 0:
        raise SystemExit(f"measurement {argv[0]} failed:\n{r.stderr[-3000:]}")
    return json.loads(r.stdout.strip().splitlines()[-1])


def _peak_mb() -> float:
    own = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    kids = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    return max(own, kids) / 1024.0


def run_fapplay(fap: str, size: str, workers: str, bank: str = "default") -> dict:
    """play() wall clock: everything from the options to the finished file (bank load, solve, render start-up,
    render, encode, join)."""
    from fapstream.pipeline.play import PlayOptions, play

    w, h = (int(x) for x in size.split("x"))
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        res = play(fap, os.path.join(tmp, "clip.mp4"), PlayOptions(bank=bank, size=(w, h),
                                                                   workers=None if workers == "auto" else int(workers)))
        dt = time.perf_counter() - t0
    return {"frames": res.frames, "seconds": dt, "fps": res.frames / dt, "workers": res.manifest["workers"],
            "solve_s": res.seconds["solve"], "render_s": res.seconds.get("render", 0.0), "peak_mb": _peak_mb()}


def _solved(fap: str, tmp: str, spec: str = "default"):
    from fapstream.bank.sources import load_bank
    from fapstream.mpeg4 import open_fap
    from fapstream.pipeline.frames import SolvedFrames, new_stream, solve_into
    from fapstream.solvers.base import make_solver

    bank = load_bank(spec)
    bank_path = os.path.join(tmp, "bank.npz")
    bank.save(bank_path)
    with open_fap(fap) as r:
        frames = list(r)
    solver = make_solver("ga", bank)
    stream = new_stream(bank, bank_path, solver, len(frames), os.path.join(tmp, "rec.bin"))
    solved = solve_into(stream, bank, solver, frames)
    return bank, SolvedFrames(solved)


def _ceiling_worker(args):
    source, start, stop, w, h = args
    from fapstream.pipeline.prepare import framing_vertices
    from fapstream.render import Renderer, RenderSettings

    bank = source.bank
    t_open = time.perf_counter()
    with Renderer(bank.faces, bank.neutral, bank.face_part, bank.part_names, RenderSettings(width=w, height=h),
                  framing_vertices(bank)) as r:
        r.render(source.positions(start))  # warm-up: shader compile, first upload
        t0 = time.perf_counter()
        for i in range(start, stop):
            r.render(source.positions(i))
        return time.perf_counter() - t0, t0 - t_open


def run_ceiling(fap: str, size: str, workers: int, bank: str = "default") -> dict:
    """Render-only throughput with ``workers`` processes (frames discarded, start-up excluded)."""
    import multiprocessing as mp

    w, h = (int(x) for x in size.split("x"))
    with tempfile.TemporaryDirectory() as tmp:
        bank, source = _solved(fap, tmp, bank)
        n = len(source)
        bounds = [round(i * n / workers) for i in range(workers + 1)]
        jobs = [(source, bounds[i], bounds[i + 1], w, h) for i in range(workers)]
        if workers == 1:
            timed = [_ceiling_worker(jobs[0])]
        else:
            with mp.get_context("spawn").Pool(workers) as pool:
                timed = pool.map(_ceiling_worker, jobs)
    times = [t for t, _ in timed]
    # the renderer's own start-up in a fresh process (GL stack import, context, shaders, first frame): the loop
    # leaves it out, an end-to-end play cannot
    return {"frames": n, "seconds": max(times), "fps": n / max(times), "workers": workers,
            "startup_s": max(s for _, s in timed)}


def run_naive(fap: str, size: str, frames: int) -> dict:
    """pyrender's default path + imageio, serial."""
    os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
    import imageio.v2 as imageio
    import numpy as np
    import pyrender
    import trimesh

    w, h = (int(x) for x in size.split("x"))
    with tempfile.TemporaryDirectory() as tmp:
        bank, source = _solved(fap, tmp)
        n = min(frames, len(source))
        centre = bank.neutral[bank.skin_vertices].mean(axis=0)
        radius = np.ptp(bank.neutral[bank.skin_vertices], axis=0).max()
        scene = pyrender.Scene(bg_color=[0.16, 0.17, 0.19, 1.0])
        pose = np.eye(4)
        pose[:3, 3] = centre + [0, 0, 2.4 * radius]
        scene.add(pyrender.PerspectiveCamera(yfov=np.radians(25)), pose=pose)
        scene.add(pyrender.DirectionalLight(intensity=3.0), pose=pose)
        r = pyrender.OffscreenRenderer(w, h)
        writer = imageio.get_writer(os.path.join(tmp, "naive.mp4"), fps=25, codec="libx264", macro_block_size=16)
        t0 = time.perf_counter()
        node = None
        for i in range(n):
            mesh = pyrender.Mesh.from_trimesh(trimesh.Trimesh(source.positions(i), bank.faces, process=False))
            if node is not None:
                scene.remove_node(node)
            node = scene.add(mesh)
            color, _ = r.render(scene)
            writer.append_data(color)
        writer.close()
        dt = time.perf_counter() - t0
        r.delete()
    return {"frames": n, "seconds": dt, "fps": n / dt}


def main() -> None:
    """Run the benchmark and print the table."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=1500, help="clip length for the speed comparison [1500]")
    ap.add_argument("--size", default="640x480")
    ap.add_argument("--naive-frames", type=int, default=250, help="frames the (slow) naive pipeline renders [250]")
    ap.add_argument("--long", type=int, default=45000, help="frames of the long stream for the memory run [45000]")
    ap.add_argument("--long-size", default="64x48", help="picture size of the memory runs [64x48]")
    ap.add_argument("--short", type=int, default=100, help="frames of the short clips (start-up matters) [100]")
    ap.add_argument("--ict", default=str(ROOT.parent / "shared" / "facebanks" / "ict-facekit"),
                    help="ICT-FaceKit folder for the short-clip run on a second face (skipped if absent)")
    ap.add_argument("--only-short", action="store_true", help="only the short-clip and first-run comparisons")
    ap.add_argument("--first-runs", type=int, default=3, help="repetitions of the first-run comparison [3]")
    ap.add_argument("--quick", action="store_true", help="short clips (a smoke run; figures are not meaningful)")
    ap.add_argument("--child", nargs="+", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        kind, *rest = args.child
        fn = {"fapplay": run_fapplay, "ceiling": run_ceiling, "naive": run_naive}[kind]
        conv = [int(x) if x.isdigit() else x for x in rest]
        print(json.dumps(fn(*conv)))
        return
    if args.quick:
        args.frames, args.naive_frames, args.long = 200, 60, 2000
    banks = [("built-in head", "default")]
    if os.path.isdir(args.ict):
        banks.append(("ICT-FaceKit", f"ict:{args.ict}"))
    with tempfile.TemporaryDirectory() as tmp:
        short = os.path.join(tmp, "short.fap")
        make_clip(short, args.short)
        rows = []
        for label, spec in banks:
            child(["fapplay", short, args.size, "auto", spec])  # warms the bank and kernel caches
            f = child(["fapplay", short, args.size, "auto", spec])
            c = child(["ceiling", short, args.size, "1", spec])
            rows.append((label, f, c))
        first = None
        try:
            sys.path.insert(0, str(ROOT / "scripts"))
            from bench_firstrun import measure

            first = measure(short, size=args.size, runs=args.first_runs)
        except ImportError:
            pass
        print(f"short clips: {args.short} frames at {args.size}, solver ga; fapplay end to end (play(): bank load, "
              f"solve, renderer start-up, render, encode) against a bare render-only loop (1 process, same renderer, "
              f"frames discarded, start-up excluded)")
        print(f"{'face':<16} {'fapplay frames/s':>17} {'workers':>8} {'render-only frames/s':>21} {'ratio':>6}")
        for label, f, c in rows:
            print(f"{label:<16} {f['fps']:>17.1f} {f['workers']:>8} {c['fps']:>21.1f} {f['fps'] / c['fps']:>6.2f}")
        for label, _f, c in rows:
            # a ratio of 0.9 leaves 11 % of the loop's time for everything else, start-up included
            print(f"{label}: the renderer's start-up alone (fresh process: GL stack import, context, shaders, first "
                  f"frame) {c['startup_s']:.2f} s = {c['startup_s'] / c['seconds']:.2f} of the loop's "
                  f"{c['seconds']:.2f} s; a 0.9 ratio allows {c['seconds'] * (1 / 0.9 - 1):.2f} s for all start-up")
        if first:
            m = first["median"]
            print(f"first play after install (empty kernel cache) {m['first']:.2f} s, warm play {m['warm']:.2f} s "
                  f"(fapplay as a subprocess, start-up included; medians of {args.first_runs}): "
                  f"first / warm = {first['ratio']:.2f}")
        if args.only_short:
            return
        clip = os.path.join(tmp, "clip.fap")
        make_clip(clip, args.frames)
        fap = child(["fapplay", clip, args.size, "auto"])
        ceil = child(["ceiling", clip, args.size, str(fap["workers"])])
        ceil1 = child(["ceiling", clip, args.size, "1"]) if fap["workers"] != 1 else ceil
        naive = child(["naive", clip, args.size, str(args.naive_frames)])
        mem_short = os.path.join(tmp, "mem_short.fap")
        make_clip(mem_short, max(250, args.long // 100))
        long_ = os.path.join(tmp, "long.fap")
        make_clip(long_, args.long)
        mem_s = child(["fapplay", mem_short, args.long_size, "auto"])
        mem_long = child(["fapplay", long_, args.long_size, "auto"])
    print(f"long clip: {args.frames} frames at {args.size}, built-in head (bank 'default'), solver ga; 2-core machine")
    print(f"{'pipeline':<34} {'frames/s':>9} {'frames':>7} {'seconds':>8}")
    print(f"{'fapplay (everything, ' + str(fap['workers']) + ' workers)':<34} {fap['fps']:>9.1f} "
          f"{fap['frames']:>7} {fap['seconds']:>8.1f}")
    print(f"{'ceiling: render only, ' + str(ceil['workers']) + ' workers':<34} {ceil['fps']:>9.1f} "
          f"{ceil['frames']:>7} {ceil['seconds']:>8.1f}")
    if ceil1 is not ceil:
        print(f"{'render only, 1 process':<34} {ceil1['fps']:>9.1f} {ceil1['frames']:>7} {ceil1['seconds']:>8.1f}")
    print(f"{'naive serial (pyrender defaults)':<34} {naive['fps']:>9.1f} {naive['frames']:>7} "
          f"{naive['seconds']:>8.1f}")
    print(f"fapplay / ceiling = {fap['fps'] / ceil['fps']:.2f}   fapplay / naive = {fap['fps'] / naive['fps']:.2f}   "
          f"(solve {fap['solve_s']:.2f} s = {1000 * fap['solve_s'] / fap['frames']:.2f} ms/frame)")
    print(f"peak RSS (largest process), {args.long_size}: {mem_s['frames']} frames {mem_s['peak_mb']:.0f} MB, "
          f"{mem_long['frames']} frames {mem_long['peak_mb']:.0f} MB "
          f"({mem_long['seconds']:.0f} s, {mem_long['fps']:.0f} frames/s)")


if __name__ == "__main__":
    main()
