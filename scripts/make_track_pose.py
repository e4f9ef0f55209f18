#!/usr/bin/env python
"""Fit the tracker's head-angle correction (``fapstream/data/track_pose.npz``; :mod:`fapstream.track.analysis`).

MediaPipe FaceMesh moves the landmarks a head pose is fitted to with the face (a dropped jaw, raised brows), and
reads a head turned 20 degrees as pitched down by 2-4: the fitted angles carry a bias that depends on the
expression and on the pose itself. This script measures it where the truth is known and fits a linear model of
it, which the tracker adds to its angles:

1. **Training videos**: the sample streams (smile, speech, surprise, expressions, blink_turn) and one stream
   made here (the samples' low-level FAPs back to back with seeded head turns up to +-20 degrees yaw, +-10 pitch,
   +-8 roll and gaze: :func:`head_stream`), each played by fapplay on both built-in faces at 640x480 (cached in
   the work folder). None of them is the evaluation's (``scripts/track_eval.py``: real capture motion, other
   seeds).
2. **Per picture**: FaceMesh in tracking mode; the analysis without the correction
   (``FapAnalyser(neutral, correct_pose=False)``, the neutral the first picture); the features
   (:func:`fapstream.track.analysis.pose_features`: the frame's linear FAP values and the fitted angles, their
   squares and products) and the target, the true angles minus the fitted ones (degrees).
3. **Fit**: ridge regression, the ridge chosen from a ladder by leave-one-video-out cross-validation; written
   with the FAP numbers the features follow, the ridge, the cross-validated and raw RMS errors and the videos.

Usage: python scripts/make_track_pose.py [--work build/track_pose] [--out fapstream/data/track_pose.npz]
Needs the ``track`` extra (pip install -e '.[track]').
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "scripts"))
from track_eval import smooth_curve  # noqa: E402 - the evaluation's curves, other seeds and ranges here

SAMPLES = ("smile", "speech", "surprise", "expressions", "blink_turn")
FACES = ("default", "ict")
SIZE = (640, 480)
FPS = 25.0
SEED = 100  # the head-motion stream's (the evaluation uses others)
RIDGES = (1e-4, 1e-3, 1e-2, 1e-1)
DEG = np.radians(1.0) / 1e-5  # FAP angle units per degree


def head_stream(path: Path) -> Path:
    """The samples' low-level FAPs back to back (smile, speech, surprise, twice over) with seeded head turns and
    gaze, after a second of the neutral: the training stream with head motion."""
    from fapstream import FapFrame, read_fap, write_fap

    rows = [np.where(f.mask, f.values, 0.0) for s in ("smile", "speech", "surprise", "smile", "speech")
            for f in read_fap(ROOT / "samples" / f"{s}.fap").frames]
    v = np.array(rows)
    n = len(v)
    rng = np.random.default_rng(SEED)
    for num, (bound, lo, hi) in {48: (10, 0.1, 0.4), 49: (20, 0.08, 0.3), 50: (8, 0.1, 0.4)}.items():
        v[:, num - 1] = smooth_curve(rng, n, bound * DEG, lo, hi)
    for nums, (bound, lo, hi) in {(23, 24): (15, 0.15, 0.6), (25, 26): (10, 0.15, 0.6)}.items():
        curve = smooth_curve(rng, n, bound * DEG, lo, hi)
        for k in nums:
            v[:, k - 1] = curve
    ease = np.clip(np.arange(n) / 15.0, 0.0, 1.0)
    v *= (ease * ease * (3 - 2 * ease))[:, None]
    used = sorted(set((np.flatnonzero(np.abs(v).max(axis=0) > 0) + 1).tolist()) - {1, 2})
    lead = int(FPS)
    frames = [FapFrame.from_values(j, {k: 0.0 for k in used}) for j in range(lead)]
    frames += [FapFrame.from_values(lead + j, {k: float(np.round(v[j, k - 1])) for k in used}) for j in range(n)]
    write_fap(path, frames, FPS, name=f"track pose training: samples with head motion, seed {SEED}")
    return path


def landmarks(stream: Path, face: str, work: Path) -> np.ndarray:
    """(pictures, 478, 3) FaceMesh landmarks of the stream played on ``face`` (render and landmarks cached)."""
    import fapstream
    from fapstream.track.facemesh import FaceMesh
    from fapstream.track.video import open_video

    video = work / f"{stream.stem}_{face}.mp4"
    cache = video.with_suffix(".landmarks.npy")
    if cache.exists() and cache.stat().st_mtime >= stream.stat().st_mtime:
        return np.load(cache)
    t0 = time.perf_counter()
    fapstream.play(stream, video, bank=face, size=SIZE)
    with open_video(video) as source, FaceMesh(video=True) as mesh:
        found = [mesh(rgb) for _, rgb in source]
    if any(lm is None for lm in found):
        raise SystemExit(f"{video}: FaceMesh lost the face; the training needs every picture")
    out = np.array(found)
    np.save(cache, out)
    print(f"  {video.name}: {len(out)} pictures ({time.perf_counter() - t0:.0f} s)", flush=True)
    return out


def samples_of(lms: np.ndarray, truth: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(features, targets) of one video: the uncorrected analysis' features per picture and the true minus the
    fitted angles (degrees)."""
    from fapstream.face.pose import head_angles
    from fapstream.track.analysis import FapAnalyser, face_axes, pose_features

    a = FapAnalyser(lms[0], correct_pose=False)
    n = min(len(lms), len(truth))
    X, Y = [], []
    for i in range(n):
        face = face_axes(lms[i])
        pose = a.pose(face)
        angles = np.degrees(head_angles(pose.rotation))
        X.append(pose_features(angles, a.linear_values(face, pose, pose.rotation)))
        Y.append(truth[i, 47:50] / DEG - angles)
    return np.array(X), np.array(Y)


def ridge(X: np.ndarray, Y: np.ndarray, lam: float) -> np.ndarray:
    return np.linalg.solve(X.T @ X + lam * len(X) * np.eye(X.shape[1]), X.T @ Y)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--work", type=Path, default=ROOT / "build" / "track_pose")
    p.add_argument("--out", type=Path, default=ROOT / "fapstream" / "data" / "track_pose.npz")
    args = p.parse_args(argv)
    os.environ.setdefault("GLOG_minloglevel", "2")
    from fapstream import read_fap
    from fapstream.track.analysis import FapAnalyser

    args.work.mkdir(parents=True, exist_ok=True)
    streams = [ROOT / "samples" / f"{s}.fap" for s in SAMPLES] + [head_stream(args.work / "head_motion.fap")]
    videos, Xs, Ys = [], [], []
    for stream in streams:
        truth = np.array([np.where(f.mask, f.values, 0.0) for f in read_fap(stream).frames])
        for face in FACES:
            X, Y = samples_of(landmarks(stream, face, args.work), truth)
            videos.append(f"{stream.name} on {face}")
            Xs.append(X)
            Ys.append(Y)
    X, Y = np.concatenate(Xs), np.concatenate(Ys)
    cv = {}
    for lam in RIDGES:
        err = [np.mean((Ys[k] - Xs[k] @ ridge(np.concatenate(Xs[:k] + Xs[k + 1:]),
                                               np.concatenate(Ys[:k] + Ys[k + 1:]), lam)) ** 2)
               for k in range(len(Xs))]
        cv[lam] = float(np.sqrt(np.mean(err)))
    lam = min(cv, key=cv.get)
    weights = ridge(X, Y, lam)
    raw = float(np.sqrt(np.mean(Y ** 2)))
    first = np.load(args.work / f"{streams[0].stem}_{FACES[0]}.landmarks.npy")[0]
    faps = FapAnalyser(first, correct_pose=False).linear.numbers  # the order the features follow
    args.out.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(args.out, weights=weights.astype(np.float64), faps=np.asarray(faps, np.int16),
                        ridge=lam, cv_rms_deg=cv[lam], raw_rms_deg=raw, videos=np.array(videos),
                        size=np.array(SIZE), seed=SEED)
    print(f"{len(X)} pictures from {len(videos)} videos; ridge {lam:g} (leave-one-video-out RMS "
          + ", ".join(f"{k:g}: {v:.3f}" for k, v in cv.items()) + f" deg); angle error RMS {raw:.3f} deg "
          f"uncorrected, {cv[lam]:.3f} cross-validated; wrote {args.out.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
