"""Golden-image testing: compare renders with committed reference PNGs, for fapstream's tests and yours.

The comparison itself (:class:`Tolerance`, :func:`compare_images`, :func:`difference_image`) lives in
:mod:`fapstream.imagecmp`; frame checks of .fap streams in :mod:`fapstream.pipeline.goldens`. This module
is the thin layer a test suite uses: assertions that write actual/expected/difference PNGs, test meshes
and frame sources, and what a written video holds (:func:`probe_media`, :func:`read_video_frames`).

Update goldens with ``pytest --update-goldens`` (or ``python scripts/update_goldens.py``); look at the
new PNGs before committing them.
"""

from __future__ import annotations

import os
import re
import subprocess
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path

import numpy as np

from .imagecmp import (
    DEFAULT_TOLERANCE,
    ImageComparison,
    Tolerance,
    as_rgb,
    compare_images,
    default_failure_dir,
    difference_image,
    load_png,
)
from .pipeline.goldens import save_golden_png

__all__ = ["DEFAULT_TOLERANCE", "ImageComparison", "MediaInfo", "Tolerance", "WobbleSource",
           "assert_fap_matches_golden", "assert_matches_golden", "check_fap_frames", "compare_images",
           "default_failure_dir", "difference_image", "load_png", "parts_mesh", "probe_media", "read_video_frames",
           "save_golden_png", "sphere_mesh", "torus_mesh"]


def assert_matches_golden(image, golden_path, tolerance: Tolerance | int | None = None, update: bool = False,
                          failure_dir=None) -> ImageComparison:
    """Assert an (H, W, 3) uint8 image matches the golden PNG; with ``update`` rewrite the golden instead.

    On failure (or a missing golden) writes ``<name>-actual.png``, ``<name>-expected.png`` and
    ``<name>-diff.png`` into ``failure_dir`` and raises AssertionError naming them.
    """
    golden_path = Path(golden_path)
    image = as_rgb(image)
    if update:
        save_golden_png(image, golden_path)
        return compare_images(image, image, tolerance)
    out = Path(failure_dir) if failure_dir is not None else default_failure_dir(golden_path)
    stem = golden_path.stem
    if not golden_path.is_file():
        save_golden_png(image, out / f"{stem}-actual.png")
        raise AssertionError(f"golden {golden_path} does not exist; the render is in {out / (stem + '-actual.png')}; "
                             f"create it with `pytest --update-goldens` and check the picture")
    expected = load_png(golden_path)
    result = compare_images(image, expected, tolerance)
    if not result.passed:
        save_golden_png(image, out / f"{stem}-actual.png")
        save_golden_png(expected, out / f"{stem}-expected.png")
        save_golden_png(difference_image(image, expected), out / f"{stem}-diff.png")
        raise AssertionError(f"{golden_path.name} does not match: {result.describe()}; see {out}/{stem}-"
                             f"{{actual,expected,diff}}.png; if the change is intended, run "
                             f"`pytest --update-goldens`")
    return result


# ------------------------------------------------------------------------------------------ test meshes


def sphere_mesh(subdivisions: int = 3, radius: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """An icosphere: (faces (T, 3) int64, vertices (V, 3) float64), 20 * 4**subdivisions triangles."""
    import trimesh

    m = trimesh.creation.icosphere(subdivisions=subdivisions, radius=radius)
    return np.asarray(m.faces, dtype=np.int64), np.asarray(m.vertices, dtype=np.float64)


def torus_mesh(major: float = 1.0, minor: float = 0.4, sections: tuple[int, int] = (48, 24)):
    """A torus in the x-y plane: (faces (T, 3) int64, vertices (V, 3) float64)."""
    import trimesh

    m = trimesh.creation.torus(major_radius=major, minor_radius=minor, major_sections=sections[0],
                               minor_sections=sections[1])
    return np.asarray(m.faces, dtype=np.int64), np.asarray(m.vertices, dtype=np.float64)


def parts_mesh(part_names: tuple[str, ...], columns: int = 5, subdivisions: int = 2):
    """One small sphere per part name on a grid (row-major, top left first), for checking materials.

    Returns (faces (T, 3), vertices (V, 3), face_part (T,)).
    """
    f1, v1 = sphere_mesh(subdivisions, radius=0.42)
    faces, verts, parts = [], [], []
    rows = -(-len(part_names) // columns)
    for k in range(len(part_names)):
        r, c = divmod(k, columns)
        offset = np.array([c - (columns - 1) / 2, (rows - 1) / 2 - r, 0.0])
        faces.append(f1 + k * len(v1))
        verts.append(v1 + offset)
        parts.append(np.full(len(f1), k))
    return np.concatenate(faces), np.concatenate(verts), np.concatenate(parts)


class WobbleSource:
    """A picklable frame source: a mesh rippling over time, positions computed on demand.

    ``positions(i)`` (V, 3) = neutral scaled by ``1 + amplitude * sin(0.25 i + 3 y) * cos(2 x)``.
    """

    def __init__(self, neutral: np.ndarray, n_frames: int, amplitude: float = 0.08):
        self.neutral = np.asarray(neutral, dtype=np.float64)  # (V, 3)
        self.n_frames = int(n_frames)
        self.amplitude = float(amplitude)

    def __len__(self) -> int:
        return self.n_frames

    def positions(self, i: int) -> np.ndarray:
        """(V, 3) vertex positions of frame ``i``."""
        v = self.neutral
        return v * (1.0 + self.amplitude * np.sin(0.25 * i + 3.0 * v[:, 1:2]) * np.cos(2.0 * v[:, 0:1]))


# ------------------------------------------------------------------------------- .fap golden frames


def _check_options(options, play_options: dict):
    """PlayOptions from ``options`` plus keyword play options spelled as in YAML (size="320x240",
    camera={"yaw": 30})."""
    from .pipeline.config import apply_mapping
    from .pipeline.options import PlayOptions

    opts = options or PlayOptions()
    if play_options:
        opts, _ = apply_mapping(opts, dict(play_options), "play options", "", os.getcwd())
    return opts


def check_fap_frames(fap, golden_dir, frames=None, tolerance=None, update: bool = False, failure_dir=None,
                     options=None, bank=None, **play_options):
    """Render chosen frames of a .fap and compare them with the golden PNGs in ``golden_dir`` (see
    :mod:`fapstream.pipeline.goldens`).

    ``frames``: output frame numbers (default: the goldens' own, or 3 spread over the clip); ``tolerance``: a
    :class:`Tolerance`, a mapping or ``"pixel=8,fraction=0.002,mean=1"``; ``bank``: a bank spec or a
    :class:`~fapstream.bank.bank.Bank` already in memory; other keywords are play options as in YAML
    (``size="320x240"``, ``camera={"yaw": 30}``, ``seed=1``). Returns a
    :class:`~fapstream.pipeline.goldens.CheckResult` (``.passed``, ``.frames``, ``.report()``); never raises on a
    mismatch.
    """
    from .pipeline.goldens import check_frames

    if isinstance(bank, (str, os.PathLike)):
        play_options = {**play_options, "bank": os.fspath(bank)}
        bank = None
    opts = _check_options(options, play_options)
    return check_frames(fap, golden_dir, frames=frames, tolerance=tolerance, update=update, failure_dir=failure_dir,
                        options=opts, bank=bank)


def assert_fap_matches_golden(fap, golden_dir, frames=None, tolerance=None, update: bool = False, failure_dir=None,
                              options=None, bank=None, **play_options):
    """Like :func:`check_fap_frames`, but raise AssertionError (one line per frame, and the image paths) on a
    mismatch."""
    result = check_fap_frames(fap, golden_dir, frames=frames, tolerance=tolerance, update=update,
                              failure_dir=failure_dir, options=options, bank=bank, **play_options)
    if not result.passed:
        raise AssertionError(f"{os.fspath(fap)}: {result.summary()}; if the change is intended, update the goldens "
                             f"(pytest --update-goldens, or update=True)\n{result.report()}")
    return result


# ------------------------------------------------------------------------------------- written videos


@dataclass(frozen=True)
class MediaInfo:
    """What a video file holds: frame count, frame rate, size, and stream durations in seconds."""

    frames: int
    fps: Fraction
    width: int
    height: int
    video_duration: float
    audio_duration: float | None  # None when there is no audio stream
    codec: str
    pix_fmt: str


def probe_media(path: str | os.PathLike) -> MediaInfo:
    """Inspect a video by decoding it with ffmpeg (exact frame count and audio length; no ffprobe needed)."""
    import imageio_ffmpeg

    from .errors import RenderError
    from .render.ffmpeg import ffmpeg_exe, fps_fraction, tail

    path = os.fspath(path)
    header = subprocess.run([ffmpeg_exe(), "-hide_banner", "-nostdin", "-i", path], capture_output=True,
                            text=True).stderr
    line = next((ln for ln in header.splitlines() if re.search(r"Stream #.*: Video: ", ln)), None)
    if line is None:
        raise RenderError(f"{path}: no video stream found: {tail(header)}")
    desc = line.split(": Video: ", 1)[1]
    codec = re.split(r"[\s,]", desc)[0]
    pix_fmt = re.split(r"[,(]", desc.split(", ")[1])[0].strip() if ", " in desc else "?"
    size = re.search(r", (\d+)x(\d+)", desc)
    width, height = (int(size.group(1)), int(size.group(2))) if size else (0, 0)
    rate = re.search(r"([\d.]+k?) (?:fps|tbr)", desc)
    frames = imageio_ffmpeg.count_frames_and_secs(path)[0]
    fps = Fraction(0)
    if rate:
        r = rate.group(1)
        fps = fps_fraction(float(r[:-1]) * 1000 if r.endswith("k") else r)
    audio_duration = None
    if re.search(r"Stream #\S+.*?: Audio:", header):
        pcm = subprocess.run([ffmpeg_exe(), "-hide_banner", "-nostdin", "-v", "error", "-i", path, "-map", "0:a:0",
                              "-f", "s16le", "-ac", "1", "-ar", "48000", "-"], capture_output=True).stdout
        audio_duration = len(pcm) / 2 / 48000.0
    return MediaInfo(frames=frames, fps=fps, width=width, height=height,
                     video_duration=float(frames / fps) if fps else 0.0, audio_duration=audio_duration,
                     codec=codec, pix_fmt=pix_fmt)


def read_video_frames(path: str | os.PathLike) -> np.ndarray:
    """(N, H, W, 3) uint8: every frame of a video or GIF, decoded to RGB (for tests and small clips)."""
    import imageio_ffmpeg

    gen = imageio_ffmpeg.read_frames(os.fspath(path), pix_fmt="rgb24")
    meta = next(gen)
    w, h = meta["size"]
    return np.stack([np.frombuffer(buf, np.uint8).reshape(h, w, 3) for buf in gen])
