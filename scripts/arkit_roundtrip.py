#!/usr/bin/env python
"""ARKit -> FAP -> ARKit on a real Live Link Face take, measured on the face's mesh.

The take (``../shared/capture/alex_rom_3.csv``, 4,030 rows at 30 fps) is encoded as a FAP stream on a bank
(``fapstream.bank.arkit.encode_capture``: meshes through the bank's ARKit entries, FAPs read off them), the stream
is played on a bank to Live Link CSV (``fapstream.play`` to ``back.csv``: each frame solved with the default
solver, the weights written per shape), and both captures are made into meshes through ICT-FaceKit's rig bank
(``ict@rig``) again. The error is the mean vertex distance between the two meshes over the mean vertex motion
of the take's own meshes from the neutral, on the face skin (``fapstream.bank.arkit.mesh_error``); per shape, the
mean absolute weight difference and the mesh error that difference alone makes. Angles: the largest difference of
the eye and head angle columns. Rows: encode and play on ``ict@rig``; encode and play on ``ict`` (its key
expressions: the meshes and the weights come from ``ict@rig``, the latter by the fitted mapping); and for each
``--avatar`` (a glTF/VRM file, or ``heldout:SEED`` for the test suite's held-out avatar of that seed, made from
ICT-FaceKit with other proportions and vertex order by ``tests/avatars.py``), encode and play on the avatar, the
error measured on the avatar's own mesh through its own targets.

Usage: python scripts/arkit_roundtrip.py [--take PATH] [--frames N] [--avatar FILE|heldout:SEED ...]
       [--md docs/eval/arkit_roundtrip.md]
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import numpy as np

import fapstream
from fapstream.arkit import ARKIT_NAMES, LIVELINK_HEADER, read_capture
from fapstream.bank.arkit import encode_capture, mesh_error
from fapstream.bank.sources import is_avatar_path, load_bank
from fapstream.util.atomic import atomic_path

ROOT = Path(__file__).resolve().parent.parent
TAKE = ROOT.parent / "shared" / "capture" / "alex_rom_3.csv"
ROWS = (("ict@rig", "ict@rig"), ("ict", "ict"))  # (encode bank, play bank)


def cut(take: Path, frames: int, folder: str) -> str:
    """The take's header and first ``frames`` rows (all for 0) as a file of its own."""
    if not frames:
        return str(take)
    path = os.path.join(folder, "cut.csv")
    with open(take, encoding="utf-8") as src, open(path, "w", encoding="utf-8", newline="\n") as out:
        for i, line in enumerate(src):
            if i > frames:
                break
            out.write(line)
    return path


def avatar_file(word: str, folder: str) -> str:
    """An avatar file: the path itself, or for ``heldout:SEED`` the test suite's held-out avatar of that seed."""
    if not word.startswith("heldout:"):
        return word
    import sys

    sys.path.insert(0, str(ROOT / "tests"))
    from avatars import write_avatar

    return str(write_avatar(Path(folder), "glb", seed=int(word.split(":", 1)[1])).path)


def round_trip(take: str, encode_bank: str, play_bank: str, folder: str) -> dict:
    name = os.path.basename(play_bank)
    fap, back = os.path.join(folder, f"{name}.fap"), os.path.join(folder, f"{name}.csv")
    t0 = time.perf_counter()
    done = encode_capture(take, encode_bank, fap)
    t1 = time.perf_counter()
    fapstream.play(fap, back, bank=play_bank)
    t2 = time.perf_counter()
    ref, got = read_capture(take), read_capture(back)
    with open(take, encoding="utf-8") as a, open(back, encoding="utf-8") as b:
        same_header = a.readline() == b.readline() == ",".join(LIVELINK_HEADER) + "\n"
    measured = load_bank(play_bank if is_avatar_path(play_bank) else "ict@rig")
    err = mesh_error(measured, ref, got)
    return {"encode": os.path.basename(encode_bank), "play": name, "units": measured.units,
            "frames": (ref.frames, got.frames), "header": same_header, "error": err,
            "eyes": float(np.abs(ref.eyes[:, :, :2] - got.eyes[:, :, :2]).max()),
            "head": float(np.abs(ref.head - got.head).max()), "seconds": (t1 - t0, t2 - t1),
            "warnings": done.warnings}


def report(rows: list[dict], take: str) -> str:
    lines = ["# ARKit -> FAP -> ARKit round trip on a real take", "",
             f"`python scripts/arkit_roundtrip.py` on `{os.path.basename(take)}`: the take encoded as a FAP stream, "
             "played back to Live Link CSV, both made into meshes through ICT-FaceKit's rig bank (`ict@rig`), or "
             "for an avatar through the avatar's own targets; error = mean vertex distance / mean vertex motion on "
             "the face skin (goal <= 0.06).", "",
             "| encode on | play on | frames in/out | same header | mesh error / motion | mean error | mean motion "
             "| eye angles, max diff (rad) | head (rad) | encode s | play s |", "|---|---|---|---|---:|---:|---:|---:|"
             "---:|---:|---:|"]
    for r in rows:
        e = r["error"]
        lines.append(f"| {r['encode']} | {r['play']} | {r['frames'][0]} / {r['frames'][1]} | {r['header']} | "
                     f"{e.ratio:.4f} | {e.error:.4g} {r['units']} | {e.motion:.4g} {r['units']} | {r['eyes']:.2g} | "
                     f"{r['head']:.2g} | "
                     f"{r['seconds'][0]:.1f} | {r['seconds'][1]:.1f} |")
    lines += ["", "Per shape (first row), worst 10 by the mesh error its weight difference alone makes:", "",
              "| shape | mean weight | mean abs weight diff | mesh share |", "|---|---:|---:|---:|"]
    ref = read_capture(take)
    e = rows[0]["error"]
    for i in np.argsort(-e.share)[:10]:
        lines.append(f"| {ARKIT_NAMES[i]} | {ref.weights[:, i].mean():.3f} | {e.weight_error[i]:.4f} | "
                     f"{e.share[i]:.4f} |")
    warnings = "; ".join(w.replace(take, os.path.basename(take)) for w in rows[0]["warnings"])
    lines += ["", "Encoder warnings: " + (warnings or "none"), ""]
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--take", type=Path, default=TAKE)
    ap.add_argument("--frames", type=int, default=0, help="the first N rows only (0: all)")
    ap.add_argument("--avatar", action="append", default=[], help="an avatar file, or heldout:SEED (repeatable)")
    ap.add_argument("--md", type=Path, default=None, help="write the report here (docs/eval/arkit_roundtrip.md)")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as folder:
        take = cut(args.take, args.frames, folder)
        avatars = [avatar_file(a, folder) for a in args.avatar]
        rows = [round_trip(take, enc, play, folder) for enc, play in ROWS + tuple((a, a) for a in avatars)]
        text = report(rows, take)
    print(text)
    if args.md:
        with atomic_path(args.md) as tmp:
            Path(tmp).write_text(text, encoding="utf-8")


if __name__ == "__main__":
    main()
