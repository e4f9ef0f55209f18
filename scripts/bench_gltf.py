#!/usr/bin/env python
"""glTF export against video: a 10-second clip to .glb and to .mp4, side by side, on both faces.

For each face (the built-in head; ICT-FaceKit when ../shared has it): ``play()`` wall clock to a full .glb,
to a weights-only .glb and to an .mp4 (same clip, 640x480, default workers), each in a fresh process so
neither warms the other; then the sizes, and the size of the static bank export with split and whole targets.
Run from the repo root: ``python scripts/bench_gltf.py``.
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


def child(fap: str, out: str, bank: str, weights_only: bool) -> dict:
    """One play() in this process: seconds and bytes written."""
    from fapstream.pipeline.play import PlayOptions, play

    t0 = time.perf_counter()
    play(fap, out, PlayOptions(bank=bank, weights_only=weights_only))
    return {"seconds": time.perf_counter() - t0, "bytes": os.path.getsize(out)}


def run(*argv) -> dict:
    """A measurement in a fresh interpreter."""
    r = subprocess.run([sys.executable, __file__, "--child", *map(str, argv)], capture_output=True, text=True, cwd=ROOT)
    if r.returncode:
        raise SystemExit(r.stderr[-3000:])
    return json.loads(r.stdout.strip().splitlines()[-1])


def main() -> None:
    """Measure and print the table."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=10.0, help="clip length [10]")
    ap.add_argument("--ict", default=str(ROOT.parent / "shared" / "facebanks" / "ict-facekit"))
    ap.add_argument("--child", nargs=4, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        fap, out, bank, wo = args.child
        print(json.dumps(child(fap, out, bank, wo == "1")))
        return
    from bench_play import make_clip

    from fapstream.bank.sources import load_bank
    from fapstream.gltf.writer import write_gltf

    banks = [("built-in head", "default")]
    if os.path.isdir(args.ict):
        banks.append(("ICT-FaceKit", f"ict:{args.ict}"))
    frames = int(round(args.seconds * 25))
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        fap = os.path.join(tmp, "clip.fap")
        make_clip(fap, frames)
        for label, spec in banks:
            run(fap, os.path.join(tmp, "warm.glb"), spec, 0)  # bank and kernel caches
            glb = run(fap, os.path.join(tmp, "clip.glb"), spec, 0)
            light = run(fap, os.path.join(tmp, "light.glb"), spec, 1)
            mp4 = run(fap, os.path.join(tmp, "clip.mp4"), spec, 0)
            bank = load_bank(spec)
            sizes = {layout: write_gltf(os.path.join(tmp, f"bank-{layout}.glb"), bank, layout=layout)
                     for layout in ("split", "whole")}
            rows.append((label, bank, glb, light, mp4, sizes))
    print(f"a {args.seconds:g}-second clip ({frames} frames at 25 fps, 640x480 for the video), play() end to end in a "
          "fresh process each")
    print(f"{'face':<14} {'.glb s':>7} {'.glb MB':>8} {'weights-only s':>15} {'KB':>6} {'.mp4 s':>7} {'.mp4 MB':>8} "
          f"{'glb/mp4 time':>13}")
    for label, _bank, glb, light, mp4, _sizes in rows:
        print(f"{label:<14} {glb['seconds']:>7.1f} {glb['bytes'] / 1e6:>8.1f} {light['seconds']:>15.1f} "
              f"{light['bytes'] / 1e3:>6.0f} {mp4['seconds']:>7.1f} {mp4['bytes'] / 1e6:>8.2f} "
              f"{glb['seconds'] / mp4['seconds']:>13.2f}")
    for label, bank, _glb, _light, _mp4, sizes in rows:
        print(f"{label}: bank export ({bank.K} entries, {bank.V} vertices) {sizes['split'] / 1e6:.1f} MB with "
              f"region-split targets, {sizes['whole'] / 1e6:.1f} MB with whole-entry targets "
              f"(split costs {sizes['split'] / sizes['whole']:.2f}x)")


if __name__ == "__main__":
    main()
