"""Golden images of the renderer, and the golden-image tools of fapstream.testing themselves.

Regenerate the goldens with ``pytest --update-goldens`` (or ``python scripts/update_goldens.py``) and look
at them before committing.
"""

import shutil
from pathlib import Path

import numpy as np
import pytest

from fapstream.face.rig import PART_NAMES
from fapstream.render import CameraSettings, Renderer, RenderSettings
from fapstream.testing import (
    Tolerance,
    WobbleSource,
    assert_matches_golden,
    compare_images,
    load_png,
    parts_mesh,
    sphere_mesh,
    torus_mesh,
)

HERE = Path(__file__).resolve().parent
GOLDENS = HERE / "goldens" / "render"
FAILURES = HERE / "_failures"
SIZE = dict(width=160, height=128)  # msaa stays off (the default) for goldens


def scene_sphere():
    faces, verts = sphere_mesh(3)
    with Renderer(faces, verts, settings=RenderSettings(**SIZE)) as r:
        return r.render(WobbleSource(verts, 10).positions(5))


def scene_parts():
    names = PART_NAMES + ("unknown",)
    faces, verts, part = parts_mesh(names, columns=5)
    with Renderer(faces, verts, part, names, settings=RenderSettings(**SIZE)) as r:
        return r.render(verts)


def scene_torus():
    faces, verts = torus_mesh()
    s = RenderSettings(**SIZE, camera=CameraSettings(yaw_deg=30, pitch_deg=25), background=(0.9, 0.9, 0.92))
    with Renderer(faces, verts, settings=s) as r:
        return r.render(WobbleSource(verts, 10, amplitude=0.05).positions(3))


SCENES = {"sphere_front": scene_sphere, "parts_palette": scene_parts, "torus_yaw_pitch": scene_torus}


@pytest.mark.parametrize("name", sorted(SCENES))
def test_render_matches_golden(name, update_goldens):
    assert_matches_golden(SCENES[name](), GOLDENS / f"{name}.png", update=update_goldens, failure_dir=FAILURES)


def test_an_altered_golden_fails_and_writes_difference_images(tmp_path):
    golden = tmp_path / "sphere_front.png"
    shutil.copy(GOLDENS / "sphere_front.png", golden)
    image = scene_sphere()
    assert_matches_golden(image, golden, failure_dir=tmp_path / "failures")  # the copy matches

    altered = load_png(golden).copy()
    altered[40:60, 60:90] = (255, 0, 255)
    from fapstream.testing import save_golden_png

    save_golden_png(altered, golden)
    with pytest.raises(AssertionError, match="sphere_front.png does not match") as info:
        assert_matches_golden(image, golden, failure_dir=tmp_path / "failures")
    assert "pytest --update-goldens" in str(info.value)
    out = tmp_path / "failures"
    np.testing.assert_array_equal(load_png(out / "sphere_front-actual.png"), image)
    np.testing.assert_array_equal(load_png(out / "sphere_front-expected.png"), altered)
    diff = load_png(out / "sphere_front-diff.png").astype(int)
    assert diff[50, 75, 0] > 200
    assert diff[5, 5, 0] < 60  # red where they differ, dim elsewhere

    assert_matches_golden(image, golden, update=True)  # update rewrites the golden
    np.testing.assert_array_equal(load_png(golden), image)


def test_missing_golden_says_how_to_create_it(tmp_path):
    img = np.zeros((16, 16, 3), np.uint8)
    with pytest.raises(AssertionError, match="does not exist.*--update-goldens"):
        assert_matches_golden(img, tmp_path / "nope.png", failure_dir=tmp_path / "f")
    assert (tmp_path / "f" / "nope-actual.png").is_file()


def test_compare_images_measures_and_judges():
    rng = np.random.default_rng(0)
    a = rng.integers(0, 256, (32, 48, 3), dtype=np.uint8)
    same = compare_images(a, a.copy())
    assert same.passed
    assert same.max_abs_diff == 0
    assert same.mean_abs_diff == 0
    assert bool(same)

    noisy = np.clip(a.astype(int) + rng.integers(-1, 2, a.shape), 0, 255).astype(np.uint8)
    r = compare_images(noisy, a)
    assert r.passed
    assert r.max_abs_diff == 1
    assert r.fraction_over == 0
    shifted = np.clip(a.astype(int) + 3, 0, 255).astype(np.uint8)
    r = compare_images(shifted, a)
    assert not r.passed
    assert r.fraction_over == 0  # a global shift fails on the mean, not per pixel

    edge = a.copy()
    edge[0, :2] = 255 - edge[0, :2]  # two flipped pixels of 1536: within the default fraction
    assert compare_images(edge, a, Tolerance(pixel=8, fraction=0.002, mean=2.0)).passed

    block = a.copy()
    block[:8, :8] = 255 - block[:8, :8]
    r = compare_images(block, a)
    assert not r.passed
    assert r.pixels_over > 50
    assert "differ by more than" in r.describe()
    assert compare_images(a, a, Tolerance.exact()).passed  # exact on identical images passes
    assert compare_images(noisy, a, 0).passed is False  # an int tolerance is the per-pixel limit

    r = compare_images(a[:16], a)
    assert not r.passed
    assert "shape" in r.describe()
