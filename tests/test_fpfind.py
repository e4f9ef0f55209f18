"""The FP finder (fapstream.face.fpfind) on held-out ARKit avatars (tests/avatars.py: ICT-FaceKit warped, permuted,
placed, in every format), against their true FPs.

The FPs declared placeable are :data:`fapstream.face.fpfind.PLACEABLE` (69: every FP a low-level FAP moves and every
FP the FAPU need, plus the eye corners and folds, 2.10, 8.9/8.10, 9.4-9.7, 9.10-9.14 and 11.4-11.6); on each of
four avatars whose seeds the finder was not tuned on, their median error is at most 3 mm and the worst at most
8 mm. Each source matters: without a named target, the eyeballs, the tongue or the head bone the FPs it places
are missing with the reason (or come from the landmarks when given); a cube is refused; an fp_map's FPs are kept
and measured from.
"""

from __future__ import annotations

import copy
import logging

import numpy as np
import pytest
from avatars import write_avatar, write_cube

from fapstream.errors import BankError
from fapstream.face.fpfind import FAP_FPS, LANDMARK_HOW, PLACEABLE, find_fps, zbuffer
from fapstream.importers.avatar import load_avatar_rig
from fapstream.mpeg4.fapu import REQUIRED_FPS

HELD_OUT = ((21, "gltf"), (32, "glb"), (43, "vrm1"), (54, "vrm0"))  # seeds the finder was not tuned on
MEDIAN_MM, WORST_MM = 3.0, 8.0


@pytest.fixture(scope="module")
def avatars(tmp_path_factory):
    folder = tmp_path_factory.mktemp("fpfind")
    return {seed: write_avatar(folder, fmt, seed=seed) for seed, fmt in HELD_OUT}


@pytest.fixture(scope="module")
def bare(avatars):
    """The rigs as loaded, without FPs: what the finder starts from."""
    return {seed: load_avatar_rig(a.path, find_fps=False) for seed, a in avatars.items()}


def _errors_mm(rig, avatar, fp: dict[str, int]) -> dict[str, float]:
    return {p: 1000 * float(np.linalg.norm(rig.neutral[v] - avatar.fp[p])) for p, v in fp.items()}


def _without(rig, *, names=(), eyes=False, pivot=False, tongue=False):
    """A copy of ``rig`` without some ARKit names (those starting so), its eyeballs, head bone or tongue part."""
    out = copy.copy(rig)
    out.meta = {**rig.meta, "arkit": {c: t for c, t in rig.meta["arkit"].items() if not c.startswith(tuple(names))}}
    out.fp = {}
    if eyes:
        out.eye_vertices, out.eye_centres = {}, {}
    if pivot:
        out.pivot = None
    if tongue:
        out.face_part = rig.face_part.copy()
        out.face_part[np.asarray(rig.part_names)[rig.face_part] == "tongue"] = rig.part_names.index("gums")
    return out


# ----- accuracy -------------------------------------------------------------------------------------------


@pytest.mark.parametrize("seed", [s for s, _ in HELD_OUT])
def test_the_placeable_fps_are_found_within_3_mm_median_and_8_mm_worst(avatars, bare, seed):
    rig, a = bare[seed], avatars[seed]
    result = find_fps(rig)
    assert set(result.fp) == set(PLACEABLE)
    assert set(FAP_FPS) <= set(result.fp) and set(REQUIRED_FPS) <= set(result.fp)
    assert set(result.fp) | set(result.missing) == set(a.fp)  # every FDP point: found or missing with a reason
    assert all(result.how[p] and result.missing.get(p) is None for p in result.fp)
    err = _errors_mm(rig, a, result.fp)
    assert np.median(list(err.values())) <= MEDIAN_MM, err
    worst = max(err, key=err.get)
    assert err[worst] <= WORST_MM, (worst, err[worst], result.how[worst])
    assert "symmetry plane" in result.frame


def test_the_finder_does_not_depend_on_where_the_face_stands(avatars, bare):
    """Moved sideways and forward, the symmetry plane is found again: the same vertices."""
    rig = bare[21]
    moved = copy.copy(rig)
    moved.neutral = rig.neutral + np.array([0.031, 0.0, -0.02])
    moved.eye_centres = {s: c + np.array([0.031, 0.0, -0.02]) for s, c in rig.eye_centres.items()}
    moved.pivot = rig.pivot + np.array([0.031, 0.0, -0.02])
    assert find_fps(moved).fp == find_fps(rig).fp


def test_the_default_loader_places_them_and_a_complete_fp_map_skips_the_finder(avatars):
    a = avatars[32]
    rig = load_avatar_rig(a.path)
    assert set(rig.fp) == set(PLACEABLE)
    assert rig.meta["fp_from"]["2.4"] == "found: mouthStretchLeft motion peak"
    given = {p: a.fp_vertex[p] for p in FAP_FPS}
    rig = load_avatar_rig(a.path, fp_map=given)
    assert rig.fp == given and set(rig.meta["fp_from"].values()) == {"fp_map"}


# ----- each source matters ----------------------------------------------------------------------------------


def test_without_mouth_smile_the_outer_corners_are_missing_or_from_the_landmarks(avatars, bare):
    rig, a = bare[21], avatars[21]
    result = find_fps(_without(rig, names=["mouthSmile"]))
    assert result.missing["8.3"] == "no mouthSmileLeft target to find the outer lip corner by"
    assert result.missing["8.4"] == "no mouthSmileRight target to find the outer lip corner by"
    assert result.missing["8.5"] == "needs 8.3, 8.1 and 8.2" and "5.1" in result.missing
    assert "2.4" in result.fp  # the inner corners come from mouthStretch
    landmarks = {"8.3": a.fp_vertex["8.3"], "8.4": a.fp_vertex["8.4"], "2.4": a.fp_vertex["2.4"]}
    result = find_fps(_without(rig, names=["mouthSmile"]), landmarks=landmarks)
    assert result.fp["8.3"] == a.fp_vertex["8.3"]
    assert result.how["8.3"] == LANDMARK_HOW + " (no mouthSmileLeft target to find the outer lip corner by)"
    assert {"8.5", "5.1"} <= set(result.fp)  # measured from the landmark's corner
    err = _errors_mm(rig, a, {p: result.fp[p] for p in ("8.5", "8.7", "5.1")})
    assert max(err.values()) < WORST_MM
    assert result.how["2.4"].startswith("mouthStretchLeft motion peak; FaceMesh ") and result.how["2.4"].endswith(
        " mm away")  # found otherwise: cross-checked


def test_without_mouth_stretch_jaw_open_or_eye_blink_their_fps_are_missing(bare):
    rig = bare[32]
    result = find_fps(_without(rig, names=["mouthStretch"]))
    assert result.missing["2.4"] == "no mouthStretchLeft target to find the inner lip corner by"
    assert result.missing["2.6"] == "needs 2.4, 2.2 and 2.3"
    result = find_fps(_without(rig, names=["jawOpen"]))
    assert result.missing["2.2"] == "no jawOpen target to tell the lips apart by"
    assert {"2.1", "2.3", "8.1", "9.15"} <= set(result.missing)
    result = find_fps(_without(rig, names=["eyeBlink"]))
    assert result.missing["3.1"] == "no eyeBlinkLeft target to find the upper lid by" and "3.13" in result.missing
    assert "3.3" in result.fp  # the lower lid is geometry
    result = find_fps(_without(rig, names=["browDown"]))
    assert result.missing["4.3"] == "no browDownLeft target to find the brow by" and "4.5" in result.missing
    assert "4.1" in result.fp


def test_without_eyeballs_a_head_bone_or_a_tongue_part(bare):
    rig = bare[43]
    result = find_fps(_without(rig, eyes=True))
    assert result.missing["3.5"] == "no eyeball on this side (no eye mesh found)"
    assert "9.3" in result.fp and "2.2" in result.fp
    result = find_fps(_without(rig, pivot=True))
    assert result.missing["7.1"] == "no head bone to place the top of the spine by"
    result = find_fps(_without(rig, tongue=True))
    assert result.how["6.1"].startswith("what tongueOut moves")
    result = find_fps(_without(rig, tongue=True, names=["tongueOut"]))
    assert result.missing["6.1"] == "no tongue: no tongue part and no tongueOut target"


def test_a_required_fp_nobody_places_stops_the_load_naming_it(avatars, bare, monkeypatch):
    from fapstream.face import fpfind

    a = avatars[43]
    real = fpfind.find_fps
    monkeypatch.setattr(fpfind, "find_fps", lambda rig: real(_without(rig, names=["eyeBlink"])))
    with pytest.raises(BankError) as e:
        load_avatar_rig(a.path)
    msg = str(e.value)
    assert msg == (f"{a.path}: cannot place the feature point the FAPU are measured from: 3.1 (middle of the upper "
                   "inner left eyelid): no eyeBlinkLeft target to find the upper lid by; give it in an FP map YAML "
                   '(fp_map), e.g. "3.1": VERTEX')


def test_a_cube_is_nothing_face_like(tmp_path):
    cube = write_cube(tmp_path / "cube.glb")
    rig = load_avatar_rig(cube, find_fps=False)
    with pytest.raises(BankError, match=r"cube\.glb: nothing face-like to place the MPEG-4 feature points on"):
        find_fps(rig)
    with pytest.raises(BankError, match="nothing face-like"):
        load_avatar_rig(cube)


def test_an_fp_map_is_kept_and_measured_from(avatars, bare):
    rig, a = bare[54], avatars[54]
    found = find_fps(rig)
    anchored = copy.copy(rig)
    anchored.fp = {"8.3": found.fp["8.5"]}  # a (wrong) outer lip corner, given
    result = find_fps(anchored)
    assert "8.3" not in result.fp and "8.3" not in result.missing  # given: not looked for
    assert result.fp["8.7"] != found.fp["8.7"]  # halfway to the given corner, not the found one
    rig = load_avatar_rig(a.path, fp_map={"8.3": a.fp_vertex["8.3"]})
    assert rig.fp["8.3"] == a.fp_vertex["8.3"] and rig.meta["fp_from"]["8.3"] == "fp_map"
    assert find_fps(rig, skip={"9.3"}).fp.keys().isdisjoint({"9.3", "8.3"})


def test_the_depth_buffer_keeps_the_front_most_triangle():
    xy = np.array([[0, 0], [10, 0], [0, 10], [0, 0], [10, 0], [0, 10]], float)
    z = np.array([0, 0, 0, 1, 1, 1], float)
    owner, depth = zbuffer(xy, z, np.array([[0, 1, 2], [3, 4, 5]]), np.zeros(2), 1.0, (12, 12))
    assert owner[2, 2] == 1 and depth[2, 2] == 1.0  # the nearer (larger z) wins
    assert owner[11, 11] == -1 and owner[0, 9] >= 0 and owner[9, 9] == -1  # outside the triangles: none


# ----- the landmark fallback ---------------------------------------------------------------------------------


def test_facemesh_landmarks_back_projected_agree_with_the_truth(avatars, bare):
    pytest.importorskip("mediapipe")
    from fapstream.bank.fplandmarks import LANDMARK_OF_FP, landmark_fps

    rig, a = bare[21], avatars[21]
    lm = landmark_fps(rig, size=512)
    assert len(lm) >= 0.9 * len(LANDMARK_OF_FP)
    err = _errors_mm(rig, a, lm)
    assert np.median(list(err.values())) < 4.0, err


def test_without_the_track_extra_the_landmarks_are_skipped(bare, monkeypatch, caplog):
    from fapstream.bank import fplandmarks
    from fapstream.util.optional import Missing

    monkeypatch.setattr(fplandmarks, "optional", lambda *a, **k: Missing("the FaceMesh FP cross-check needs "
                                                                            "MediaPipe, which is not installed"))
    with caplog.at_level(logging.INFO, logger="fapstream.bank.fplandmarks"):
        assert fplandmarks.landmark_fps(bare[21]) == {}
    assert "FaceMesh FP cross-check skipped" in caplog.text
    result = find_fps(bare[21], landmarks=fplandmarks.landmark_fps)  # the finder runs on without them
    assert set(result.fp) == set(PLACEABLE) and "FaceMesh" not in " ".join(result.how.values())


# ----- the picture -------------------------------------------------------------------------------------------


def test_bank_preview_draws_the_fps_and_takes_an_fp_map(avatars, tmp_path, capsys):
    from PIL import Image

    from fapstream.cli import main

    a = avatars[32]
    fp_map = tmp_path / "fp.yaml"
    fp_map.write_text(f'fp:\n  "9.3": {a.fp_vertex["9.3"]}\n')
    out = tmp_path / "fps.png"
    assert main(["bank", "preview", str(a.path), "-o", str(out), "--fps", "--fp-map", str(fp_map)]) == 0
    img = np.asarray(Image.open(out).convert("RGB"))
    assert img.shape[0] > 800 and img.shape[1] >= 1440  # a frontal and a 3/4 view with a legend
    assert (np.abs(img.astype(int) - (255, 150, 40)).sum(axis=2) < 30).sum() > 50  # ARKit-motion FPs drawn
    assert (np.abs(img.astype(int) - (90, 230, 90)).sum(axis=2) < 30).sum() > 10  # the fp_map's 9.3
    assert main(["bank", "preview", "default", "-o", str(out), "--fps", "--fp-map", str(fp_map)]) == 2
    assert "--fp-map: only for an avatar file (.glb, .gltf, .vrm), got default" in capsys.readouterr().err
