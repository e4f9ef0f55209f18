#!/usr/bin/env python
"""End-to-end player benchmark: the goals of issue 26 side by side in one run, then (``--all``) the long-clip
ceiling, a naive pipeline and memory.

**Goals** (each ``fapplay`` a whole process, ``python -m fapstream CLIP -o OUT.mp4 --bank B -q``: start-up
included, what a user waits; best of ``--repeat`` interleaved runs), on the built-in head and ICT-FaceKit:

1. ``short``: a 100-frame clip against the **lean script** a user would write for the same meshes, also a whole
   process: import pyrender, open a context, per frame one primitive from the solved vertex arrays (read from
   an .npz: the solve is not its work), render, read the colour back, H.264 ``veryfast`` crf 18 through
   imageio-ffmpeg. It draws no normals (pyrender shades the mesh unlit): the cheapest frame a user gets. Run on
   EGL and OSMesa, the faster counts. Goal: lean seconds / fapplay seconds >= 1.0.
2. ``long``: a 750-frame clip, fapplay's frames per second (encoding included) against the lean loop's render
   rate alone (no encoder, start-up left out; the faster platform). Goal >= 0.9.
3. ``first``: the first play after install, every cache empty, against a warm play (scripts/bench_firstrun.py,
   the built-in head). Goal first / warm <= 1.5.
4. ``glb``: the size of a 3-second clip played to .glb on the built-in head. Goal <= 3 MB.

**More** (``--all``), on the built-in head and bank:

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


LEAN_PLATFORMS = ("egl", "osmesa")


def solved_meshes(fap: str, spec: str, path: str) -> str:
    """The clip solved on ``spec`` as the lean script reads it: (F, V, 3) float32 positions and the triangles."""
    import numpy as np

    import fapstream

    bank = fapstream.load_bank(spec)
    positions = np.array([f.positions for f in fapstream.solve(fap, bank=spec)], np.float32)
    np.savez(path, positions=positions, faces=bank.faces.astype(np.uint32))
    return path


def run_lean(meshes: str, out: str, size: str, platform: str) -> dict:
    """The lean script (goal 1; ``out`` "-" for the render-only loop of goal 2): pyrender alone, one primitive per
    frame, colour read back, x264 through imageio-ffmpeg. Only pyrender, numpy and imageio-ffmpeg are imported."""
    os.environ["PYOPENGL_PLATFORM"] = platform
    import imageio_ffmpeg
    import numpy as np
    import pyrender

    w, h = (int(x) for x in size.split("x"))
    with np.load(meshes) as z:
        frames, faces = z["positions"], z["faces"]
    scene = pyrender.Scene(bg_color=[0.16, 0.17, 0.19, 1.0])
    centre, radius = frames[0].mean(axis=0), np.ptp(frames[0], axis=0).max()
    pose = np.eye(4)
    pose[:3, 3] = centre + [0, 0, 2.4 * radius]
    scene.add(pyrender.PerspectiveCamera(yfov=np.radians(25)), pose=pose)
    scene.add(pyrender.DirectionalLight(intensity=3.0), pose=pose)
    material = pyrender.MetallicRoughnessMaterial(baseColorFactor=[0.8, 0.6, 0.5, 1.0])
    renderer = pyrender.OffscreenRenderer(w, h)
    writer = None
    if out != "-":
        writer = imageio_ffmpeg.write_frames(out, (w, h), fps=25, codec="libx264", quality=None, macro_block_size=16,
                                             output_params=["-preset", "veryfast", "-crf", "18"])
        writer.send(None)
    node, t0 = None, None
    for i, p in enumerate(frames):
        if i == 1:
            t0 = time.perf_counter()  # the loop's rate leaves out the first frame (shaders, first upload)
        if node is not None:
            scene.remove_node(node)
        node = scene.add(pyrender.Mesh([pyrender.Primitive(positions=p, indices=faces, material=material)]))
        color, _ = renderer.render(scene)
        if writer is not None:
            writer.send(np.ascontiguousarray(color))
    loop = time.perf_counter() - t0
    if writer is not None:
        writer.close()
    renderer.delete()
    return {"frames": len(frames), "loop_fps": (len(frames) - 1) / loop}


def process_seconds(cmd: list[str], env: dict | None = None) -> float:
    """Wall-clock seconds of a whole process (start-up and exit included)."""
    t = time.perf_counter()
    r = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, env=env)
    dt = time.perf_counter() - t
    if r.returncode:
        raise SystemExit(f"{' '.join(cmd)} failed:\n{r.stderr[-3000:]}")
    return dt


def fapplay_cmd(fap: str, out: str, size: str, spec: str) -> list[str]:
    return [sys.executable, "-m", "fapstream", fap, "-o", out, "--size", size, "--bank", spec, "-q"]


def lean_cmd(meshes: str, out: str, size: str, platform: str) -> list[str]:
    return [sys.executable, __file__, "--child", "lean", meshes, out, size, platform]


def goal_short(fap: str, spec: str, size: str, tmp: str, repeat: int) -> dict:
    """Goal 1: fapplay's whole process against the lean script's on the same meshes (best of ``repeat``,
    interleaved; the lean script's faster platform)."""
    meshes = solved_meshes(fap, spec, os.path.join(tmp, "meshes.npz"))
    out = os.path.join(tmp, "short.mp4")
    process_seconds(fapplay_cmd(fap, out, size, spec))  # caches warm
    times = {"fapplay": [], **{p: [] for p in LEAN_PLATFORMS}}
    for _ in range(repeat):
        times["fapplay"].append(process_seconds(fapplay_cmd(fap, out, size, spec)))
        for p in LEAN_PLATFORMS:
            times[p].append(process_seconds(lean_cmd(meshes, out, size, p)))
    best = {k: min(v) for k, v in times.items()}
    lean_platform = min(LEAN_PLATFORMS, key=best.get)
    return {"fapplay_s": best["fapplay"], "lean_s": best[lean_platform], "lean_platform": lean_platform,
            "lean_s_by_platform": {p: best[p] for p in LEAN_PLATFORMS}, "runs": times,
            "ratio": best[lean_platform] / best["fapplay"]}


def goal_long(fap: str, spec: str, size: str, tmp: str, repeat: int) -> dict:
    """Goal 2: fapplay's frames/s on a long clip, whole process with encoding, against the lean render-only
    loop's rate (the faster platform; best of ``repeat``, interleaved)."""
    from fapstream.mpeg4 import read_fap

    n = len(read_fap(fap).frames)
    meshes = solved_meshes(fap, spec, os.path.join(tmp, "meshes_long.npz"))
    out = os.path.join(tmp, "long.mp4")
    fps, lean = [], {p: [] for p in LEAN_PLATFORMS}
    for _ in range(repeat):
        fps.append(n / process_seconds(fapplay_cmd(fap, out, size, spec)))
        for p in LEAN_PLATFORMS:
            lean[p].append(child(["lean", meshes, "-", size, p])["loop_fps"])
    best = {p: max(v) for p, v in lean.items()}
    lean_platform = max(LEAN_PLATFORMS, key=best.get)
    return {"frames": n, "fapplay_fps": max(fps), "lean_loop_fps": best[lean_platform],
            "lean_platform": lean_platform, "lean_fps_by_platform": best, "ratio": max(fps) / best[lean_platform]}


def goal_glb(fap: str, tmp: str) -> dict:
    """Goal 4: the bytes of a clip played to .glb on the built-in head (default options)."""
    out = os.path.join(tmp, "clip.glb")
    process_seconds([sys.executable, "-m", "fapstream", fap, "-o", out, "-q"])
    return {"bytes": os.path.getsize(out)}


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


GOALS = {"short": 1.0, "long": 0.9, "first": 1.5, "glb_mb": 3.0}


def goals(args, banks: list[tuple[str, str]], tmp: str) -> dict:
    """Every goal of issue 26, measured in this run; printed as one table."""
    sys.path.insert(0, str(ROOT / "scripts"))
    from bench_firstrun import measure

    short, long_ = os.path.join(tmp, "short.fap"), os.path.join(tmp, "long.fap")
    make_clip(short, args.short)
    make_clip(long_, args.long_frames)
    res = {"short": {}, "long": {}}
    for label, spec in banks:
        res["short"][label] = goal_short(short, spec, args.size, tmp, args.repeat)
        res["long"][label] = goal_long(long_, spec, args.size, tmp, args.repeat)
    res["first"] = measure(short, size=args.size, runs=args.first_runs)
    glb_clip = os.path.join(tmp, "glb.fap")
    make_clip(glb_clip, 75)
    res["glb"] = goal_glb(glb_clip, tmp)
    rows = []
    for label, _spec in banks:
        g = res["short"][label]
        rows.append((f"{args.short} frames, {label}", f"{g['fapplay_s']:.2f} s",
                     f"lean script {g['lean_s']:.2f} s ({g['lean_platform']}; "
                     + ", ".join(f"{p} {t:.2f}" for p, t in g["lean_s_by_platform"].items()) + ")",
                     g["ratio"], f">= {GOALS['short']}", g["ratio"] >= GOALS["short"]))
    for label, _spec in banks:
        g = res["long"][label]
        rows.append((f"{g['frames']} frames, {label}", f"{g['fapplay_fps']:.1f} frames/s",
                     f"lean render-only loop {g['lean_loop_fps']:.1f} frames/s ({g['lean_platform']})",
                     g["ratio"], f">= {GOALS['long']}", g["ratio"] >= GOALS["long"]))
    f = res["first"]
    rows.append(("first play after install, built-in head", f"{f['median']['first']:.2f} s",
                 f"warm play {f['median']['warm']:.2f} s", f["ratio"], f"<= {GOALS['first']}",
                 f["ratio"] <= GOALS["first"]))
    mb = res["glb"]["bytes"] / 1e6
    rows.append(("3-second clip as .glb, built-in head", f"{mb:.2f} MB", "-", mb, f"<= {GOALS['glb_mb']} MB",
                 mb <= GOALS["glb_mb"]))
    print(f"goals (issue 26), {args.size}, best of {args.repeat} interleaved whole processes; first play: medians of "
          f"{args.first_runs}")
    print("| goal | fapplay | reference | ratio | goal | met |")
    print("|---|---|---|---:|---|---|")
    for name, got, ref, ratio, goal, met in rows:
        print(f"| {name} | {got} | {ref} | {ratio:.2f} | {goal} | {'yes' if met else 'no'} |")
    return res


def main() -> None:
    """Run the benchmark and print the tables."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--size", default="640x480")
    ap.add_argument("--short", type=int, default=100, help="frames of the short clip (goal 1) [100]")
    ap.add_argument("--long-frames", type=int, default=750, help="frames of the long clip (goal 2) [750]")
    ap.add_argument("--repeat", type=int, default=2, help="interleaved runs of goals 1 and 2, best counts [2]")
    ap.add_argument("--first-runs", type=int, default=3, help="repetitions of the first-run comparison [3]")
    ap.add_argument("--ict", default="ict", help="ICT-FaceKit bank word for the second face [ict, the shipped copy]")
    ap.add_argument("--json", help="also write the goals' results here")
    ap.add_argument("--all", action="store_true", help="also the long-clip ceiling, naive pipeline and memory runs")
    ap.add_argument("--frames", type=int, default=1500, help="clip length of the --all speed comparison [1500]")
    ap.add_argument("--naive-frames", type=int, default=250, help="frames the (slow) naive pipeline renders [250]")
    ap.add_argument("--long", type=int, default=45000, help="frames of the long stream for the memory run [45000]")
    ap.add_argument("--long-size", default="64x48", help="picture size of the memory runs [64x48]")
    ap.add_argument("--quick", action="store_true", help="short clips (a smoke run; figures are not meaningful)")
    ap.add_argument("--child", nargs="+", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        kind, *rest = args.child
        fn = {"fapplay": run_fapplay, "ceiling": run_ceiling, "naive": run_naive, "lean": run_lean}[kind]
        conv = [int(x) if x.isdigit() else x for x in rest]
        print(json.dumps(fn(*conv)))
        return
    if args.quick:
        args.short, args.long_frames, args.repeat, args.first_runs = 30, 60, 1, 1
        args.frames, args.naive_frames, args.long = 200, 60, 2000
    banks = [("built-in head", "default"), ("ICT-FaceKit", args.ict)]
    with tempfile.TemporaryDirectory() as tmp:
        res = goals(args, banks, tmp)
        if args.json:
            Path(args.json).write_text(json.dumps(res, indent=1, default=str) + "\n", encoding="utf-8")
        if not args.all:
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
