"""ARKit-52: the name table (every spelling, ICT's split shapes both ways), Live Link Face CSV and named weights in
CSV and JSON (the real take in ../shared/capture, round trips, every bad input), and writes that leave nothing on
failure. Tests of the real take skip where ../shared/capture is absent."""

import json
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from fapstream.arkit import (
    ANGLES,
    ARKIT_NAMES,
    LIVELINK_HEADER,
    Capture,
    canonical,
    capture_rate,
    format_timecode,
    ict_names,
    is_skipped,
    livelink_name,
    parse_timecode,
    read_capture,
    resolve,
    to_canonical,
    to_ict,
    write_livelink_csv,
    write_weights_json,
)
from fapstream.arkit import capture as capture_module
from fapstream.errors import CaptureError, FapstreamError

# ICT-FaceKit's expression files (expressions_obj.tar.xz), without .obj: 53 ARKit shapes and sides (every ARKit
# shape but tongueOut), and 4 others
ICT = ("browDown_L browDown_R browInnerUp_L browInnerUp_R browOuterUp_L browOuterUp_R cheekPuff_L cheekPuff_R "
       "cheekSquint_L cheekSquint_R eyeBlink_L eyeBlink_R eyeLookDown_L eyeLookDown_R eyeLookIn_L eyeLookIn_R "
       "eyeLookOut_L eyeLookOut_R eyeLookUp_L eyeLookUp_R eyeSquint_L eyeSquint_R eyeWide_L eyeWide_R jawForward "
       "jawLeft jawOpen jawRight mouthClose mouthDimple_L mouthDimple_R mouthFrown_L mouthFrown_R mouthFunnel "
       "mouthLeft mouthLowerDown_L mouthLowerDown_R mouthPress_L mouthPress_R mouthPucker mouthRight mouthRollLower "
       "mouthRollUpper mouthShrugLower mouthShrugUpper mouthSmile_L mouthSmile_R mouthStretch_L mouthStretch_R "
       "mouthUpperUp_L mouthUpperUp_R noseSneer_L noseSneer_R").split()
ICT_OTHERS = ("PupilDilate_L", "PupilDilate_R", "cheekRaiser_L", "cheekRaiser_R")


@pytest.fixture(scope="module")
def real(take):
    return read_capture(take)


# -- the name table -------------------------------------------------------------------------------------------


def test_52_unique_names_in_live_link_order_not_alphabetical():
    assert len(ARKIT_NAMES) == len(set(ARKIT_NAMES)) == 52
    assert list(ARKIT_NAMES) != sorted(ARKIT_NAMES)
    assert ARKIT_NAMES[:2] == ("eyeBlinkLeft", "eyeLookDownLeft") and ARKIT_NAMES[-1] == "tongueOut"
    assert all(n[0].islower() for n in ARKIT_NAMES)
    assert LIVELINK_HEADER[:3] == ("Timecode", "BlendShapeCount", "EyeBlinkLeft")
    assert LIVELINK_HEADER[-9:] == ANGLES == ("HeadYaw", "HeadPitch", "HeadRoll", "LeftEyeYaw", "LeftEyePitch",
                                              "LeftEyeRoll", "RightEyeYaw", "RightEyePitch", "RightEyeRoll")


def test_the_names_are_the_real_takes_header(take):
    header = take.read_text(encoding="utf-8").split("\n", 1)[0].split(",")
    assert tuple(header) == LIVELINK_HEADER
    assert [livelink_name(n) for n in ARKIT_NAMES] == header[2:54]
    assert [canonical(h) for h in header[2:54]] == list(ARKIT_NAMES)


def test_every_spelling_names_its_canonical_shape():
    for name in ARKIT_NAMES:
        assert canonical(name) == name  # Apple's, MediaPipe's
        assert canonical(livelink_name(name)) == name  # Live Link's, VRM's capitalised clips
        assert canonical(name.upper()) == canonical(name.lower()) == name  # any case
    ict = {n: canonical(n) for n in ICT}
    assert ict["eyeBlink_L"] == "eyeBlinkLeft" and ict["mouthSmile_R"] == "mouthSmileRight"
    assert ict["jawLeft"] == "jawLeft" and ict["mouthRight"] == "mouthRight"
    assert ict["browInnerUp_L"] == ict["browInnerUp_R"] == "browInnerUp"
    assert ict["cheekPuff_R"] == "cheekPuff"
    assert set(ict.values()) == set(ARKIT_NAMES) - {"tongueOut"}  # ICT has no tongue shape
    assert canonical("EyeBlink_l") == "eyeBlinkLeft"
    for other in (*ICT_OTHERS, "_neutral", "blink", "eyeBlink", "jaw_L", "", None, 3):
        assert canonical(other) is None, other
    assert is_skipped("_neutral") and not is_skipped("foo") and not is_skipped("jawOpen")


def test_ict_spelling_keeps_directions_and_splits_two_shapes():
    assert ict_names("eyeBlinkLeft") == ("eyeBlink_L",)
    assert ict_names("noseSneerRight") == ("noseSneer_R",)
    assert ict_names("jawLeft") == ("jawLeft",) and ict_names("mouthRight") == ("mouthRight",)
    assert ict_names("browInnerUp") == ("browInnerUp_L", "browInnerUp_R")
    assert ict_names("cheekPuff") == ("cheekPuff_L", "cheekPuff_R")
    assert sorted(n for name in ARKIT_NAMES for n in ict_names(name)) == sorted([*ICT, "tongueOut"])


def test_split_shapes_read_as_the_mean_and_write_as_both_sides():
    weights, unknown = to_canonical({"browInnerUp_L": 0.2, "browInnerUp_R": 0.6, "cheekPuff_L": 0.5,
                                     "eyeBlink_L": 0.3, "PupilDilate_L": 1.0, "_neutral": 0.9})
    assert weights == pytest.approx({"browInnerUp": 0.4, "cheekPuff": 0.5, "eyeBlinkLeft": 0.3})
    assert unknown == ("PupilDilate_L",)  # _neutral is skipped quietly
    out = to_ict({"browInnerUp": 0.4, "eyeBlinkLeft": 0.3, "jawLeft": 0.1})
    assert out == {"browInnerUp_L": 0.4, "browInnerUp_R": 0.4, "eyeBlink_L": 0.3, "jawLeft": 0.1}
    rng = np.random.default_rng(0)
    full = dict(zip(ARKIT_NAMES, rng.random(52).tolist(), strict=True))
    assert to_canonical(to_ict(full))[0] == pytest.approx(full)
    with pytest.raises(ValueError, match="no canonical"):
        to_ict({"eyeBlink_L": 0.3})


@pytest.mark.parametrize("names, both", [
    (["eyeBlinkLeft", "EyeBlinkLeft"], "'eyeBlinkLeft' and 'EyeBlinkLeft'"),
    (["browInnerUp", "browInnerUp_R"], "'browInnerUp' and 'browInnerUp_R'"),
    (["browInnerUp_L", "browInnerUp_R", "BROWINNERUP_L"], "'browInnerUp_L' and 'BROWINNERUP_L'"),
    (["eyeBlink_L", "eyeBlinkLeft"], "'eyeBlink_L' and 'eyeBlinkLeft'"),
])
def test_two_names_of_one_shape_are_refused(names, both):
    with pytest.raises(ValueError, match=f"{both} both name"):
        resolve(names)


def test_resolve_says_what_is_missing_and_unknown():
    cols = resolve(["jawOpen", "foo", "_neutral", "cheekPuff_R"])
    assert cols.sources[ARKIT_NAMES.index("jawOpen")] == (0,)
    assert cols.sources[ARKIT_NAMES.index("cheekPuff")] == (3,)
    assert cols.unknown == ("foo",)
    assert len(cols.missing) == 50 and "jawOpen" not in cols.missing


# -- timecodes --------------------------------------------------------------------------------------------------


def test_timecodes_count_60ths_and_thousandths_of_one():
    assert parse_timecode("00:00:01:30.500") == pytest.approx(1 + 30.5 / 60)
    assert parse_timecode("13:13:04:33.651") - parse_timecode("13:13:04:31.652") == pytest.approx(1.999 / 60)
    for bad in ("00:00:00:60.000", "24:00:00:00.000", "00:60:00:00.000", "00:00:00:00", "0:00:00:00.000",
                "00:00:00:00.0000", " 00:00:00:00.000"):
        assert parse_timecode(bad) is None, bad
    assert format_timecode(0) == "00:00:00:00.000"
    assert format_timecode(1 / 30) == "00:00:00:02.000"
    assert format_timecode(1 / 24) == "00:00:00:02.500"
    assert format_timecode(3724 - 0.0004 / 60) == "01:02:04:00.000"  # 59.9996 frames: rounds up to a second
    assert format_timecode(86400 + 1) == "00:00:01:00.000"


def test_rates_ignore_dropped_frames_and_snap_to_nominal():
    t = np.arange(100) / 30.0
    assert capture_rate(np.delete(t, [10, 50])) == 30.0
    assert capture_rate(np.arange(100) / 24.0) == 24.0
    assert capture_rate(np.arange(100) / 29.97) == 29.97
    assert capture_rate(np.arange(100) / 27.0) == pytest.approx(27.0)  # no nominal rate near: kept
    assert capture_rate(np.array([0.0])) is None


# -- the real take ------------------------------------------------------------------------------------------------


def test_the_real_take(real, take):
    assert real.frames == 4030
    assert real.fps == 30.0
    assert real.weights.shape == (4030, 52) and real.weights.dtype == np.float32
    assert real.times[0] == 0 and real.times[1] == pytest.approx(1.999 / 60)
    assert real.times[-1] == pytest.approx(parse_timecode("13:15:18:54.561") - parse_timecode("13:13:04:31.652"))
    steps = np.round(np.diff(real.times) * 60)
    assert np.count_nonzero(steps == 4) == 3  # three dropped frames
    assert real.timecodes[0] == "13:13:04:31.652" and len(real.timecodes) == 4030
    assert real.weights.min() >= 0 and real.weights.max() == 1.0  # 1.0033 in the file, clipped
    assert np.all(real.head == 0) and np.abs(real.eyes).max() > 0.3  # this take's head columns are zero
    assert real.eyes.shape == (4030, 2, 3) and real.warnings == ()
    assert real.source == str(take)
    assert not real.weights.flags.writeable


def test_the_real_take_round_trips_through_live_link_csv(real, take, tmp_path):
    out = tmp_path / "back.csv"
    write_livelink_csv(out, real)
    old, new = take.read_text(encoding="utf-8").splitlines(), out.read_text(encoding="utf-8").splitlines()
    assert new[0] == old[0] and len(new) == len(old) == 4031
    # every row is written as the phone wrote it, but for the weights clipped to 1
    differ = [i for i, (a, b) in enumerate(zip(old, new, strict=True)) if a != b]
    clipped = [i + 1 for i in range(4030) if any(float(v) > 1 for v in old[i + 1].split(",")[2:54])]
    assert differ == clipped and 0 < len(clipped) < 40
    back = read_capture(out)
    assert back.frames == 4030 and back.fps == real.fps and back.timecodes == real.timecodes
    np.testing.assert_allclose(back.weights, real.weights, rtol=0, atol=1e-9)
    np.testing.assert_allclose(back.eyes, real.eyes, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(back.times, real.times)


def test_the_real_take_round_trips_through_json(real, tmp_path):
    out = tmp_path / "back.json"
    write_weights_json(out, real)
    data = json.loads(out.read_text(encoding="utf-8"))
    assert data["fps"] == 30.0 and data["names"] == list(ARKIT_NAMES) and len(data["frames"]) == 4030
    assert set(data["frames"][0]) == {"time", "weights", "head", "eyes", "timecode"}
    back = read_capture(out)
    assert back.frames == 4030 and back.fps == 30.0 and back.timecodes == real.timecodes and back.warnings == ()
    np.testing.assert_allclose(back.weights, real.weights, rtol=0, atol=1e-9)
    np.testing.assert_allclose(back.eyes, real.eyes, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(back.times, real.times)
    write_livelink_csv(tmp_path / "again.csv", back)  # the timecodes came along: the same CSV
    write_livelink_csv(tmp_path / "first.csv", real)
    assert (tmp_path / "again.csv").read_bytes() == (tmp_path / "first.csv").read_bytes()


# -- synthetic captures ------------------------------------------------------------------------------------------


def _capture(n=5, fps=30.0, seed=0, **kw):
    rng = np.random.default_rng(seed)
    return Capture(weights=rng.random((n, 52)), times=np.arange(n) / fps, fps=fps, **kw)


def test_a_capture_without_timecodes_is_written_from_zero_on_the_60_fps_base(tmp_path):
    cap = _capture(n=7, fps=24.0)
    write_livelink_csv(tmp_path / "a.csv", cap)
    lines = (tmp_path / "a.csv").read_text(encoding="utf-8").splitlines()
    assert [ln.split(",")[0] for ln in lines[1:4]] == ["00:00:00:00.000", "00:00:00:02.500", "00:00:00:05.000"]
    assert lines[1].split(",")[1] == "61" and len(lines[1].split(",")) == 63
    assert lines[1].split(",")[2] == f"{cap.weights[0, 0]:.10f}"
    assert lines[1].split(",")[-1] == "0.0000000000"  # no angles: 0
    back = read_capture(tmp_path / "a.csv")
    assert back.fps == 24.0
    np.testing.assert_allclose(back.times, cap.times, atol=1e-9)
    np.testing.assert_allclose(back.weights, cap.weights, atol=1e-9)
    assert np.all(back.head == 0)


def test_head_and_eyes_are_written_in_live_link_columns(tmp_path):
    n = 4
    head = np.tile([0.1, -0.2, 0.3], (n, 1))
    eyes = np.tile([[0.01, 0.02, 0.03], [-0.01, -0.02, -0.03]], (n, 1, 1))
    cap = _capture(n=n, head=head, eyes=eyes)
    write_livelink_csv(tmp_path / "a.csv", cap)
    row = (tmp_path / "a.csv").read_text(encoding="utf-8").splitlines()[1].split(",")
    assert row[54:] == [f"{v:.10f}" for v in (0.1, -0.2, 0.3, 0.01, 0.02, 0.03, -0.01, -0.02, -0.03)]
    write_weights_json(tmp_path / "a.json", cap)
    back = read_capture(tmp_path / "a.json")
    np.testing.assert_allclose(back.head, head)
    np.testing.assert_allclose(back.eyes, eyes)
    assert back.timecodes is None


def test_a_csv_of_named_weights_in_any_spelling(tmp_path):
    path = tmp_path / "ict.csv"
    path.write_text("time,eyeBlink_L,EyeBlinkRight,browInnerUp_L,browInnerUp_R,_neutral,label,headyaw\n"
                    "0.0,0.1,0.2,0.3,0.5,0.9,a,0.1\n"
                    "0.04,1.02,0.2,0.3,0.7,0.9,b,0.2\n", encoding="utf-8")
    cap = read_capture(path)
    col = {n: cap.weights[:, i] for i, n in enumerate(ARKIT_NAMES)}
    np.testing.assert_allclose(col["eyeBlinkLeft"], [0.1, 1.0])  # 1.02 clipped
    np.testing.assert_allclose(col["eyeBlinkRight"], [0.2, 0.2])
    np.testing.assert_allclose(col["browInnerUp"], [0.4, 0.5])  # the mean of the sides
    np.testing.assert_allclose(cap.times, [0, 0.04])
    assert cap.fps == 25.0  # from the time column
    np.testing.assert_allclose(cap.head[:, 0], [0.1, 0.2])
    assert cap.eyes is None
    unknown, missing = cap.warnings
    assert unknown == f"{path}: columns that are no ARKit shape, skipped: label"  # _neutral quietly
    assert missing.startswith(f"{path}: ARKit shapes the file does not give, set to 0: eyeLookDownLeft,")
    assert "mouthSmileLeft" in missing and "HeadPitch" in missing and "eyeBlinkLeft" not in missing
    assert read_capture(path, fps=50).fps == 50.0


def test_a_csv_with_a_frame_column_or_none_takes_its_rate_from_the_argument(tmp_path):
    (tmp_path / "f.csv").write_text("frame,jawOpen\n10,0.5\n12,0.25\n", encoding="utf-8")
    cap = read_capture(tmp_path / "f.csv", fps=25)
    np.testing.assert_allclose(cap.times, [0, 0.08])
    (tmp_path / "n.csv").write_text("jawOpen\n0.5\n0.25\n0.0\n", encoding="utf-8")
    cap = read_capture(tmp_path / "n.csv")
    assert cap.fps == 60.0
    np.testing.assert_allclose(cap.times, [0, 1 / 60, 2 / 60])


def _mediapipe_frame(rng):
    names = ["_neutral", *sorted(ARKIT_NAMES)]  # MediaPipe lists them alphabetically, after _neutral
    return [{"index": i, "score": float(rng.random()), "categoryName": n, "displayName": ""}
            for i, n in enumerate(names)]


def test_mediapipe_json_round_trips(tmp_path):
    rng = np.random.default_rng(1)
    frames = [_mediapipe_frame(rng) for _ in range(6)]
    (tmp_path / "mp.json").write_text(json.dumps(frames), encoding="utf-8")
    cap = read_capture(tmp_path / "mp.json", fps=30)
    assert cap.frames == 6 and cap.fps == 30.0 and cap.warnings == ()
    for f, frame in enumerate(frames):
        for cat in frame[1:]:
            assert cap.weights[f, ARKIT_NAMES.index(cat["categoryName"])] == pytest.approx(cat["score"], abs=1e-7)
    # the Tasks result's own nesting reads the same
    nested = [{"faceBlendshapes": [{"categories": frame, "headIndex": -1}]} for frame in frames]
    (tmp_path / "tasks.json").write_text(json.dumps(nested), encoding="utf-8")
    np.testing.assert_array_equal(read_capture(tmp_path / "tasks.json", fps=30).weights, cap.weights)
    write_weights_json(tmp_path / "back.json", cap)
    back = read_capture(tmp_path / "back.json")
    assert back.fps == 30.0 and back.frames == 6
    np.testing.assert_allclose(back.weights, cap.weights, atol=1e-9)
    np.testing.assert_allclose(back.times, cap.times, atol=0)


def test_json_of_named_weights(tmp_path):
    (tmp_path / "w.json").write_text(json.dumps({"fps": 25, "frames": [{"jawOpen": 0.5, "eyeBlink_L": 0.2},
                                                                       {"JawOpen": 0.25, "foo": 3}]}),
                                     encoding="utf-8")
    cap = read_capture(tmp_path / "w.json", fps=60)  # the file's own rate wins
    assert cap.fps == 25.0
    np.testing.assert_allclose(cap.times, [0, 0.04])
    np.testing.assert_allclose(cap.weights[:, ARKIT_NAMES.index("jawOpen")], [0.5, 0.25])
    np.testing.assert_allclose(cap.weights[:, 0], [0.2, 0.0])  # a frame may leave a name out
    assert cap.warnings[0] == f"{tmp_path / 'w.json'}: names that are no ARKit shape, skipped: foo"
    assert "eyeBlinkLeft" not in cap.warnings[1] and "eyeBlinkRight" in cap.warnings[1]


# -- bad input -----------------------------------------------------------------------------------------------


def _live_link(rows=3, seed=0):
    """A small Live Link file's lines: the header and rows at 30 fps."""
    rng = np.random.default_rng(seed)
    lines = [",".join(LIVELINK_HEADER)]
    for i in range(rows):
        values = list(rng.random(52)) + [0.0] * 9
        lines.append(f"{format_timecode(3600 + i / 30)},61," + ",".join(f"{v:.10f}" for v in values))
    return lines


def _cell(lines, line, column, value):
    """The lines with one cell (1-based line and column) replaced."""
    cells = lines[line - 1].split(",")
    cells[column - 1] = value
    return [*lines[: line - 1], ",".join(cells), *lines[line:]]


GOOD = _live_link()
BAD_LIVE_LINK = {
    "empty": ([], ":1: expected a header line", "empty file"),
    "header only": (GOOD[:1], ":2: expected at least one frame", "no rows"),
    "missing column": ([GOOD[0].rsplit(",", 1)[0], *GOOD[1:]], ":1: column 63: expected Live Link's 63 columns",
                       "without 'RightEyeRoll'"),
    "extra column": ([GOOD[0] + ",Smile", *GOOD[1:]], ":1: column 64: expected Live Link's 63 columns",
                     "extra column 'Smile'"),
    "unknown column": (_cell(GOOD, 1, 20, "JawOpened"), ":1: column 20: expected Live Link's column 'JawOpen'",
                       "found 'JawOpened'"),
    "lower-case name": (_cell(GOOD, 1, 3, "eyeBlinkLeft"), ":1: column 3: expected Live Link's column "
                        "'EyeBlinkLeft'", "found 'eyeBlinkLeft'"),
    "blend shape count": (_cell(GOOD, 3, 2, "52"), ":3: column 2 (BlendShapeCount): expected BlendShapeCount 61",
                          "found '52'"),
    "too many fields": ([*GOOD[:2], GOOD[2] + ",0.5", GOOD[3]], ":3: expected 63 fields", "found 64 fields"),
    "too few fields": ([*GOOD[:3], GOOD[3].rsplit(",", 1)[0]], ":4: expected 63 fields", "found 62 fields"),
    "nan": (_cell(GOOD, 2, 5, "nan"), ":2: column 5 (EyeLookInLeft): expected a finite number", "found 'nan'"),
    "inf": (_cell(GOOD, 4, 54, "-inf"), ":4: column 54 (TongueOut): expected a finite number", "found '-inf'"),
    "text": (_cell(GOOD, 3, 10, "0;5"), ":3: column 10 (EyeBlinkRight): expected a finite "
             "number", "found '0;5'"),
    "far above 1": (_cell(GOOD, 2, 20, "1.2"), ":2: column 20 (JawOpen): expected a weight within [0, 1] (up to "
                    "0.05 beyond it is clipped)", "found 1.2"),
    "far below 0": (_cell(GOOD, 2, 3, "-0.06"), ":2: column 3 (EyeBlinkLeft): expected a weight", "found -0.06"),
    "angle": (_cell(GOOD, 3, 55, "6.5"), ":3: column 55 (HeadYaw): expected an angle in radians within [-pi, pi]",
              "found 6.5"),
    "bad timecode": (_cell(GOOD, 3, 1, "01:00:00:60.000"), ":3: column 1 (Timecode): expected a timecode "
                     "HH:MM:SS:FF.mmm (FF 00-59 on a 60 fps base", "found '01:00:00:60.000'"),
    "timecode without fraction": (_cell(GOOD, 2, 1, "01:00:00:00"), ":2: column 1 (Timecode): expected a "
                                  "timecode", "found '01:00:00:00'"),
    "backwards": ([GOOD[0], GOOD[1], GOOD[3], GOOD[2]], ":4: column 1 (Timecode): expected a timecode after the "
                  "previous row's 01:00:00:04.000", "found '01:00:00:02.000'"),
    "repeated": ([GOOD[0], GOOD[1], GOOD[1]], ":3: column 1 (Timecode): expected a timecode after the previous "
                 "row's 01:00:00:00.000", "found '01:00:00:00.000'"),
}


@pytest.mark.parametrize("lines, where, found", BAD_LIVE_LINK.values(), ids=BAD_LIVE_LINK.keys())
def test_bad_live_link_files_fail_at_their_line_and_column(tmp_path, lines, where, found):
    path = tmp_path / "take.csv"
    path.write_text("".join(ln + "\n" for ln in lines), encoding="utf-8")
    with pytest.raises(CaptureError) as e:
        read_capture(path)
    msg = str(e.value)
    assert msg.startswith(f"{path}{where}") and found in msg and "\n" not in msg, msg
    assert isinstance(e.value, FapstreamError) and isinstance(e.value, ValueError)


def test_live_link_weights_a_little_outside_are_clipped_and_a_midnight_passes(tmp_path):
    lines = _cell(_cell(GOOD, 2, 3, "1.04"), 3, 4, "-0.04")
    lines = _cell(_cell(lines, 2, 1, "23:59:59:58.000"), 3, 1, "00:00:00:00.000")
    lines = _cell(lines, 4, 1, "00:00:00:02.000")
    (tmp_path / "a.csv").write_text("\n".join(lines) + "\n", encoding="utf-8")
    cap = read_capture(tmp_path / "a.csv")
    assert cap.weights[0, 0] == 1.0 and cap.weights[1, 1] == 0.0
    np.testing.assert_allclose(cap.times, [0, 2 / 60, 4 / 60])


def test_hostile_bytes_fail_at_their_line(tmp_path):
    path = tmp_path / "take.csv"
    path.write_bytes(("\n".join(GOOD[:2]) + "\n").encode() + b"0" * 70000 + b"\n")
    with pytest.raises(CaptureError, match=rf"^{path}:3: expected lines of at most 65536 bytes"):
        read_capture(path)
    path.write_bytes(GOOD[0].encode() + b"\n" + GOOD[1].encode()[:40] + b"\xff" + GOOD[1].encode()[40:] + b"\n")
    with pytest.raises(CaptureError, match=rf"^{path}:2: expected UTF-8 text, found byte 0xff at column 41$"):
        read_capture(path)
    with pytest.raises(CaptureError, match=rf"^{tmp_path}: expected a readable capture file, .*Is a directory"):
        read_capture(tmp_path)
    with pytest.raises(CaptureError, match="fps: expected a rate"):
        read_capture(path, fps=0)


def test_frames_beyond_the_limit_fail_at_their_line(tmp_path, monkeypatch):
    monkeypatch.setattr(capture_module, "MAX_FRAMES", 2)
    (tmp_path / "a.csv").write_text("\n".join(GOOD) + "\n", encoding="utf-8")
    with pytest.raises(CaptureError, match=r"a\.csv:4: expected a capture of at most 2 frames"):
        read_capture(tmp_path / "a.csv")
    (tmp_path / "a.json").write_text(json.dumps([{"jawOpen": 0}] * 3), encoding="utf-8")
    with pytest.raises(CaptureError, match=r"a\.json: frames: expected at most 2"):
        read_capture(tmp_path / "a.json")
    monkeypatch.setattr(capture_module, "MAX_JSON_BYTES", 20)
    with pytest.raises(CaptureError, match=r"a\.json:1: expected a JSON capture of at most 0 MiB"):
        read_capture(tmp_path / "a.json")


BAD_NAMED_CSV = {
    "two spellings": ("eyeBlinkLeft,EyeBlinkLeft\n0,0\n", ":1: expected each ARKit shape named once",
                      "'eyeBlinkLeft' and 'EyeBlinkLeft' both name eyeBlinkLeft"),
    "side and whole": ("browInnerUp_L,browInnerUp\n0,0\n", ":1: expected each ARKit shape named once",
                       "'browInnerUp_L' and 'browInnerUp' both name browInnerUp"),
    "time twice": ("time,jawOpen,Time\n0,0,0\n", ":1: column 3 (Time): expected each column once", "'Time'"),
    "time and frame": ("time,frame,jawOpen\n0,0,0\n", ":1: expected one of them", "both"),
    "time backwards": ("time,jawOpen\n0.1,0\n0.05,0\n", ":3: column 1 (time): expected a value above the previous",
                       "found 0.05"),
    "nan": ("jawOpen,mouthClose\n0,0\n0,NaN\n", ":3: column 2 (mouthClose): expected a finite number",
            "found 'NaN'"),
    "far": ("jawOpen\n2\n", ":2: column 1 (jawOpen): expected a weight within [0, 1]", "found 2"),
    "fields": ("jawOpen,mouthClose\n0,0,0\n", ":2: expected 2 fields", "found 3"),
    "empty cell": ("jawOpen,mouthClose\n0,\n", ":2: column 2 (mouthClose): expected a finite number", "found ''"),
    "header only": ("jawOpen,mouthClose\n", ":2: expected at least one frame", "no rows"),
    "empty": ("\n\n", ":1: expected a header line", "empty file"),
}


@pytest.mark.parametrize("text, where, found", BAD_NAMED_CSV.values(), ids=BAD_NAMED_CSV.keys())
def test_bad_named_csv_fails_at_its_line(tmp_path, text, where, found):
    path = tmp_path / "w.csv"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(CaptureError) as e:
        read_capture(path)
    msg = str(e.value)
    assert msg.startswith(f"{path}{where}") and found in msg and "\n" not in msg, msg


BAD_JSON = {
    "syntax": ('[{"jawOpen": 0.1},\n {"jawOpen": 0.1,}]', ":2: expected JSON", "at column 18"),
    "nan": ('[{"jawOpen": 0.1},\n {"jawOpen": NaN}]', ": frames[1].jawOpen: expected a finite number", "nan"),
    "far": ('{"frames": [{"time": 0, "weights": {"jawOpen": 1.5}}]}',
            ": frames[0].weights.jawOpen: expected a weight within [0, 1]", "1.5"),
    "text weight": ('[{"jawOpen": "0.5"}]', ": frames[0].jawOpen: expected a finite number", "'0.5'"),
    "category": ('[[{"categoryName": "jawOpen"}]]', ": frames[0][0]: expected a category",
                 "{'categoryName': 'jawOpen'}"),
    "two spellings": ('[{"jawOpen": 0, "JawOpen": 0}]', ": frames[0]: expected each ARKit shape named once",
                      "'jawOpen' and 'JawOpen'"),
    "no frames": ('{"fps": 30, "frames": []}', ": frames: expected a list of at least one frame", "[]"),
    "bad fps": ('{"fps": 0, "frames": [{"jawOpen": 0}]}', ": fps: expected frames per second", "found 0"),
    "frame": ('[3]', ": frames[0]: expected a frame", "found 3"),
    "time backwards": ('[{"time": 0.5, "jawOpen": 0}, {"time": 0.25, "jawOpen": 0}]',
                       ": frames[1].time: expected a time after the previous frame's", "0.25"),
    "time in some": ('[{"time": 0, "jawOpen": 0}, {"jawOpen": 0}]',
                     ": frames[1]: expected a 'time' in every frame or in none", "no 'time'"),
    "head": ('{"frames": [{"time": 0, "weights": {}, "head": [0, 0]}]}', ": frames[0].head: expected 3 angles",
             "[0, 0]"),
    "timecode": ('[{"timecode": "1:00", "jawOpen": 0}]', ": frames[0].timecode: expected a timecode", "'1:00'"),
    "timecodes backwards": ('[{"timecode": "00:00:01:00.000"}, {"timecode": "00:00:00:58.000"}]',
                            ": frames[1].timecode: expected a timecode after the previous row's", "00:00:00:58.000"),
    "deep": ("[" * 100000 + "]" * 100000, ": expected JSON of a few levels", "nesting"),
}


@pytest.mark.parametrize("text, where, found", BAD_JSON.values(), ids=BAD_JSON.keys())
def test_bad_json_fails_naming_its_line_or_field(tmp_path, text, where, found):
    path = tmp_path / "w.json"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(CaptureError) as e:
        read_capture(path)
    msg = str(e.value)
    assert msg.startswith(f"{path}{where}") and found in msg and "\n" not in msg, msg


# -- captures made in code, and writes that fail -----------------------------------------------------------------


@pytest.mark.parametrize("change, message", [
    ({"weights": np.zeros((5, 51))}, "weights: expected an array of shape (F, 52), F = 5 frames, found shape (5, 51)"),
    ({"weights": np.full((5, 52), 1.5)}, "weights: expected weights in [0, 1]"),
    ({"times": [0, 1, 1, 2, 3]}, "times: expected seconds from 0, increasing"),
    ({"times": [1, 2, 3, 4, 5]}, "times: expected seconds from 0"),
    ({"fps": 0}, "fps: expected frames per second within 0.001..1000"),
    ({"head": np.zeros((5, 2))}, "head: expected an array of shape (F, 3)"),
    ({"eyes": np.full((5, 2, 3), np.nan)}, "eyes: expected finite numbers"),
    ({"timecodes": ("00:00:00:00.000",)}, "timecodes: expected 5 timecodes"),
])
def test_a_capture_checks_its_fields(change, message):
    fields = {"weights": np.zeros((5, 52)), "times": np.arange(5) / 30, "fps": 30, "source": "made.csv"}
    with pytest.raises(CaptureError) as e:
        Capture(**{**fields, **change})
    assert str(e.value).startswith(f"made.csv: {message}"), str(e.value)


@pytest.mark.parametrize("write", [write_livelink_csv, write_weights_json])
def test_a_failing_write_leaves_the_old_file_and_no_temporary(tmp_path, write):
    target = tmp_path / ("out.csv" if write is write_livelink_csv else "out.json")
    target.write_text("old\n", encoding="utf-8")
    cap = _capture()
    object.__setattr__(cap, "weights", np.zeros((5, 51), dtype=np.float32))  # a field replaced after it was made
    with pytest.raises(CaptureError, match="weights: expected an array of shape"):
        write(target, cap)
    assert target.read_text(encoding="utf-8") == "old\n" and os.listdir(tmp_path) == [target.name]
    with pytest.raises(CaptureError, match="expected a Capture, found dict"):
        write(target, {"weights": cap.weights})
    assert os.listdir(tmp_path) == [target.name]


def test_a_write_that_runs_out_of_room_midway_leaves_the_old_file(tmp_path):
    """The process may write 20 KB a file: the CSV of 200 frames (100 KB) fails while rows are written."""
    target = tmp_path / "out.csv"
    target.write_text("old\n", encoding="utf-8")
    code = textwrap.dedent(f"""
        import resource, sys
        import numpy as np
        from fapstream.arkit import Capture, write_livelink_csv
        cap = Capture(weights=np.full((200, 52), 0.5), times=np.arange(200) / 30, fps=30)
        resource.setrlimit(resource.RLIMIT_FSIZE, (20000, resource.getrlimit(resource.RLIMIT_FSIZE)[1]))
        try:
            write_livelink_csv({str(target)!r}, cap)
        except Exception as e:
            print(type(e).__name__, e)
    """)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.stdout.startswith(f"FapstreamError {target}: cannot write it: file too large"), out.stdout + out.stderr
    assert target.read_text(encoding="utf-8") == "old\n" and os.listdir(tmp_path) == [target.name]
