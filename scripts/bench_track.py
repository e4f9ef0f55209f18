#!/usr/bin/env python
"""Speed of ``fapplay track`` at 640x480, 25 fps, beside its parts, in one run.

The clip: the samples smile, speech and blink_turn back to back (11 s, 275 frames: a smile, speech, blinks and
head turns), played by fapplay on the built-in head at 640x480 and kept in ``build/bench_track/`` (made once;
``--rebuild`` makes it again). Timed on it, one after the other:

- decode only: the tracker's own source (:func:`fapstream.track.video.open_video`, PyAV), every picture to RGB;
- MediaPipe FaceMesh alone (``solutions.face_mesh``, 478 landmarks with the iris) on the decoded pictures,
  held in memory: static-image mode (the detector on every picture), tracking (video) mode looking for one
  face, and tracking mode looking for up to as many faces as the tracker does (it reports pictures with
  several; MediaPipe runs its detector again whenever it follows fewer faces than it looks for);
- the whole ``fapplay track clip.mp4 -o out.fap`` path (:func:`fapstream.pipeline.track.track_video`):
  decode, landmarks, the FAP analysis, the One-Euro filter and writing the .fap, the model's start included.

Each is printed as frames per second and as times real time at 25 fps (1x: as fast as the clip plays), with
the machine's core count and load average, since absolute speeds on a shared machine vary from day to day and
the ratios are what compares. ``--markdown`` prints the table for the README as well.

Usage: python scripts/bench_track.py [--markdown] [--repeat N] [--rebuild]
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("GLOG_minloglevel", "2")  # quiet MediaPipe

ROOT = Path(__file__).resolve().parent.parent
OUT = ROOT / "build" / "bench_track"
SAMPLES = ("smile", "speech", "blink_turn")
SIZE = (640, 480)
FPS = 25.0


def make_clip(rebuild: bool = False) -> Path:
    """The benchmark clip (made on first use): the samples back to back, played at 640x480."""
    from fapstream.mpeg4 import read_fap, write_fap

    OUT.mkdir(parents=True, exist_ok=True)
    clip = OUT / f"bench_{SIZE[0]}x{SIZE[1]}.mp4"
    if clip.is_file() and not rebuild:
        return clip
    frames = []
    for name in SAMPLES:
        stream = read_fap(ROOT / "samples" / f"{name}.fap")
        assert stream.header.fps == FPS, (name, stream.header.fps)
        first = stream.frames[0].number
        frames += [dataclasses.replace(f, number=len(frames) + f.number - first) for f in stream.frames]
    fap = OUT / "bench.fap"
    write_fap(fap, frames, FPS, name="+".join(SAMPLES))
    print(f"rendering {clip.relative_to(ROOT)} ({len(frames)} frames) ...", flush=True)
    subprocess.run([sys.executable, "-m", "fapstream", str(fap), "-o", str(clip), "--size", f"{SIZE[0]}x{SIZE[1]}",
                    "-q"], check=True)
    return clip


def decode(clip: Path, keep: bool = False) -> tuple[int, float, list]:
    """(pictures, seconds, the pictures if ``keep``) of decoding the clip to RGB as the tracker does."""
    from fapstream.track.video import open_video

    pictures = []
    t = time.perf_counter()
    n = 0
    with open_video(clip) as source:
        for _, rgb in source:
            n += 1
            if keep:
                pictures.append(rgb)
    return n, time.perf_counter() - t, pictures


def facemesh(pictures: list, static: bool, faces: int) -> tuple[int, float, int]:
    """(pictures, seconds, pictures with a face) of MediaPipe FaceMesh alone over ``pictures``."""
    import mediapipe as mp

    mesh = mp.solutions.face_mesh.FaceMesh(static_image_mode=static, max_num_faces=faces, refine_landmarks=True,
                                           min_detection_confidence=0.5, min_tracking_confidence=0.5)
    try:
        mesh.process(pictures[0])  # the graph starts on the first picture: not part of the rate
        found = 0
        t = time.perf_counter()
        for rgb in pictures:
            found += bool(mesh.process(rgb).multi_face_landmarks)
        return len(pictures), time.perf_counter() - t, found
    finally:
        mesh.close()


def track(clip: Path) -> tuple[int, float, int]:
    """(pictures, seconds, tracked pictures) of the whole fapplay track path into a .fap."""
    from fapstream.pipeline.track import track_video

    with tempfile.TemporaryDirectory() as tmp:
        t = time.perf_counter()
        done = track_video(clip, os.path.join(tmp, "out.fap"))
        dt = time.perf_counter() - t
    return done.report["frames"], dt, done.report["tracked_frames"]


def best(fn, repeat: int):
    """The fastest of ``repeat`` runs of ``fn()`` -> (count, seconds, ...)."""
    return min((fn() for _ in range(repeat)), key=lambda r: r[1])


def rows(clip: Path, repeat: int) -> list[tuple[str, int, float, str]]:
    """(what, pictures, seconds, note) of each step."""
    from fapstream.track.tracker import Tracker

    tracker_faces = Tracker.__dataclass_fields__["max_faces"].default
    out = []
    n, dt, _ = best(lambda: decode(clip), repeat)
    out.append(("decode only (PyAV, to RGB)", n, dt, ""))
    _, _, pictures = decode(clip, keep=True)
    for what, static, faces in (("FaceMesh, static-image mode", True, 1),
                                ("FaceMesh, tracking mode, 1 face", False, 1),
                                (f"FaceMesh, tracking mode, up to {tracker_faces} faces", False, tracker_faces)):
        n, dt, found = best(lambda s=static, f=faces: facemesh(pictures, s, f), repeat)
        out.append((what, n, dt, f"face in {found}"))
    pictures.clear()  # the decoded clip is let go before the whole path runs
    n, dt, tracked = best(lambda: track(clip), repeat)
    out.append(("fapplay track -o out.fap (all of it)", n, dt, f"tracked {tracked}"))
    return out


def table(results, markdown: bool) -> str:
    """The results as text or as a Markdown table."""
    head = ("step", "frames", "seconds", "frames/s", "x real time", "")
    body = [(what, str(n), f"{dt:.2f}", f"{n / dt:.1f}", f"{n / dt / FPS:.2f}x", note)
            for what, n, dt, note in results]
    if markdown:
        lines = ["| " + " | ".join(head[:5]) + " |", "|" + "---|" * 5]
        lines += ["| " + " | ".join(r[:5]) + " |" for r in body]
        return "\n".join(lines)
    widths = [max(len(r[i]) for r in (head, *body)) for i in range(len(head))]
    return "\n".join("  ".join(c.ljust(w) if i in (0, 5) else c.rjust(w) for i, (c, w) in
                               enumerate(zip(r, widths, strict=True))).rstrip() for r in (head, *body))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--markdown", action="store_true", help="also print the table in Markdown for the README")
    ap.add_argument("--repeat", type=int, default=3, help="runs of each step, the fastest kept [3]")
    ap.add_argument("--rebuild", action="store_true", help="render the clip again")
    args = ap.parse_args()
    clip = make_clip(args.rebuild)
    load = os.getloadavg()
    results = rows(clip, max(1, args.repeat))
    cores = os.cpu_count()
    print(f"{clip.relative_to(ROOT)}: {SIZE[0]}x{SIZE[1]}, {FPS:g} fps, {results[0][1]} frames; {cores} cores, load "
          f"average {load[0]:.1f} at the start, {os.getloadavg()[0]:.1f} at the end; best of {max(1, args.repeat)}")
    print(table(results, markdown=False))
    if args.markdown:
        print()
        print(table(results, markdown=True))
    return 0


if __name__ == "__main__":
    sys.exit(main())
