#!/usr/bin/env python
"""glTF export: the size of a 3-second clip in each encoding, then a 10-second clip to .glb and to .mp4.

1. **3-second clips** (issue 26's goal: <= 3 MB on the built-in head). For each face (the built-in head;
   ICT-FaceKit when ../shared has it) the same 3-second clip (``bench_play.make_clip``: the samples back to back)
   as written before issue 26 (every target of the bank, float32: ``before``), with the clip's used targets in
   float32 (``--gltf-encoding float``), the default (used targets, ``KHR_mesh_quantization``) and meshopt
   (``--gltf-encoding meshopt``, gltfpack; skipped when it is not installed). Then the first 3 seconds of every
   sample on the built-in head, default and meshopt: how the size follows the targets a clip moves.
2. **10-second clip, time** (``--times``): ``play()`` wall clock to the default .glb, to a weights-only .glb and
   to an .mp4 (640x480, default workers), each in a fresh process so neither warms the other; the sizes of the
   static bank export with split and whole targets.

Run from the repo root: ``python scripts/bench_gltf.py [--times]``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "scripts"))
os.environ.setdefault("FAPSTREAM_KERNELS", "compiled")
SAMPLES = ("speech", "smile", "blink_turn", "surprise", "expressions", "visemes")


def child(fap: str, out: str, bank: str, mode: str) -> dict:
    """One play() in this process: seconds and bytes written. ``mode``: an encoding, ``weights-only``, or
    ``before`` (every target of the bank in float32, as clips were written before issue 26)."""
    from fapstream.pipeline.play import PlayOptions, play

    if mode == "before":
        import fapstream.gltf.writer as writer

        write = writer.write_gltf
        writer.write_gltf = lambda *a, **kw: write(*a, **dict(kw, used_targets=False, encoding="float"))
    opts = PlayOptions(bank=bank, weights_only=mode == "weights-only",
                       gltf_encoding=mode if mode in ("float", "meshopt") else "quantized")
    t0 = time.perf_counter()
    play(fap, out, opts)
    return {"seconds": time.perf_counter() - t0, "bytes": os.path.getsize(out)}


def run(*argv) -> dict:
    """A measurement in a fresh interpreter."""
    r = subprocess.run([sys.executable, __file__, "--child", *map(str, argv)], capture_output=True, text=True, cwd=ROOT)
    if r.returncode:
        raise SystemExit(r.stderr[-3000:])
    return json.loads(r.stdout.strip().splitlines()[-1])


def meshopt_missing() -> str | None:
    """Why the meshopt encoding cannot run here, or None."""
    from fapstream.errors import MissingDependency
    from fapstream.gltf.meshopt import check

    try:
        check("x.glb", False, False)
    except MissingDependency as e:
        return str(e)
    return None


def sizes(tmp: str, banks, seconds: float) -> None:
    """The 3-second tables."""
    from bench_play import make_clip

    frames = int(round(seconds * 25))
    fap = os.path.join(tmp, "clip3.fap")
    make_clip(fap, frames)
    missing = meshopt_missing()
    modes = ("before", "float", "quantized") + (("meshopt",) if missing is None else ())
    print(f"a {seconds:g}-second clip ({frames} frames at 25 fps, the samples back to back), .glb size in MB")
    print(f"{'face':<14} {'targets':>8} {'before: all, float':>19} {'used, float':>12} {'default':>8} "
          f"{'meshopt':>8} {'default/before':>15}")
    from fapstream.gltf.rebuild import GltfFile
    from fapstream.pipeline.play import PlayOptions, play

    for label, spec in banks:
        got = {m: run(fap, os.path.join(tmp, f"{m}.glb"), spec, m)["bytes"] for m in modes}
        n, every = len(GltfFile(os.path.join(tmp, "quantized.glb")).target_names()), \
            len(GltfFile(os.path.join(tmp, "before.glb")).target_names())
        mo = f"{got['meshopt'] / 1e6:>8.2f}" if "meshopt" in got else f"{'-':>8}"
        print(f"{label:<14} {f'{n}/{every}':>8} {got['before'] / 1e6:>19.2f} {got['float'] / 1e6:>12.2f} "
              f"{got['quantized'] / 1e6:>8.2f} {mo} {got['quantized'] / got['before']:>15.3f}")
    if missing:
        print(f"(meshopt skipped: {missing})")
    print(f"\nthe first {seconds:g} seconds of each sample on the built-in head, MB")
    print(f"{'sample':<12} {'frames':>6} {'targets':>8} {'default':>8} {'meshopt':>8}")
    for name in SAMPLES:
        src = ROOT / "samples" / f"{name}.fap"
        row = {}
        for mode in ("quantized",) + (("meshopt",) if missing is None else ()):
            out = os.path.join(tmp, f"s-{mode}.glb")
            window = (0, frames) if _frames(src) > frames else None  # the whole sample when it is shorter
            play(src, out, PlayOptions(gltf_encoding=mode, frames=window))
            row[mode] = os.path.getsize(out)
        g = GltfFile(os.path.join(tmp, "s-quantized.glb"))
        mo = f"{row['meshopt'] / 1e6:>8.2f}" if "meshopt" in row else f"{'-':>8}"
        print(f"{name:<12} {g.frames():>6} {len(g.target_names()):>8} {row['quantized'] / 1e6:>8.2f} {mo}")


def _frames(path) -> int:
    from fapstream.mpeg4 import read_fap

    return len(read_fap(path).frames)


def times(tmp: str, banks, seconds: float) -> None:
    """The 10-second table."""
    from bench_play import make_clip

    from fapstream.bank.sources import load_bank
    from fapstream.gltf.writer import write_gltf

    frames = int(round(seconds * 25))
    fap = os.path.join(tmp, "clip.fap")
    make_clip(fap, frames)
    rows = []
    for label, spec in banks:
        run(fap, os.path.join(tmp, "warm.glb"), spec, "quantized")  # bank and kernel caches
        glb = run(fap, os.path.join(tmp, "clip.glb"), spec, "quantized")
        light = run(fap, os.path.join(tmp, "light.glb"), spec, "weights-only")
        mp4 = run(fap, os.path.join(tmp, "clip.mp4"), spec, "quantized")
        bank = load_bank(spec)
        exports = {layout: write_gltf(os.path.join(tmp, f"bank-{layout}.glb"), bank, layout=layout)
                   for layout in ("split", "whole")}
        rows.append((label, bank, glb, light, mp4, exports))
    print(f"\na {seconds:g}-second clip ({frames} frames at 25 fps, 640x480 for the video), play() end to end in a "
          "fresh process each")
    print(f"{'face':<14} {'.glb s':>7} {'.glb MB':>8} {'weights-only s':>15} {'KB':>6} {'.mp4 s':>7} {'.mp4 MB':>8} "
          f"{'glb/mp4 time':>13}")
    for label, _bank, glb, light, mp4, _exports in rows:
        print(f"{label:<14} {glb['seconds']:>7.1f} {glb['bytes'] / 1e6:>8.1f} {light['seconds']:>15.1f} "
              f"{light['bytes'] / 1e3:>6.0f} {mp4['seconds']:>7.1f} {mp4['bytes'] / 1e6:>8.2f} "
              f"{glb['seconds'] / mp4['seconds']:>13.2f}")
    for label, bank, _glb, _light, _mp4, exports in rows:
        print(f"{label}: bank export ({bank.K} entries, {bank.V} vertices, float) {exports['split'] / 1e6:.1f} MB "
              f"with region-split targets, {exports['whole'] / 1e6:.1f} MB with whole-entry targets "
              f"(split costs {exports['split'] / exports['whole']:.2f}x)")


def main() -> None:
    """Measure and print the tables."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=3.0, help="length of the size clips [3]")
    ap.add_argument("--times", action="store_true", help="also the 10-second clip against video")
    ap.add_argument("--ict", default=str(ROOT.parent / "shared" / "facebanks" / "ict-facekit"))
    ap.add_argument("--child", nargs=4, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        fap, out, bank, mode = args.child
        print(json.dumps(child(fap, out, bank, mode)))
        return
    banks = [("built-in head", "default")]
    if os.path.isdir(args.ict):
        banks.append(("ICT-FaceKit", f"ict:{args.ict}"))
    with tempfile.TemporaryDirectory() as tmp:
        sizes(tmp, banks, args.seconds)
        if args.times:
            times(tmp, banks, 10.0)


if __name__ == "__main__":
    main()
