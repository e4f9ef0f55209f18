"""Golden-image testing: compare renders with committed reference PNGs, for fapstream's tests and yours.

Tolerance. Renders are bit-identical from run to run and process to process on one GL platform (the
renderer binds lights in a fixed order, so float sums do not depend on hash seeds). On this project's
machines EGL and OSMesa both drive Mesa's llvmpipe and agree exactly, even with MSAA. Another Mesa or LLVM
version, or a CPU with other SIMD widths (llvmpipe compiles shaders for the CPU it runs on), can round
differently, and MSAA edge coverage may be resolved differently by other drivers. So goldens are rendered
with MSAA off, and the default :class:`Tolerance` allows each channel to differ by up to ``pixel`` levels
everywhere and a small ``fraction`` of pixels to differ by more (silhouette pixels that flip between
object and background), as long as the mean difference stays under ``mean`` (which catches a global
shift of colour or brightness). A wrong colour, light, camera or shape fails.

Update goldens with ``pytest --update-goldens`` (or ``python scripts/update_goldens.py``); look at the
new PNGs before committing them.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np


@dataclass(frozen=True)
class Tolerance:
    """How far an image may be from its golden: per-channel levels, share of pixels beyond that, mean."""

    pixel: int = 8  # a pixel is "different" if any channel differs by more than this (0..255)
    fraction: float = 0.002  # at most this share of pixels may be "different"
    mean: float = 1.0  # and the mean absolute difference over all channels must not exceed this

    @classmethod
    def exact(cls) -> "Tolerance":
        """No difference allowed at all."""
        return cls(pixel=0, fraction=0.0, mean=0.0)


DEFAULT_TOLERANCE = Tolerance()


@dataclass(frozen=True)
class ImageComparison:
    """The outcome of :func:`compare_images`."""

    passed: bool
    max_abs_diff: int  # largest channel difference
    mean_abs_diff: float  # over all pixels and channels
    fraction_over: float  # share of pixels with a channel differing by more than tolerance.pixel
    pixels_over: int
    tolerance: Tolerance
    shape_actual: tuple
    shape_expected: tuple

    def __bool__(self) -> bool:
        return self.passed

    def describe(self) -> str:
        """One line for a test failure message."""
        if self.shape_actual != self.shape_expected:
            return f"image shape {self.shape_actual} differs from golden shape {self.shape_expected}"
        t = self.tolerance
        return (f"max diff {self.max_abs_diff}, mean {self.mean_abs_diff:.3f} (limit {t.mean}), "
                f"{self.pixels_over} px ({self.fraction_over:.4%}) differ by more than {t.pixel} "
                f"(limit {t.fraction:.4%})")


def _as_rgb(image) -> np.ndarray:
    a = np.asarray(image)
    if a.ndim == 2:
        a = np.repeat(a[:, :, None], 3, axis=2)
    if a.ndim != 3 or a.shape[2] not in (3, 4):
        raise ValueError(f"expected an (H, W, 3) image, got shape {a.shape}")
    if a.dtype != np.uint8:
        raise ValueError(f"expected uint8 pixels, got {a.dtype}")
    return a[:, :, :3]


def compare_images(actual, expected, tolerance: Tolerance | int | None = None) -> ImageComparison:
    """Compare two (H, W, 3) uint8 images; an int tolerance means ``Tolerance(pixel=that)``."""
    if tolerance is None:
        tolerance = DEFAULT_TOLERANCE
    elif isinstance(tolerance, (int, np.integer)):
        tolerance = Tolerance(pixel=int(tolerance))
    a, e = _as_rgb(actual), _as_rgb(expected)
    if a.shape != e.shape:
        return ImageComparison(False, 255, 255.0, 1.0, int(a.shape[0] * a.shape[1]), tolerance, a.shape, e.shape)
    diff = np.abs(a.astype(np.int16) - e.astype(np.int16))
    per_pixel = diff.max(axis=2)
    over = int((per_pixel > tolerance.pixel).sum())
    fraction = over / per_pixel.size
    mean = float(diff.mean())
    passed = fraction <= tolerance.fraction and mean <= tolerance.mean
    return ImageComparison(passed, int(diff.max(initial=0)), mean, fraction, over, tolerance, a.shape, e.shape)


def difference_image(actual, expected, gain: float = 4.0) -> np.ndarray:
    """(H, W, 3) uint8 picture of where two images differ: grey copy of the golden, differences in red."""
    a, e = _as_rgb(actual), _as_rgb(expected)
    if a.shape != e.shape:
        h, w = max(a.shape[0], e.shape[0]), max(a.shape[1], e.shape[1])
        pa, pe = np.zeros((h, w, 3), np.uint8), np.zeros((h, w, 3), np.uint8)
        pa[:a.shape[0], :a.shape[1]], pe[:e.shape[0], :e.shape[1]] = a, e
        a, e = pa, pe
    d = np.abs(a.astype(np.int16) - e.astype(np.int16)).max(axis=2).astype(np.float32)
    grey = e.astype(np.float32).mean(axis=2) * 0.35
    out = np.repeat(grey[:, :, None], 3, axis=2)
    out[:, :, 0] = np.maximum(out[:, :, 0], np.minimum(d * gain, 255.0))
    out[d > 0, 1] *= 0.5
    return out.clip(0, 255).astype(np.uint8)


def load_png(path) -> np.ndarray:
    """(H, W, 3) uint8 pixels of a PNG."""
    from PIL import Image

    with Image.open(os.fspath(path)) as im:
        return np.asarray(im.convert("RGB"))


def save_png(image, path) -> None:
    """Write an (H, W, 3) uint8 image as PNG (atomically), creating its folder."""
    from .render.video import save_png as _save

    Path(path).parent.mkdir(parents=True, exist_ok=True)
    _save(_as_rgb(image), path, compress_level=9)


def default_failure_dir(golden_path) -> Path:
    """Where failure images go: $FAPSTREAM_GOLDEN_FAILURES, else ``_failures/`` beside the golden."""
    env = os.environ.get("FAPSTREAM_GOLDEN_FAILURES")
    return Path(env) if env else Path(golden_path).parent / "_failures"


def assert_matches_golden(image, golden_path, tolerance: Tolerance | int | None = None, update: bool = False,
                          failure_dir=None) -> ImageComparison:
    """Assert an (H, W, 3) uint8 image matches the golden PNG; with ``update`` rewrite the golden instead.

    On failure (or a missing golden) writes ``<name>-actual.png``, ``<name>-expected.png`` and
    ``<name>-diff.png`` into ``failure_dir`` and raises AssertionError naming them.
    """
    golden_path = Path(golden_path)
    image = _as_rgb(image)
    if update:
        save_png(image, golden_path)
        return compare_images(image, image, tolerance)
    out = Path(failure_dir) if failure_dir is not None else default_failure_dir(golden_path)
    stem = golden_path.stem
    if not golden_path.is_file():
        save_png(image, out / f"{stem}-actual.png")
        raise AssertionError(f"golden {golden_path} does not exist; the render is in {out / (stem + '-actual.png')}; "
                             f"create it with `pytest --update-goldens` and check the picture")
    expected = load_png(golden_path)
    result = compare_images(image, expected, tolerance)
    if not result.passed:
        save_png(image, out / f"{stem}-actual.png")
        save_png(expected, out / f"{stem}-expected.png")
        save_png(difference_image(image, expected), out / f"{stem}-diff.png")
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
    """PlayOptions from ``options`` plus keyword play options spelled as in YAML (size="320x240", camera={"yaw": 30})."""
    from .pipeline.config import apply_mapping
    from .pipeline.play import PlayOptions

    opts = options or PlayOptions()
    if play_options:
        opts, _ = apply_mapping(opts, dict(play_options), "play options", "", os.getcwd())
    return opts


def check_fap_frames(fap, golden_dir, frames=None, tolerance=None, update: bool = False, failure_dir=None,
                     options=None, bank=None, **play_options):
    """Render chosen frames of a .fap and compare them with the golden PNGs in ``golden_dir`` (see fapstream.pipeline.goldens).

    ``frames``: output frame numbers (default: the goldens' own, or 3 spread over the clip); ``tolerance``: a
    :class:`Tolerance`, a mapping or ``"pixel=8,fraction=0.002,mean=1"``; ``bank``: a bank spec or a
    :class:`~fapstream.bank.bank.Bank` already in memory; other keywords are play options as in YAML
    (``size="320x240"``, ``camera={"yaw": 30}``, ``seed=1``). Returns a
    :class:`~fapstream.pipeline.goldens.CheckResult` (``.passed``, ``.frames``, ``.report()``); never raises on a mismatch.
    """
    from dataclasses import replace

    from .pipeline.goldens import check_frames

    if isinstance(bank, (str, os.PathLike)):
        play_options = {**play_options, "bank": os.fspath(bank)}
        bank = None
    opts = _check_options(options, play_options)
    if bank is not None:
        opts = replace(opts, bank=f"(in memory) {bank.name}")  # what golden.json records for a Bank object
    return check_frames(fap, golden_dir, frames=frames, tolerance=tolerance, update=update, failure_dir=failure_dir,
                        options=opts, bank=bank)


def assert_fap_matches_golden(fap, golden_dir, frames=None, tolerance=None, update: bool = False, failure_dir=None,
                              options=None, bank=None, **play_options):
    """Like :func:`check_fap_frames`, but raise AssertionError (one line per frame, and the image paths) on a mismatch."""
    result = check_fap_frames(fap, golden_dir, frames=frames, tolerance=tolerance, update=update,
                              failure_dir=failure_dir, options=options, bank=bank, **play_options)
    if not result.passed:
        raise AssertionError(f"{os.fspath(fap)}: {result.summary()}; if the change is intended, update the goldens "
                             f"(pytest --update-goldens, or fapplay check ... --update)\n{result.report()}")
    return result
