"""The legibility measures (fapstream.track.facemesh) and MediaPipe FaceMesh on the project's own renders: the
model finds every landmark on both faces, a face measured against itself reads zero, and ICT-FaceKit's FAP 2
joy and surprise move the measures scripts/legibility.py checks the right way."""

from __future__ import annotations

import sys

import numpy as np
import pytest

from fapstream.errors import MissingDependency
from fapstream.track import facemesh as fm

SIZE = "320x240"  # small renders: FaceMesh still finds the face at this size
CASES = ("neutral", "joy", "surprise")  # the frames of the stream rendered once per face


def _synthetic() -> np.ndarray:
    """(478, 2) landmarks: the outer eye corners 100 px apart, the mouth corners 60 px apart below them, every
    other point at random."""
    rng = np.random.default_rng(0)
    p = rng.uniform(100, 200, (fm.N_LANDMARKS, 2))
    p[fm.EYE_OUTER[0]], p[fm.EYE_OUTER[1]] = (100, 100), (200, 100)
    p[fm.MOUTH_CORNERS[0]], p[fm.MOUTH_CORNERS[1]] = (120, 180), (180, 180)
    return p


def test_measures_are_changes_in_inter_ocular_distances_with_up_positive():
    rest = _synthetic()
    moved = rest.copy()
    for side in fm.BROWS:
        moved[list(side), 1] -= 10  # image y down: 10 px up is 0.1 inter-ocular distances
    moved[fm.MOUTH_CORNERS[1], 0] += 20  # one corner 20 px further out
    m = fm.measures(moved, rest)
    assert m["brow_height"] == pytest.approx(0.1)
    assert m["mouth_width"] == pytest.approx(0.2)
    assert m["corner_height"] == pytest.approx(0.0) and m["lid_opening"] == pytest.approx(0.0)
    # the same faces shifted and scaled read the same
    assert fm.measures(moved * 3 + 7, rest * 3 + 7) == pytest.approx(m)


def test_measures_refuse_landmarks_of_another_shape():
    with pytest.raises(ValueError, match=r"landmarks: expected \(478, 2 or 3\)"):
        fm.measures(np.zeros((468, 3)), _synthetic())


def test_facemesh_without_mediapipe_names_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "mediapipe", None)  # import mediapipe raises ImportError
    with pytest.raises(MissingDependency, match=r"fapstream\[track\]"):
        fm.FaceMesh()


@pytest.fixture(scope="session")
def facemesh():
    """One FaceMesh for the session; skips where mediapipe is not installed."""
    pytest.importorskip("mediapipe")
    with fm.FaceMesh() as detector:
        yield detector


@pytest.fixture(scope="session")
def faces(tmp_path_factory):
    """{face: {case: (H, W, 3) RGB render}}: a neutral frame and FAP 2 joy and surprise (full intensity) on each
    face, played with fapstream.play."""
    from PIL import Image

    import fapstream
    from fapstream.mpeg4.fapfile import Expression

    folder = tmp_path_factory.mktemp("legibility")
    fap = folder / "cases.fap"
    select = {"joy": 1, "surprise": 6}
    fapstream.write_fap(fap, [fapstream.FapFrame.from_values(i, {}, expression=None if c == "neutral" else
                                                              Expression(select[c], 63))
                              for i, c in enumerate(CASES)], 25.0)
    out = {}
    for face in ("default", "ict"):
        fapstream.play(fap, folder / f"{face}_%04d.png", bank=face, size=SIZE, workers=1)
        out[face] = {c: np.asarray(Image.open(folder / f"{face}_{i:04d}.png").convert("RGB"))
                     for i, c in enumerate(CASES)}
    return out


@pytest.mark.slow
@pytest.mark.parametrize("face", ["default", "ict"])
def test_facemesh_finds_every_landmark_on_the_neutral_face(facemesh, faces, face):
    image = faces[face]["neutral"]
    lm = facemesh(image)
    assert lm is not None and lm.shape == (fm.N_LANDMARKS, 3)
    h, w = image.shape[:2]
    assert (lm[:, 0] > 0).all() and (lm[:, 0] < w).all() and (lm[:, 1] > 0).all() and (lm[:, 1] < h).all()
    # a sane face: eyes above the nose tip, above the mouth, above the chin; the face's own left on the image right
    y = lm[:, 1]
    assert y[list(fm.EYE_OUTER)].max() < y[fm.NOSE_TIP] < y[list(fm.INNER_LIPS)].min() < y[fm.CHIN]
    assert lm[fm.EYE_OUTER[0], 0] < lm[fm.EYE_OUTER[1], 0]


@pytest.mark.slow
@pytest.mark.parametrize("face", ["default", "ict"])
def test_a_face_measured_against_itself_reads_zero(facemesh, faces, face):
    first = facemesh(faces[face]["neutral"])
    again = facemesh(faces[face]["neutral"].copy())  # static mode: the same picture gives the same landmarks
    assert fm.measures(again, first) == {k: 0.0 for k in fm.MEASURES}


@pytest.mark.slow
def test_ict_joy_and_surprise_move_the_right_measures(facemesh, faces):
    ict = faces["ict"]
    neutral = facemesh(ict["neutral"])
    joy = fm.measures(facemesh(ict["joy"]), neutral)
    surprise = fm.measures(facemesh(ict["surprise"]), neutral)
    assert joy["corner_height"] > 0.03 and joy["mouth_width"] > 0.05, joy
    assert surprise["brow_height"] > 0.03 and surprise["mouth_opening"] > 0.1, surprise
    assert surprise["brow_height"] > joy["brow_height"] + 0.03 and joy["mouth_width"] > surprise["mouth_width"]
