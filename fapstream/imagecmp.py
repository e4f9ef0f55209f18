"""Image comparison for golden-frame tests: a tolerance, a comparison result, a difference picture.

Pure: numpy and Pillow only, nothing else of fapstream, so frame checks, the test helpers and the
pytest plugin build on it without import cycles.

Tolerance. Renders are bit-identical from run to run and process to process on one GL platform (the
renderer binds lights in a fixed order, so float sums do not depend on hash seeds). On this project's
machines EGL and OSMesa both drive Mesa's llvmpipe and agree exactly, even with MSAA. Another Mesa or LLVM
version, or a CPU with other SIMD widths (llvmpipe compiles shaders for the CPU it runs on), can round
differently, and MSAA edge coverage may be resolved differently by other drivers. So goldens are rendered
with MSAA off, and the default :class:`Tolerance` allows each channel to differ by up to ``pixel`` levels
everywhere and a small ``fraction`` of pixels to differ by more (silhouette pixels that flip between
object and background), as long as the mean difference stays under ``mean`` (which catches a global
shift of colour or brightness). A wrong colour, light, camera or shape fails.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

__all__ = ["DEFAULT_TOLERANCE", "ImageComparison", "Tolerance", "as_rgb", "compare_images", "default_failure_dir",
           "difference_image", "load_png"]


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


def as_rgb(image) -> np.ndarray:
    """An image as (H, W, 3) uint8 (grey expanded, alpha dropped); ValueError for anything else."""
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
    a, e = as_rgb(actual), as_rgb(expected)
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
    a, e = as_rgb(actual), as_rgb(expected)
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


def default_failure_dir(golden_path):
    """Where failure images go: $FAPSTREAM_GOLDEN_FAILURES, else ``_failures/`` beside the golden."""
    from pathlib import Path

    env = os.environ.get("FAPSTREAM_GOLDEN_FAILURES")
    return Path(env) if env else Path(golden_path).parent / "_failures"
