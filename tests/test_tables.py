"""The MPEG-4 tables: FAPs, FDP points and FAPU."""

import csv

import numpy as np
import pytest

from fapstream.errors import BankError
from fapstream.mpeg4 import FAPS, FEATURE_POINTS, Fapu, fap, fapu_from_points, feature_point
from fapstream.mpeg4.faps import LINEAR, ROTATION
from fapstream.mpeg4.fdp import SURFACE_FPS, mirror

WORD_TO_VECTOR = {"left": (1, 0, 0), "right": (-1, 0, 0), "up": (0, 1, 0), "down": (0, -1, 0), "forward": (0, 0, 1)}


def test_fap_table_shape():
    assert [f.number for f in FAPS] == list(range(1, 69))
    assert len({f.name for f in FAPS}) == 68
    for f in FAPS:
        if f.direction is not None:
            assert np.isclose(np.linalg.norm(f.direction), 1.0)
            assert tuple(f.direction) == WORD_TO_VECTOR[f.motion]
        if f.kind == ROTATION:
            assert f.axis is not None
            assert f.unit == "AU"
        if f.kind == LINEAR:
            assert f.fp
            assert f.direction is not None


def test_lookup_by_name_and_alias():
    assert fap("open_jaw").number == 3
    assert fap("Open_jaw").number == 3
    assert fap("thrust_r_eyebal").number == 28
    assert fap(49).name == "head_yaw"
    with pytest.raises(KeyError):
        fap(69)
    with pytest.raises(KeyError):
        fap("no_such_fap")


def test_fap_table_matches_reference_csv(shared_dir):
    path = shared_dir / "mpeg4" / "faps.csv"
    if not path.is_file():
        pytest.skip("faps.csv absent")
    rows = list(csv.DictReader(open(path, encoding="utf-8")))
    assert len(rows) == 68
    for row in rows:
        f = fap(int(row["num"]))
        assert f.name == row["name"]
        assert (f.unit or "na") == row["unit"]
        if row["uni_bi"] != "na":
            assert f.bidirectional == (row["uni_bi"] == "B"), f.name
        assert f.group == int(row["group"])
        assert "+".join(f.fps) == ("" if row["fdp"] == "na" else row["fdp"])
        assert f.quant == int(row["quant"])
        if row["pos_motion"] in WORD_TO_VECTOR:
            assert f.direction == WORD_TO_VECTOR[row["pos_motion"]], f.name


def test_rotation_axes_give_the_table_motion():
    """Rotating the forward (gaze/nose) or up vector about the axis moves it along the positive direction."""
    def rot(axis, angle):
        axis = np.asarray(axis, float)
        K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
        return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K

    for f in FAPS:
        if f.kind != ROTATION:
            continue
        probe = np.array([0, 1.0, 0]) if f.name == "head_roll" else np.array([0, 0, 1.0])
        moved = rot(f.axis, 0.1) @ probe - probe
        assert np.dot(moved, f.direction) > 0.09, f.name


def test_fdp_points():
    assert len(FEATURE_POINTS) == 84
    sizes = {}
    for p in FEATURE_POINTS:
        sizes[p.group] = sizes.get(p.group, 0) + 1
    assert sizes == {2: 14, 3: 14, 4: 6, 5: 4, 6: 4, 7: 1, 8: 10, 9: 15, 10: 10, 11: 6}
    assert feature_point("9.3").description == "tip of the nose"
    assert feature_point("2.6").side == "L"
    assert feature_point("2.7").side == "R"
    assert mirror("3.7") == "3.12"
    assert mirror("2.6") == "2.7"
    assert mirror("9.3") == "9.3"
    assert "9.8" not in SURFACE_FPS
    assert "2.1" in SURFACE_FPS
    with pytest.raises(KeyError, match="as text"):
        feature_point(2.1)


def test_fdp_matches_reference_csv(shared_dir):
    path = shared_dir / "mpeg4" / "fdp_points.csv"
    if not path.is_file():
        pytest.skip("fdp_points.csv absent")
    ids = [r["fdp"] for r in csv.DictReader(open(path, encoding="utf-8"))]
    assert ids == [p.id for p in FEATURE_POINTS]
    # each FAP's feature point exists
    for f in FAPS:
        for p in f.fps:
            feature_point(p)


def _face_points():
    return {
        "3.5": [3.2, 0.0, 1.0], "3.6": [-3.0, 0.0, 1.0],
        "3.1": [3.2, 0.55, 1.1], "3.3": [3.2, -0.55, 1.1],
        "3.2": [-3.0, 0.5, 1.1], "3.4": [-3.0, -0.5, 1.1],
        "9.15": [0.0, -3.5, 2.0], "2.2": [0.0, -5.5, 1.8], "8.3": [2.5, -5.8, 1.2], "8.4": [-2.4, -5.8, 1.2],
    }


def test_fapu_from_known_points():
    f = fapu_from_points({k: np.array(v) for k, v in _face_points().items()})
    assert f.ES0 == pytest.approx(6.2)
    assert f.IRISD0 == pytest.approx((1.1 + 1.0) / 2)
    assert f.ENS0 == pytest.approx(3.5)
    assert f.MNS0 == pytest.approx(2.0)
    assert f.MW0 == pytest.approx(4.9)
    assert f.unit("MW") == pytest.approx(4.9 / 1024)
    assert f.unit("AU") == 1e-5
    assert Fapu.from_dict(f.as_dict()) == f


def test_fapu_errors_name_the_problem():
    pts = _face_points()
    del pts["9.15"]
    with pytest.raises(BankError, match="9.15"):
        fapu_from_points(pts)
    pts = _face_points()
    pts["8.3"], pts["8.4"] = pts["8.4"], pts["8.3"]  # sides swapped
    with pytest.raises(BankError, match="MW0"):
        fapu_from_points(pts)
