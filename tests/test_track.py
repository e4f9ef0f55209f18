"""The face tracker of issue 25 (``fapplay track``): the One-Euro filter, FaceMesh landmarks to FAP values against
a known motion, the video sources (image sequences, variable frame rate, downscaling, bad files), the tracker's
timing and masking, and the command line end to end on short clips of the built-in head rendered by fapplay.

The clips are rendered once per session into a temporary folder (samples/surprise.fap, frames 0-19 at 320x240:
the neutral face, then the jaw drops and the brows rise); nothing binary is committed."""

from __future__ import annotations

import math
import os
import shutil
import wave
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest

os.environ.setdefault("GLOG_minloglevel", "2")  # quiet MediaPipe (read when its libraries load)

from conftest import run_fapplay  # noqa: E402

from fapstream.errors import FapstreamError  # noqa: E402
from fapstream.mpeg4.fapfile import read_fap  # noqa: E402
from fapstream.track.filter import OneEuro  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
W, H = 320, 240
PICTURES = 20  # frames 0-19 of samples/surprise.fap
AU_DEG = math.radians(1.0) / 1e-5  # FAP angle units per degree


# -- fixtures: the extra, the renders, the neutral landmarks -------------------------------------------------------


@pytest.fixture(scope="session")
def av():
    """PyAV and MediaPipe (the ``track`` extra): the tests that track or decode skip without them."""
    pytest.importorskip("mediapipe")
    return pytest.importorskip("av")


@pytest.fixture(scope="session")
def frames_dir(tmp_path_factory) -> Path:
    """samples/surprise.fap frames 0-19 played by fapplay at 320x240 into frames/0000.png..0019.png (frame 0 is
    the neutral face: every FAP of the stream's first frame is 0)."""
    d = tmp_path_factory.mktemp("track_frames")
    r = run_fapplay(ROOT / "samples" / "surprise.fap", "--frames", f"0:{PICTURES}", "-o", d / "%04d.png",
                    "--size", f"{W}x{H}", "-q")
    assert r.code == 0, r.err
    assert len(list(d.glob("*.png"))) == PICTURES
    return d


def _pictures(folder: Path) -> list[np.ndarray]:
    import imageio.v3 as iio

    return [np.ascontiguousarray(np.asarray(iio.imread(p))[:, :, :3]) for p in sorted(folder.glob("*.png"))]


def write_clip(av, path: Path, pictures, fps: int = 25, codec: str = "libx264") -> Path:
    """The pictures as a constant-rate video written with PyAV."""
    h, w = pictures[0].shape[:2]
    with av.open(os.fspath(path), "w") as c:
        s = c.add_stream(codec, rate=fps)
        s.width, s.height, s.pix_fmt = w, h, "yuv420p"
        for p in pictures:
            for pk in s.encode(av.VideoFrame.from_ndarray(np.ascontiguousarray(p), format="rgb24")):
                c.mux(pk)
        for pk in s.encode():
            c.mux(pk)
    return path


@pytest.fixture(scope="session")
def clip(av, frames_dir, tmp_path_factory) -> Path:
    """The 20 rendered pictures as an H.264 clip at 25 fps."""
    return write_clip(av, tmp_path_factory.mktemp("track_clip") / "clip.mp4", _pictures(frames_dir))


@pytest.fixture(scope="session")
def neutral(av, frames_dir) -> np.ndarray:
    """FaceMesh's (478, 3) landmarks of the neutral render (frame 0), pixels."""
    import imageio.v3 as iio

    from fapstream.track.facemesh import FaceMesh

    with FaceMesh() as mesh:
        lm = mesh(np.ascontiguousarray(np.asarray(iio.imread(frames_dir / "0000.png"))[:, :, :3]))
    assert lm is not None, "FaceMesh found no face in the neutral render of the built-in head"
    return lm


def decoded_frames(av, path: Path) -> list[np.ndarray]:
    with av.open(os.fspath(path)) as c:
        return [f.to_ndarray(format="rgb24") for f in c.decode(video=0)]


def one_error_line(err: str) -> str:
    """The single ``fapplay: error: ...`` line of a failed run."""
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("fapplay: error: "), err
    return lines[0]


# -- the One-Euro filter -----------------------------------------------------------------------------------------


def test_one_euro_passes_a_constant_unchanged():
    f = OneEuro(min_cutoff=1.0, beta=0.5)
    x = np.array([3.0, -7.5, 0.0, 1e4])
    for i in range(60):
        np.testing.assert_array_equal(f(i / 25, x), x)


def _step_lag(min_cutoff: float, beta: float = 0.0, fps: float = 25.0) -> tuple[int, list[float]]:
    """Frames after a 0 -> 100 step until the output is within 10 % of it, and the outputs."""
    f = OneEuro(min_cutoff=min_cutoff, beta=beta)
    out = [float(f(i / fps, np.array([0.0 if i < 5 else 100.0]))[0]) for i in range(200)]
    return next(i for i, v in enumerate(out) if v >= 90.0) - 5, out


def test_one_euro_follows_a_step_with_the_documented_lag():
    lags = {}
    for fc in (0.5, 1.0, 3.0, 10.0):
        lag, out = _step_lag(fc)
        lags[fc] = lag
        assert out[:5] == [0.0] * 5
        assert all(b >= a for a, b in zip(out, out[1:], strict=False)), "the step is followed monotonically"
        assert max(out) <= 100.0 + 1e-9, "no overshoot"
        assert out[-1] == pytest.approx(100.0, abs=1e-3)
        # the first frame after the step moves by alpha = 1 / (1 + 1 / (2 pi fc dt)) of it (beta 0: fixed cut-off)
        assert out[5] == pytest.approx(100.0 / (1.0 + 1.0 / (2 * math.pi * fc / 25.0)), rel=1e-9)
    assert lags[0.5] > lags[1.0] > lags[3.0] > lags[10.0] >= 0, lags
    # the speed term raises the cut-off while the value moves: less lag than the same filter without it
    assert _step_lag(1.0, beta=0.05)[0] < lags[1.0]


def test_one_euro_nan_channel_passes_as_nan_and_restarts():
    both, alone = OneEuro(1.0, 0.0), OneEuro(1.0, 0.0)
    rng = np.random.default_rng(0)
    signal = np.cumsum(rng.normal(0, 5, 40))
    for i, s in enumerate(signal):
        t = i / 25
        second = np.nan if 10 <= i < 20 else (0.0 if i < 10 else 50.0)
        out = both(t, np.array([s, second]))
        # the healthy channel is filtered as if it were alone
        assert out[0] == pytest.approx(float(alone(t, np.array([s]))[0]), abs=1e-12)
        if 10 <= i < 20:
            assert np.isnan(out[1])
        elif i == 20:
            assert out[1] == 50.0, "a channel back from NaN starts again at its raw value, not from its old one"
        elif i > 20:
            assert out[1] == pytest.approx(50.0)


@pytest.mark.parametrize("args", [(0.0, 0.01, 1.0), (-1.0, 0.01, 1.0), (3.0, -0.1, 1.0), (3.0, 0.01, 0.0),
                                  (float("nan"), 0.01, 1.0), (3.0, float("nan"), 1.0)])
def test_one_euro_rejects_invalid_parameters(args):
    with pytest.raises(ValueError, match="One-Euro filter"):
        OneEuro(*args)


# -- FaceMesh landmarks to FAP values ----------------------------------------------------------------------------


def _moved(neutral: np.ndarray, pitch: float, yaw: float, roll: float, scale: float, shift) -> np.ndarray:
    """The neutral landmarks turned (degrees, as the player turns the head), scaled and moved, in FaceMesh
    pixels."""
    from fapstream.face.pose import rotation_matrix
    from fapstream.track.analysis import AXES, face_axes

    R = rotation_matrix(*np.radians([pitch, yaw, roll]))
    face = face_axes(neutral)
    pivot = face.mean(axis=0) + np.array([0.0, -40.0, -30.0])  # any pivot: the translation is free
    return ((scale * (face - pivot) @ R.T + pivot + np.asarray(shift, float)) * AXES)


@pytest.mark.parametrize("pose", [(-6.0, 10.0, 0.0, 1.2, (14.0, -9.0, 5.0)),
                                  (8.0, -15.0, 5.0, 0.8, (-30.0, 12.0, 0.0))],
                         ids=["yaw10-pitch-6-scale1.2", "yaw-15-pitch8-roll5-scale0.8"])
def test_rigid_head_motion_gives_head_faps_and_no_expression(neutral, pose):
    from fapstream.mpeg4.motion import HEAD_FAPS
    from fapstream.track.analysis import FapAnalyser

    a = FapAnalyser(neutral, correct_pose=False)  # the fit's geometry (the correction is of FaceMesh's bias)
    values, residual = a.values(_moved(neutral, *pose))
    pitch, yaw, roll = pose[:3]
    got = values[np.array(HEAD_FAPS) - 1] / AU_DEG
    np.testing.assert_allclose(got, [pitch, yaw, roll], atol=0.3)
    assert residual < 1e-6
    linear = a.linear.numbers
    assert len(linear) >= 30
    np.testing.assert_allclose(values[linear - 1], 0.0, atol=1.0)  # FAPU steps: no expression from head motion
    np.testing.assert_allclose(values[[22, 23, 24, 25]], 0.0, atol=0.3 * AU_DEG)  # eyes still look ahead
    assert np.isnan(values[[0, 1, 26, 27]]).all()  # high-level records and eyeball thrust: not given


@pytest.mark.parametrize("correct", [True, False])
def test_neutral_against_itself_is_zero(neutral, correct):
    from fapstream.track.analysis import FapAnalyser

    a = FapAnalyser(neutral, correct_pose=correct)  # the correction's features are all 0 at the neutral
    values, residual = a.values(neutral)
    given = a.numbers - 1
    np.testing.assert_allclose(values[given], 0.0, atol=1e-6)
    assert np.isnan(np.delete(values, given)).all()
    assert {3, 19, 23, 31, 48, 49, 50}.issubset(set(a.numbers.tolist()))


def test_chin_down_opens_the_jaw(neutral):
    from fapstream.track.analysis import FapAnalyser
    from fapstream.track.fdp import LANDMARK_OF_FP

    a = FapAnalyser(neutral, correct_pose=False)
    moved = neutral.copy()
    moved[LANDMARK_OF_FP["2.1"], 1] += 0.2 * a.fapu.MNS0  # image y is down
    values, _ = a.values(moved)
    assert values[2] == pytest.approx(0.2 * 1024, abs=2.0)  # FAP 3 open_jaw, MNS units
    others = np.delete(a.numbers - 1, np.flatnonzero(a.numbers == 3))
    np.testing.assert_allclose(values[others], 0.0, atol=1.0)  # the chin is no skull landmark: no head motion


@pytest.mark.parametrize("irises, dx, dy, faps, sign", [
    ("L", +1, 0, (23, 24), +1), ("L", -1, 0, (23, 24), -1), ("R", +1, 0, (23, 24), +1), ("R", -1, 0, (23, 24), -1),
    ("LR", +1, 0, (23, 24), +1), ("LR", 0, -1, (25, 26), -1), ("LR", 0, +1, (25, 26), +1)])
def test_iris_moved_gives_the_eyeball_rotation_its_sign(neutral, irises, dx, dy, faps, sign):
    """The picture's right is MPEG-4 +x (the subject's left), up is -y in the picture; positive eyeball yaw turns
    the gaze toward +x, positive pitch toward -y (down). The eyes move together: one iris moved turns both."""
    from fapstream.track.analysis import EYE_RADIUS_ES, FapAnalyser
    from fapstream.track.fdp import LANDMARK_OF_FP

    a = FapAnalyser(neutral, correct_pose=False)
    moved = neutral.copy()
    step = 0.03 * a.fapu.ES0
    for side in irises:  # iris centres: FP 3.5 (left), 3.6 (right)
        moved[LANDMARK_OF_FP["3.5" if side == "L" else "3.6"], :2] += (dx * step, dy * step)
    values, _ = a.values(moved)
    got = values[np.array(faps) - 1]
    assert (np.sign(got) == sign).all(), got
    assert abs(got[0]) > 0.5 * AU_DEG  # a glance, not noise
    if irises == "LR":  # both irises moved alike: the gaze is their offset on an eyeball of the stated radius
        np.testing.assert_allclose(np.abs(got), math.atan2(0.03, EYE_RADIUS_ES) / 1e-5, rtol=1e-6)
    other = (25, 26) if faps == (23, 24) else (23, 24)
    np.testing.assert_allclose(values[np.array(other) - 1], 0.0, atol=1e-6)


def test_analyser_rejects_a_bad_neutral(neutral):
    from fapstream.track.analysis import FapAnalyser

    with pytest.raises(ValueError, match="478, 3"):
        FapAnalyser(neutral[:468])
    bad = neutral.copy()
    bad[5, 0] = np.nan
    with pytest.raises(ValueError, match="finite"):
        FapAnalyser(bad)
    flat = neutral.copy()
    flat[:, 0] = 100.0  # every landmark on one vertical line: no eye separation
    with pytest.raises(FapstreamError, match="the neutral face") as e:
        FapAnalyser(flat)
    assert "\n" not in str(e.value)


# -- the tracker's timing and masking (a given detector, no model) ----------------------------------------------


def test_tracker_drops_pictures_on_one_frame_number_and_masks_missing_faces(neutral):
    from fapstream.track.analysis import FapAnalyser
    from fapstream.track.fdp import LANDMARK_OF_FP
    from fapstream.track.tracker import Tracker, track_frames

    jaw = neutral.copy()
    jaw[LANDMARK_OF_FP["2.1"], 1] += 0.2 * FapAnalyser(neutral).fapu.MNS0
    small = neutral * 0.5
    seen = iter([[neutral], [jaw], [jaw], [], [jaw, small], [neutral]])
    times = [0.0, 0.04, 0.05, 0.12, 0.16, 0.40]  # 0.05 lands on frame 1 again (a variable rate's jitter)
    tracker = Tracker(25.0, cutoff=None, detector=lambda rgb: next(seen), correct_pose=False)
    picture = np.zeros((8, 8, 3), np.uint8)
    out = list(track_frames(((t, picture) for t in times), tracker))
    assert [f.index for f in out] == list(range(6))
    assert [f.frame.number if f.frame else None for f in out] == [0, 1, None, 3, 4, 10]
    assert tracker.dropped == 1 and tracker.neutral_index == 0
    assert [f.faces for f in out] == [1, 1, 1, 0, 2, 1]
    assert out[1].frame.values[2] == pytest.approx(205, abs=1)  # FAP 3, rounded
    no_face = out[3]
    assert not no_face.frame.mask.any() and no_face.confidence == 0.0  # nothing transmitted: the masked policy
    assert [out[i].confidence for i in (0, 1, 4, 5)] == pytest.approx([1.0] * 4)  # the skull did not move
    assert out[5].frame.values[2] == 0


def test_tracker_with_no_face_anywhere_is_one_error():
    from fapstream.track.tracker import Tracker, track_frames

    tracker = Tracker(25.0, detector=lambda rgb: [])
    with pytest.raises(FapstreamError, match="no face found in any picture"):
        list(track_frames(((i / 25, np.zeros((8, 8, 3), np.uint8)) for i in range(5)), tracker))


# -- video sources -----------------------------------------------------------------------------------------------


def test_image_sequence_from_one_is_timed_at_the_given_fps(av, frames_dir, tmp_path):
    import imageio.v3 as iio

    from fapstream.track.video import open_video

    for i in range(5):
        shutil.copy(frames_dir / f"{i:04d}.png", tmp_path / f"{i + 1:04d}.png")
    with open_video(tmp_path / "%04d.png", fps=10) as src:
        info = src.info
        got = list(src)
    assert (info.kind, info.frames, info.width, info.height, info.fps, info.scaled) == ("images", 5, W, H, 10.0, None)
    assert [t for t, _ in got] == pytest.approx([0.0, 0.1, 0.2, 0.3, 0.4])
    np.testing.assert_array_equal(got[0][1], np.asarray(iio.imread(tmp_path / "0001.png"))[:, :, :3])
    np.testing.assert_array_equal(got[4][1], np.asarray(iio.imread(tmp_path / "0005.png"))[:, :, :3])
    with open_video(tmp_path / "%04d.png") as src:
        assert src.info.fps == 25.0


def test_variable_frame_rate_clip_gives_its_own_timestamps(av, tmp_path):
    from fapstream.track.video import open_video

    times = [0.0, 0.04, 0.12, 0.13, 0.30, 0.50, 0.52, 0.90]
    path = tmp_path / "vfr.mkv"
    with av.open(os.fspath(path), "w") as c:
        s = c.add_stream("libx264", rate=25)
        s.width, s.height, s.pix_fmt = 64, 48, "yuv420p"
        s.codec_context.time_base = s.time_base = Fraction(1, 1000)
        for i, t in enumerate(times):
            f = av.VideoFrame.from_ndarray(np.full((48, 64, 3), 25 * i, np.uint8), format="rgb24")
            f.pts, f.time_base = int(round(t * 1000)), Fraction(1, 1000)
            for pk in s.encode(f):
                c.mux(pk)
        for pk in s.encode():
            c.mux(pk)
    with open_video(path) as src:
        got = list(src)
    assert [t for t, _ in got] == pytest.approx(times, abs=1e-6)
    # the pictures come in presentation order: their grey levels rise
    levels = [float(p.mean()) for _, p in got]
    assert all(b > a for a, b in zip(levels, levels[1:], strict=False)), levels


def test_large_pictures_are_scaled_down(av, tmp_path):
    from PIL import Image

    from fapstream.track.video import open_video

    picture = np.zeros((1200, 1600, 3), np.uint8)
    picture[:, :800] = 255  # left half white
    path = write_clip(av, tmp_path / "big.mp4", [picture, picture], codec="mpeg4")
    with open_video(path, max_side=400) as src:
        info = src.info
        got = [p for _, p in src]
    assert (info.width, info.height, info.scaled) == (1600, 1200, (400, 300))
    assert [p.shape for p in got] == [(300, 400, 3)] * 2
    assert got[0][:, :190].mean() > 240 and got[0][:, 210:].mean() < 15
    Image.fromarray(picture).save(tmp_path / "0000.png")
    with open_video(tmp_path / "%04d.png", max_side=800) as src:
        assert src.info.scaled == (800, 600)
        assert next(iter(src))[1].shape == (600, 800, 3)
    with open_video(path) as src:  # the default limit: 1280
        assert src.info.scaled == (1280, 960)
    with open_video(path, max_side=1600) as src:  # within the limit: as given
        assert src.info.scaled is None and next(iter(src))[1].shape == (1200, 1600, 3)


def _truncated(av, tmp_path: Path, ext: str) -> Path:
    rng = np.random.default_rng(1)
    whole = write_clip(av, tmp_path / f"whole.{ext}", [rng.integers(0, 256, (120, 160, 3), np.uint8)
                                                        for _ in range(30)], codec="mpeg4")
    data = whole.read_bytes()
    cut = tmp_path / f"cut.{ext}"
    cut.write_bytes(data[: len(data) // 2])
    return cut


@pytest.mark.parametrize("kind", ["text", "wav", "truncated-avi", "truncated-mp4", "missing", "no-sequence"])
def test_unreadable_sources_are_one_error_naming_the_file(av, tmp_path, kind):
    from fapstream.track.video import open_video

    if kind == "text":
        path, expect = tmp_path / "notes.mp4", "not a video"
        path.write_text("hello, this is not a video\n")
    elif kind == "wav":
        path, expect = tmp_path / "sound.wav", "no video stream"
        with wave.open(os.fspath(path), "wb") as w:
            w.setnchannels(1)
            w.setsampwidth(2)
            w.setframerate(8000)
            w.writeframes(b"\0\0" * 800)
    elif kind.startswith("truncated"):
        path, expect = _truncated(av, tmp_path, kind.split("-")[1]), ""
    elif kind == "missing":
        path, expect = tmp_path / "absent.mp4", "no such file"
    else:
        path, expect = tmp_path / "%04d.png", "no picture"
    with pytest.raises(FapstreamError) as e:
        with open_video(path) as src:
            for _ in src:
                pass
    msg = str(e.value)
    assert "\n" not in msg and msg.startswith(os.fspath(path)), msg
    assert expect in msg


# -- fapplay track end to end ------------------------------------------------------------------------------------


@pytest.fixture(scope="session")
def tracked(clip, tmp_path_factory):
    """``fapplay track clip.mp4 -o out.fap --json-report r.json --overlay ov.mp4``."""
    import json

    d = tmp_path_factory.mktemp("tracked")
    r = run_fapplay("track", clip, "-o", d / "out.fap", "--json-report", d / "r.json", "--overlay", d / "ov.mp4")
    assert r.code == 0, r.err
    return d, json.loads((d / "r.json").read_text()), r


@pytest.mark.slow
def test_track_writes_a_fap_stream_that_follows_the_face(tracked):
    d, _, run = tracked
    stream = read_fap(d / "out.fap")
    # the only notes: a one-way FAP below its neutral, kept as the FAP encoder keeps it (a jaw that moved back)
    assert stream.fps == 25.0 and all("negative value for unidirectional FAP" in w for w in stream.warnings)
    assert [f.number for f in stream.frames] == list(range(PICTURES))
    for f in stream.frames:
        assert f.mask[[2, 30, 47]].all()  # FAPs 3 (open_jaw), 31 (raise_l_i_eyebrow), 48 (head pitch)
    jaw = np.array([f.values[2] for f in stream.frames])
    brow = np.array([f.values[30] for f in stream.frames])
    # the neutral is the zero: the first picture and those at rest after it, averaged (a pixel is ~70 units here)
    assert abs(jaw[0]) <= 60 and abs(brow[0]) <= 60, (jaw[:3], brow[:3])
    # surprise: the jaw drops (600 at the end) and the inner brows rise (260)
    assert jaw[-5:].mean() > 150 and brow[-5:].mean() > 60, (jaw, brow)
    assert "20 of 20 pictures tracked" in run.err


@pytest.mark.slow
def test_track_report(tracked):
    _, report, _ = tracked
    assert {"frames", "tracked_frames", "fps", "neutral_frame", "per_frame"} <= set(report)
    assert (report["frames"], report["tracked_frames"], report["fps"]) == (PICTURES, PICTURES, 25.0)
    assert report["neutral_frame"] == 0 and report["several_faces"] == 0 and report["dropped_frames"] == 0
    rows = report["per_frame"]
    assert [r["picture"] for r in rows] == list(range(PICTURES)) == [r["frame"] for r in rows]
    assert [r["time"] for r in rows] == pytest.approx([i / 25 for i in range(PICTURES)])
    assert all(0.0 <= r["confidence"] <= 1.0 for r in rows)
    # the neutral fits itself; a still head with an expression is still a face (confidence not clipped to 0)
    assert rows[0]["confidence"] == 1.0 and min(r["confidence"] for r in rows) > 0.0


@pytest.mark.slow
def test_track_overlay_draws_on_every_picture(av, tracked, clip):
    d, _, _ = tracked
    overlay, source = decoded_frames(av, d / "ov.mp4"), decoded_frames(av, clip)
    assert len(overlay) == len(source) == PICTURES
    assert overlay[0].shape == (H, W, 3)

    def red(p):  # the FPs' dots
        p = p.astype(int)
        return int(((p[..., 0] > 200) & (p[..., 1] < 90) & (p[..., 2] < 90)).sum())

    for i in (0, PICTURES - 1):
        assert red(overlay[i]) > 100 and red(source[i]) < 10, (red(overlay[i]), red(source[i]))


@pytest.mark.slow
def test_track_plays_onto_a_face(av, clip, tmp_path):
    out = tmp_path / "played.mp4"
    r = run_fapplay("track", clip, "-o", out, "--bank", "default", "--size", "160x128")
    assert r.code == 0, r.err
    frames = decoded_frames(av, out)
    assert len(frames) == PICTURES and frames[0].shape == (128, 160, 3)
    assert not list(tmp_path.glob("*.fap"))  # the stream lived in a temporary folder
    assert np.abs(frames[-1].astype(int) - frames[0].astype(int)).mean() > 1.0  # the face moved


@pytest.mark.slow
def test_track_video_with_no_face_fails_and_writes_nothing(av, tmp_path):
    import imageio.v3 as iio

    src = tmp_path / "blank"
    src.mkdir()
    for i in range(6):
        iio.imwrite(src / f"{i:04d}.png", np.full((H, W, 3), (40, 90, 160), np.uint8))
    out = tmp_path / "out"
    out.mkdir()
    r = run_fapplay("track", src / "%04d.png", "-o", out / "o.fap", "--json-report", out / "r.json",
                    "--overlay", out / "ov.mp4", "--fap", out / "also.fap")
    assert r.code == 2
    assert "no face" in one_error_line(r.err)
    assert list(out.iterdir()) == []


@pytest.mark.slow
def test_track_two_faces_tracks_the_largest_and_says_so(av, frames_dir, neutral, tmp_path):
    import json

    import imageio.v3 as iio
    from PIL import Image

    from fapstream.track.analysis import FapAnalyser

    for i, big in enumerate(_pictures(frames_dir)[:8]):
        small = np.asarray(Image.fromarray(big).resize((240, 180), Image.BILINEAR))
        canvas = np.full((H, W + 240, 3), 30, np.uint8)
        canvas[:, :W] = big
        canvas[30:210, W:] = small
        iio.imwrite(tmp_path / f"{i + 1:04d}.png", canvas)
    r = run_fapplay("track", tmp_path / "%04d.png", "--fps", "10", "--json-report", tmp_path / "r.json")
    assert r.code == 0, r.err
    report = json.loads((tmp_path / "r.json").read_text())
    assert report["several_faces"] > 0 and report["frames"] == 8 and report["fps"] == 10.0
    assert [row["time"] for row in report["per_frame"]] == pytest.approx([i / 10 for i in range(8)])
    assert "with several faces" in r.err
    # the FAPU are the big face's (the small one's eye separation is 0.75 of it)
    assert report["fapu"]["ES0"] == pytest.approx(FapAnalyser(neutral).fapu.ES0, rel=0.08)


@pytest.fixture
def opened(monkeypatch) -> list:
    """The sources track_video opened in this test (none: it stopped before any work)."""
    import fapstream.track.video as video

    calls = []
    real = video.open_video

    def spy(*args, **kwargs):
        calls.append(args)
        return real(*args, **kwargs)

    monkeypatch.setattr(video, "open_video", spy)
    return calls


@pytest.mark.slow
def test_track_neutral_frame_past_the_end_fails_and_writes_nothing(clip, tmp_path, opened):
    r = run_fapplay("track", clip, "-o", tmp_path / "o.fap", "--json-report", tmp_path / "r.json",
                    "--overlay", tmp_path / "ov.mp4", "--neutral-frame", "99")
    assert r.code == 2
    line = one_error_line(r.err)
    assert "neutral frame 99" in line and "end" in line
    assert list(tmp_path.iterdir()) == []
    assert len(opened) == 1  # the clip was read to its end (and the spy of the tests below sees an opening)


@pytest.mark.parametrize("flag", ["-o", "--overlay", "--json-report", "--fap"])
def test_track_output_equal_to_the_input_fails_before_any_work(clip, tmp_path, opened, flag):
    video = tmp_path / "in.mp4"
    shutil.copy(clip, video)
    before = video.read_bytes()
    args = ["-o", tmp_path / "o.fap"] if flag != "-o" else []
    r = run_fapplay("track", video, *args, flag, video)
    assert r.code == 2
    assert "in.mp4" in one_error_line(r.err)
    assert video.read_bytes() == before and opened == []
    assert sorted(p.name for p in tmp_path.iterdir()) == ["in.mp4"]


def test_track_bad_bank_with_a_player_output_fails_before_tracking(clip, tmp_path, opened):
    r = run_fapplay("track", clip, "-o", tmp_path / "o.mp4", "--bank", "nosuchbank", "--json-report",
                    tmp_path / "r.json")
    assert r.code == 2
    assert "nosuchbank" in one_error_line(r.err)
    assert opened == [] and list(tmp_path.iterdir()) == []


# -- bugs found while writing these tests, fixed --------------------------------------------------------------------


def test_track_overlay_of_a_video_whose_size_is_no_multiple_of_16(av, frames_dir, tmp_path):
    pictures = [p[:232] for p in _pictures(frames_dir)[:5]]
    video = write_clip(av, tmp_path / "crop.mp4", pictures)
    r = run_fapplay("track", video, "-o", tmp_path / "o.fap", "--overlay", tmp_path / "ov.mp4")
    assert r.code == 0, r.err
    assert len(decoded_frames(av, tmp_path / "ov.mp4")) == 5


@pytest.mark.parametrize("fps", ["-5", "0"])
def test_track_bad_fps_is_one_error_before_any_work(av, frames_dir, tmp_path, opened, fps):
    r = run_fapplay("track", frames_dir / "%04d.png", "--fps", fps, "-o", tmp_path / "o.fap")
    assert r.code == 2
    assert "fps" in one_error_line(r.err)
    assert opened == [] and list(tmp_path.iterdir()) == []


def test_track_fps_of_a_video_is_refused(av, clip, tmp_path, opened):
    r = run_fapplay("track", clip, "--fps", "50", "-o", tmp_path / "o.fap")
    assert r.code == 2
    assert "image sequence" in one_error_line(r.err)
    assert opened == [] and list(tmp_path.iterdir()) == []


def test_track_help_shows_the_image_pattern_once_escaped():
    r = run_fapplay("track", "--help")
    assert r.code == 0
    assert "%%" not in r.out and "frames/%04d.png" in r.out


@pytest.mark.slow
def test_the_head_angle_correction_helps_on_a_clip_it_was_not_fitted_on(tmp_path):
    """FaceMesh reads a dropped jaw and a turned head as a pitch of the skull; the fitted correction
    (fapstream/data/track_pose.npz, scripts/make_track_pose.py) takes most of it out on a clip of its own: a
    jaw dropping while the head turns and nods, on the built-in head."""
    from fapstream import FapFrame, read_fap, write_fap
    from fapstream.track.tracker import Tracker, track_frames
    from fapstream.track.video import open_video

    n, lead = 50, 8
    t = np.linspace(0.0, 1.0, n)
    frames = [FapFrame.from_values(i, {3: 0.0, 48: 0.0, 49: 0.0}) for i in range(lead)]
    for i, s in enumerate(t):
        frames.append(FapFrame.from_values(lead + i, {3: round(450 * np.sin(np.pi * s)),
                                                      48: round(7 * AU_DEG * np.sin(2 * np.pi * s)),
                                                      49: round(18 * AU_DEG * s)}))
    fap = tmp_path / "turn.fap"
    write_fap(fap, frames, 25.0)
    r = run_fapplay(fap, "-o", tmp_path / "turn.mp4", "--size", "640x480")
    assert r.code == 0, r.err
    truth = np.array([f.values[47:50] for f in read_fap(fap).frames]) / AU_DEG
    errors = {}
    for correct in (False, True):
        with open_video(tmp_path / "turn.mp4") as source:
            tracker = Tracker(source.info.fps, cutoff=None, correct_pose=correct)
            got = np.array([f.frame.values[47:50] for f in track_frames(source, tracker)]) / AU_DEG
            tracker.close()
        errors[correct] = float(np.sqrt(np.mean((got - truth[:len(got)]) ** 2)))
    assert errors[True] < 0.8 * errors[False], errors
