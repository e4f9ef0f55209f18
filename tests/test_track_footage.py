"""``fapplay track`` on real footage: Debian's opencv-doc sample clip Megamind.avi (720x528, 270 pictures of an
animated film; .ci/run installs the package). Issue 25: at least 95 % of the pictures tracked, every picture a
frame of the stream, and the stream plays."""

from __future__ import annotations

import json
import os

import pytest
from conftest import run_fapplay  # noqa: E402

pytest.importorskip("mediapipe")
pytest.importorskip("av")
MEGAMIND = "/usr/share/doc/opencv-doc/examples/data/Megamind.avi"
pytestmark = [pytest.mark.slow,
              pytest.mark.skipif(not os.path.isfile(MEGAMIND), reason="opencv-doc's Megamind.avi is not installed")]


def test_megamind_is_tracked_and_its_stream_plays(tmp_path):
    from fapstream import read_fap

    r = run_fapplay("track", MEGAMIND, "-o", tmp_path / "m.fap", "--json-report", tmp_path / "r.json")
    assert r.code == 0, r.err
    report = json.loads((tmp_path / "r.json").read_text())
    assert report["frames"] == 270 and report["size"] == [720, 528]
    assert report["tracked_frames"] >= 0.95 * report["frames"], report["tracked_frames"]
    stream = read_fap(tmp_path / "m.fap")
    # an AVI stores no presentation times: its pictures are timed by their count, none dropped
    assert report["dropped_frames"] == 0 and [f.number for f in stream.frames] == list(range(270))
    assert abs(stream.header.fps - 23.976) < 0.01
    played = run_fapplay(tmp_path / "m.fap", "-o", tmp_path / "m.mp4", "--frames", "100:125", "--size", "320x240")
    assert played.code == 0, played.err
    assert (tmp_path / "m.mp4").stat().st_size > 1000


def test_a_photograph_is_tracked(tmp_path):
    """scikit-image's astronaut.png (a real photograph, 512x512): one picture, tracked, its FPs on the face."""
    skimage = pytest.importorskip("skimage")
    import numpy as np

    from fapstream.track.facemesh import FaceMesh
    from fapstream.track.video import open_video

    photo = os.path.join(os.path.dirname(skimage.__file__), "data", "astronaut.png")
    r = run_fapplay("track", photo, "-o", tmp_path / "a.fap", "--json-report", tmp_path / "r.json")
    assert r.code == 0, r.err
    report = json.loads((tmp_path / "r.json").read_text())
    assert (report["frames"], report["tracked_frames"]) == (1, 1)
    with open_video(photo) as source, FaceMesh() as mesh:
        (_, rgb), = list(source)
        lm = mesh(rgb)
    # the face is in the picture's upper middle (the astronaut's head), the chin below the eyes
    assert 150 < lm[:, 0].mean() < 300 and 50 < lm[:, 1].mean() < 250
    assert lm[152, 1] > lm[33, 1] and np.ptp(lm[:, 0]) > 60
