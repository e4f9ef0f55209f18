#!/usr/bin/env python
"""Benchmark the look: frames/s of the skin shading against the old lean shading, side by side, on real faces.

For each face (the built-in head, ICT-FaceKit) and resolution it measures, in one run, the Renderer's
render-only rate (set-up and the one-time ambient-occlusion bake excluded) with

  fast   the lean Blinn-Phong shaders (``shading="fast"``): the look before the skin material, on the same
         code path (shaders, buffers, uniforms) it had
  skin   the skin look (``shading="skin"``, the default): wrapped diffuse with a warm terminator, soft
         Fresnel specular per part, baked per-vertex ambient occlusion, glossy eyes and the cornea's glint

and prints skin/fast (the goal: at most 10 % slower, a ratio of 0.90 or more). Frames are the bank's
neutral plus a few of its entries blended with weights that change every frame (computed before timing),
so each frame uploads new positions and normals as a play does. One process per face opens a renderer per
shading in turn (one GL context at a time), ``--cycles`` rounds in ABBA order; the ratio is the median of
each round's skin/fast, two measurements a second apart, so a busy machine's drift (other jobs come and go)
cancels. CPU ms is the process's CPU time per frame over all threads (llvmpipe's included). With the bake
timing on, each face also gets its set-up time with a cold cache (the bake) and a warm one. Typical use:

    python scripts/bench_look.py                       # both faces, 640x480: a few minutes on 2 cores
    python scripts/bench_look.py --banks ict --res 640x480,1280x720 --cycles 12
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time

import numpy as np

SHADINGS = ("fast", "skin")
N_FRAMES = 48  # distinct precomputed frames, cycled


def _frames(bank, n: int) -> np.ndarray:
    """(n, V, 3) float32 positions: the neutral plus four entries blended with smoothly changing weights."""
    k = min(4, bank.K)
    picks = np.linspace(0, bank.K - 1, k).round().astype(int)
    out = np.empty((n, bank.V, 3), np.float32)
    for i in range(n):
        w = np.zeros(bank.K)
        w[picks] = 0.5 + 0.5 * np.sin(0.3 * i + np.arange(k) * 1.7)
        out[i] = bank.neutral + np.tensordot(w, bank.disp, axes=1)
    return out


def child(bank_word: str, shadings: list[str], width: int, height: int, cycles: int, frames: int) -> dict:
    """Time the shadings on one face in this process: ``cycles`` rounds, each opening a Renderer per shading in
    turn (one GL context at a time), rendering 3 warm-up frames and then ``frames`` timed ones."""
    from fapstream.bank.sources import load_bank
    from fapstream.pipeline.prepare import framing_vertices
    from fapstream.render import Renderer, RenderSettings

    bank = load_bank(bank_word)
    data = _frames(bank, N_FRAMES)
    fps = {s: [] for s in shadings}
    cpu = {s: [] for s in shadings}
    platform = None
    for c in range(cycles):
        for s in (shadings if c % 2 == 0 else shadings[::-1]):  # ABBA: neither shading always goes first
            settings = RenderSettings(width=width, height=height, shading=s)
            with Renderer(bank.faces, bank.neutral, bank.face_part, bank.part_names, settings,
                          framing_vertices(bank)) as r:
                for i in range(3):
                    r.render(data[i])
                c0, t0 = time.process_time(), time.perf_counter()
                for i in range(frames):
                    r.render(data[(3 + i) % N_FRAMES])
                took, cpu_took = time.perf_counter() - t0, time.process_time() - c0
                platform = r.platform
            fps[s].append(frames / took)
            cpu[s].append(1000.0 * cpu_took / frames)
    return {"bank": bank_word, "res": f"{width}x{height}", "vertices": int(bank.V), "triangles": int(len(bank.faces)),
            "fps": fps, "cpu_ms": cpu, "platform": platform}


def bake_child(bank_word: str) -> dict:
    """Time a Renderer's set-up with a cold cache (the ambient-occlusion bake) and a warm one, skin shading."""
    import tempfile

    from fapstream.bank.sources import load_bank
    from fapstream.pipeline.prepare import framing_vertices
    from fapstream.render import Renderer, RenderSettings

    bank = load_bank(bank_word)
    out = {"bank": bank_word, "vertices": int(bank.V)}
    with tempfile.TemporaryDirectory() as tmp:
        os.environ["FAPSTREAM_CACHE"] = tmp  # the bake's cache only: the bank is loaded already
        with Renderer(bank.faces, bank.neutral, bank.face_part, bank.part_names, RenderSettings(shading="fast"),
                      framing_vertices(bank)):
            pass  # imports pyrender and opens GL once, so the cold run below times the bake, not the imports
        for run in ("cold", "warm"):
            t0 = time.perf_counter()
            with Renderer(bank.faces, bank.neutral, bank.face_part, bank.part_names, RenderSettings(),
                          framing_vertices(bank)) as r:
                out[f"setup_{run}_s"] = time.perf_counter() - t0
                ao = r.ambient_occlusion
        t0 = time.perf_counter()
        with Renderer(bank.faces, bank.neutral, bank.face_part, bank.part_names, RenderSettings(shading="fast"),
                      framing_vertices(bank)):
            out["setup_fast_s"] = time.perf_counter() - t0
    out["ao_mean"], out["ao_min"] = float(ao.mean()), float(ao.min())
    return out


def _run(args: list[str], env) -> dict:
    cmd = [sys.executable, os.path.abspath(__file__), *args]
    out = subprocess.run(cmd, capture_output=True, text=True, env=env)
    if out.returncode != 0:
        raise SystemExit(f"{' '.join(args)} failed:\n{out.stderr}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def main(argv=None) -> int:
    """Run the side-by-side table (or, with --_child / --_bake, one measurement)."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--banks", default="default,ict", help="faces (bank words) to render [default,ict]")
    ap.add_argument("--res", default="640x480", help="resolutions WxH (multiples of 16) [640x480]")
    ap.add_argument("--shadings", default=",".join(SHADINGS), help="shadings to compare, the first is the base")
    ap.add_argument("--cycles", type=int, default=8, help="rounds of one renderer per shading, alternating [8]")
    ap.add_argument("--frames", type=int, default=40, help="timed frames per renderer and round [40]")
    ap.add_argument("--no-bake", action="store_true", help="skip timing the cold ambient-occlusion bake")
    ap.add_argument("--gl", default=None, help="force a GL platform (egl or osmesa)")
    ap.add_argument("--json", default=None, help="also write the raw figures to this file")
    ap.add_argument("--_child", nargs=6, help=argparse.SUPPRESS)
    ap.add_argument("--_bake", nargs=1, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args._child:
        bank, shadings, w, h, cycles, frames = args._child
        print(json.dumps(child(bank, shadings.split(","), int(w), int(h), int(cycles), int(frames))))
        return 0
    if args._bake:
        print(json.dumps(bake_child(args._bake[0])))
        return 0

    env = dict(os.environ)
    if args.gl:
        env["PYOPENGL_PLATFORM"] = args.gl
    banks = [b for b in args.banks.split(",") if b]
    shadings = [s for s in args.shadings.split(",") if s]
    resolutions = [tuple(int(x) for x in r.split("x")) for r in args.res.split(",") if r]
    base = shadings[0]
    print(f"# fapstream look benchmark: render-only rates, {args.cycles} rounds per face of {args.frames} frames "
          f"per shading (alternating ABBA in one process per face), medians; GL {args.gl or 'auto'}", flush=True)
    rows = []
    t_start = time.perf_counter()
    header = (f"{'face':>8} {'vertices':>8} {'res':>9} | " + " | ".join(f"{s + ' fps':>10}" for s in shadings)
              + " | " + " ".join(f"{s + '/' + base:>10}" for s in shadings[1:]) + " | "
              + " | ".join(f"{s + ' CPU ms':>12}" for s in shadings) + " | per-cycle ratios")
    print(header)
    print("-" * len(header))
    for bank in banks:
        for w, h in resolutions:
            r = _run(["--_child", bank, ",".join(shadings), str(w), str(h), str(args.cycles), str(args.frames)], env)
            rows.append(r)
            med = {s: statistics.median(r["fps"][s]) for s in shadings}
            cpu = {s: statistics.median(r["cpu_ms"][s]) for s in shadings}
            # each cycle's ratio compares two runs a second apart: the machine's drift cancels
            pair = {s: [a / b for a, b in zip(r["fps"][s], r["fps"][base], strict=True)] for s in shadings[1:]}
            cells = " | ".join(f"{med[s]:10.1f}" for s in shadings)
            ratios = " ".join(f"{statistics.median(pair[s]):9.3f}x" for s in shadings[1:])
            cpus = " | ".join(f"{cpu[s]:12.1f}" for s in shadings)
            detail = "; ".join(s + " " + "/".join(f"{x:.2f}" for x in pair[s]) for s in shadings[1:])
            print(f"{bank:>8} {r['vertices']:>8} {w:>4}x{h:<4} | {cells} | {ratios:>10} | {cpus} | {detail}",
                  flush=True)
        if not args.no_bake:
            b = _run(["--_bake", bank], env)
            rows.append(b)
            print(f"# {bank}: Renderer set-up {b['setup_cold_s']:.2f} s with a cold cache (the ambient-occlusion "
                  f"bake), {b['setup_warm_s']:.2f} s warm, {b['setup_fast_s']:.2f} s for the fast shading; "
                  f"occlusion mean {b['ao_mean']:.2f}, min {b['ao_min']:.2f}", flush=True)
    platform = next((r["platform"] for r in rows if "platform" in r), "?")
    print(f"# GL platform {platform}; ratio = median over rounds of skin fps / fast fps in the same round (0.90x or "
          f"more is within the 10 % budget); CPU ms = process CPU time per frame, all threads; "
          f"total {time.perf_counter() - t_start:.0f} s")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
