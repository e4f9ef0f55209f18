"""The ARKit-52 bridge (fapstream.bank.arkit, the .csv/.json outputs, ``fapplay encode CAPTURE``): which bank entries
are ARKit shapes, a capture's meshes and their rotations read back by the encoder, a real take's round trip
ARKit -> FAP -> ARKit on ICT-FaceKit's rig bank (header, frame count, mesh error, angles), the fitted mapping for
banks without ARKit shapes, refusals in one line, and outputs that leave nothing on failure. Tests of the real take
skip where ../shared/capture is absent."""

from __future__ import annotations

import dataclasses
import json
import logging
from pathlib import Path

import numpy as np
import pytest

import fapstream
from fapstream.arkit import ARKIT_NAMES, LIVELINK_HEADER, Capture, read_capture, write_livelink_csv
from fapstream.bank import arkit as A
from fapstream.bank.bank import build_bank
from fapstream.bank.encode import FapEncoder
from fapstream.bank.sources import BankSpec, load_bank
from fapstream.errors import ConfigError
from fapstream.mpeg4.fapfile import read_fap
from fapstream.mpeg4.fapu import AU_RAD

SMILE = Path(__file__).resolve().parent.parent / "samples" / "smile.fap"
ANGLE_TOL = 1.01 * AU_RAD  # angles go through whole FAP units (1e-5 rad): back within one unit
CUT = (1000, 1060)  # 60 rows of the real take where the face moves (brows, lids, mouth)
IDX = {n: i for i, n in enumerate(ARKIT_NAMES)}

# the toy face's action units under ARKit names in the spellings people use (Apple's, Live Link's, ICT-FaceKit's)
TOY_NAMES = {"AU1_L": "browInnerUp_L", "AU1_R": "browInnerUp_R", "AU2_L": "BrowOuterUpLeft",
             "AU2_R": "browOuterUpRight", "AU4_L": "browDownLeft",
             "AU4_R": "browDown_R", "AU5_L": "eyeWideLeft", "AU5_R": "eyeWideRight",
             "AU6_L": "cheekSquint_L", "AU6_R": "cheekSquint_R", "AU12_L": "mouthSmileLeft",
             "AU12_R": "MouthSmileRight", "AU15_L": "mouthFrownLeft", "AU15_R": "mouthFrownRight",
             "AU43_L": "eyeBlinkLeft", "AU43_R": "eyeBlinkRight", "AU26": "jawOpen", "AU18": "mouthPucker"}
# more shapes as mixtures of those, so the toy names over half the 52
TOY_MIXES = {"eyeSquintLeft": {"AU6_L": 0.5, "AU43_L": 0.3}, "eyeSquintRight": {"AU6_R": 0.5, "AU43_R": 0.3},
             "mouthStretchLeft": {"AU12_L": 0.6, "AU15_L": 0.4}, "mouthStretchRight": {"AU12_R": 0.6, "AU15_R": 0.4},
             "mouthPressLeft": {"AU15_L": 0.3}, "mouthPressRight": {"AU15_R": 0.3},
             "noseSneerLeft": {"AU4_L": 0.4, "AU12_L": 0.3}, "noseSneerRight": {"AU4_R": 0.4, "AU12_R": 0.3},
             "mouthFunnel": {"AU18": 0.7, "AU26": 0.2}}


@pytest.fixture(scope="module")
def ict_rig():
    return load_bank("ict@rig")


@pytest.fixture(scope="module")
def toy_arkit(toyrig):
    """The toy face as an ARKit-named rig bank (26 of the 52 shapes, the fewest that make it ARKit-named)."""
    targets = {TOY_NAMES[k]: v for k, v in toyrig.targets.items() if k in TOY_NAMES}
    for name, mix in TOY_MIXES.items():
        targets[name] = sum(w * toyrig.targets[k] for k, w in mix.items()).astype(np.float32)
    rig = dataclasses.replace(toyrig, name="toy-arkit", targets=targets, rig_bank=None)
    return build_bank(rig.check(), "rig")


@pytest.fixture(scope="module")
def cut(take, tmp_path_factory):
    """The take's header and 60 of its rows, as a Live Link file of its own."""
    lines = take.read_text(encoding="utf-8").splitlines(keepends=True)
    path = tmp_path_factory.mktemp("cut") / "cut.csv"
    path.write_text(lines[0] + "".join(lines[1 + CUT[0]:1 + CUT[1]]), encoding="utf-8")
    return path


@pytest.fixture(scope="module")
def round_trip(cut, ict_rig, tmp_path_factory):
    """The cut encoded on ict@rig and played back on it to Live Link CSV: (capture, fap path, back.csv path)."""
    folder = tmp_path_factory.mktemp("rt")
    fap, back = folder / "cut.fap", folder / "back.csv"
    done = A.encode_capture(cut, "ict@rig", fap)
    assert done.frames == 60 and done.fps == 30.0 and done.source_bank == ict_rig.name
    fapstream.play(fap, back, bank="ict@rig")
    return read_capture(cut), fap, back


def _capture(weights, head=None, eyes=None, fps=30.0) -> Capture:
    weights = np.asarray(weights, np.float32)
    return Capture(weights, np.arange(len(weights)) / fps, fps, head, eyes)


# -- which entries ------------------------------------------------------------------------------------------------


def test_ict_rig_bank_names_43_shapes_its_split_shapes_as_two_entries(ict_rig):
    entries = A.arkit_entries(ict_rig)
    assert len(entries) == 43 and A.is_arkit(ict_rig) and A.gaze_by_rotation(ict_rig)
    labels = {n: tuple(ict_rig.labels[k] for k in e) for n, e in entries.items()}
    assert labels["browInnerUp"] == ("AU1_L", "AU1_R") and labels["cheekPuff"] == ("AU34_L", "AU34_R")
    assert labels["mouthSmileLeft"] == ("AU12_L",) and labels["eyeBlinkRight"] == ("AU43_R",)
    assert labels["jawOpen"] == ("AU26",) and labels["mouthPressLeft"] == ("mouthPress_L",)
    assert labels["mouthLeft"] == ("mouthLeft",)  # a direction, not a side
    # its gaze shapes are the eyeballs' rotation; it has no tongue; cheekRaiser is no ARKit shape
    assert A.missing_shapes(ict_rig) == ["tongueOut"]
    assert not any(n.startswith("eyeLook") for n in entries)
    assert not {"cheekRaiser_L", "cheekRaiser_R"} & set(labels["cheekSquintLeft"] + labels["cheekSquintRight"])


def test_ict_key_expressions_name_none_and_take_meshes_from_the_rig_bank(ict_rig):
    ict = load_bank("ict")
    assert A.arkit_entries(ict) == {} and not A.is_arkit(ict)
    assert A.source_bank(ict, BankSpec.parse("ict")) is ict_rig
    with pytest.raises(ConfigError, match="cannot take ARKit weights"):
        A.source_bank(ict)  # without its spec nothing says which rig bank it came from


def test_a_bank_labelled_with_arkit_spellings_is_arkit_named(toy_arkit):
    entries = A.arkit_entries(toy_arkit)
    assert len(entries) == 26 == A.MIN_SHAPES and A.is_arkit(toy_arkit)
    lab = {n: [toy_arkit.labels[k] for k in e] for n, e in entries.items()}
    assert lab["browInnerUp"] == ["browInnerUp_L", "browInnerUp_R"]
    assert lab["browOuterUpLeft"] == ["BrowOuterUpLeft"] and lab["browDownRight"] == ["browDown_R"]
    assert not A.gaze_by_rotation(toy_arkit)  # no eyeballs


def test_an_avatar_banks_map_from_its_rig_meta(toy_arkit):
    # an avatar rig keeps {canonical: the file's target name}; a label may be either
    labels = tuple("Smile_L" if lab == "mouthSmileLeft" else lab for lab in toy_arkit.labels)
    meta = {**toy_arkit.meta, "rig_meta": {"arkit": {"mouthSmileLeft": "Smile_L"}}}
    bank = dataclasses.replace(toy_arkit, labels=labels, meta=meta)
    assert bank.labels[A.arkit_entries(bank)["mouthSmileLeft"][0]] == "Smile_L"
    assert "mouthSmileLeft" not in A.arkit_entries(dataclasses.replace(toy_arkit, labels=labels))


def test_a_bank_with_few_arkit_names_is_not_arkit_named(rigbank, toy_arkit):
    assert A.arkit_entries(rigbank) == {} and not A.is_arkit(rigbank)  # action units
    few = dataclasses.replace(toy_arkit, labels=tuple(lab if i < 12 else f"other{i}"
                                                      for i, lab in enumerate(toy_arkit.labels)))
    assert 0 < len(A.arkit_entries(few)) < A.MIN_SHAPES and not A.is_arkit(few)
    with pytest.raises(ConfigError, match=r"name \d+ of the 52 ARKit shapes; ARKit weights play on ict, ict@rig"):
        A.capture_positions(few, _capture(np.zeros((1, 52))))


# -- meshes and angles ----------------------------------------------------------------------------------------------


def test_split_shapes_go_in_on_both_sides_and_come_out_as_their_mean(toy_arkit):
    w = np.zeros((1, 52))
    w[0, IDX["browInnerUp"]], w[0, IDX["jawOpen"]] = 0.6, 0.3
    e = A.entry_weights(toy_arkit, w)[0]
    sides = A.arkit_entries(toy_arkit)["browInnerUp"]
    assert e[list(sides)].tolist() == pytest.approx([0.6, 0.6]) and e.sum() == pytest.approx(1.5)
    e[sides[0]], e[sides[1]] = 0.2, 0.6
    back = A.arkit_weights(toy_arkit, e[None])[0]
    assert back[IDX["browInnerUp"]] == pytest.approx(0.4) and back[IDX["jawOpen"]] == pytest.approx(0.3)
    mesh = A.capture_positions(toy_arkit, _capture(w))[0]
    assert np.allclose(mesh, toy_arkit.positions(A.entry_weights(toy_arkit, w)), atol=1e-5)


def test_gaze_weights_and_angles_invert_each_other():
    rng = np.random.default_rng(0)
    live = np.zeros((50, 2, 3))
    live[:, :, :2] = rng.uniform(-0.4, 0.4, (50, 2, 2))
    w = np.zeros((50, 52))
    for name, v in A.gaze_weights(live).items():
        w[:, IDX[name]] = v
    assert np.abs(A.gaze_angles(w) - live[:, :, :2]).max() < 1e-12
    # the real take's rule: the left eye's yaw grows looking in, the right eye's looking out
    one = np.zeros((1, 52))
    one[0, IDX["eyeLookInLeft"]] = one[0, IDX["eyeLookOutRight"]] = 1.0
    assert (A.gaze_angles(one)[0, :, 0] > 0.4).all()


def _turning(n: int = 12) -> Capture:
    """A capture whose head and eyes turn (the real take's head columns are zero), with a little jaw and smile."""
    t = np.linspace(0, 1, n)
    head = np.stack([0.3 * np.sin(6 * t), 0.2 * np.cos(5 * t), 0.15 * np.sin(7 * t)], axis=1)  # yaw, pitch, roll
    eyes = np.zeros((n, 2, 3))
    eyes[:, :, 0], eyes[:, :, 1] = 0.25 * np.cos(4 * t)[:, None], -0.2 * t[:, None]
    w = np.zeros((n, 52))
    w[:, IDX["jawOpen"]], w[:, IDX["mouthSmileLeft"]] = 0.5 * t, 0.4
    return _capture(w, head, eyes)


def test_head_and_eye_rotations_come_back_from_the_encoder_with_live_links_signs(ict_rig):
    cap = _turning()
    enc = FapEncoder(ict_rig)
    frames = [enc.frame(i, p.astype(np.float64)) for i, p in enumerate(A.capture_meshes(ict_rig, cap))]
    values = np.array([f.values for f in frames])
    fap_head = values[:, [47, 48, 49]] * AU_RAD  # FAPs 48-50: pitch, yaw, roll
    fap_eyes = values[:, [22, 24, 23, 25]].reshape(-1, 2, 2) * AU_RAD  # 23/25 left yaw/pitch, 24/26 right
    back_head, back_eyes = A.livelink_angles(fap_head, fap_eyes)
    assert np.abs(back_head - cap.head).max() <= ANGLE_TOL
    assert np.abs(back_eyes[:, :, :2] - cap.eyes[:, :, :2]).max() <= ANGLE_TOL
    # Live Link's yaw turns toward the face's right (-x), its pitch down: MPEG-4 yaw negated, pitch kept
    assert np.allclose(fap_head[:, 1], -cap.head[:, 0], atol=ANGLE_TOL)
    assert np.allclose(fap_head[:, 0], cap.head[:, 1], atol=ANGLE_TOL)
    nose = ict_rig.fp_vertex[ict_rig.fp_index("9.3")]
    turned = A.capture_positions(ict_rig, _capture(np.zeros((1, 52)), head=[[0.3, 0, 0]]))[0]
    assert turned[nose, 0] < ict_rig.neutral[nose, 0] - 1.0  # HeadYaw > 0: the nose moves to the face's right
    look = np.zeros((1, 2, 3))
    look[0, 0, 0] = 0.3  # LeftEyeYaw > 0
    pupil = ict_rig.fp_vertex[ict_rig.fp_index("3.5")]
    gazed = A.capture_positions(ict_rig, _capture(np.zeros((1, 52)), eyes=look))[0]
    assert gazed[pupil, 0] < ict_rig.neutral[pupil, 0] - 0.2  # the left pupil moves toward -x too


def test_head_and_eye_angles_round_trip_through_a_play_to_live_link_csv(tmp_path):
    cap = _turning()
    write_livelink_csv(tmp_path / "turn.csv", cap)
    A.encode_capture(tmp_path / "turn.csv", "ict@rig", tmp_path / "turn.fap")
    fapstream.play(tmp_path / "turn.fap", tmp_path / "back.csv", bank="ict@rig")
    back = read_capture(tmp_path / "back.csv")
    assert np.abs(back.head - cap.head).max() <= ANGLE_TOL
    assert np.abs(back.eyes[:, :, :2] - cap.eyes[:, :, :2]).max() <= ANGLE_TOL and not back.eyes[:, :, 2].any()
    assert back.weights[:, IDX["mouthSmileLeft"]].min() > 0.3  # the face under the turning head is still solved


# -- the real take's round trip ---------------------------------------------------------------------------------


def test_the_round_trip_keeps_header_and_frames_and_the_mesh(round_trip, ict_rig, cut):
    ref, fap, back = round_trip
    assert back.read_text(encoding="utf-8").splitlines()[0] == ",".join(LIVELINK_HEADER) == \
        cut.read_text(encoding="utf-8").splitlines()[0]
    got = read_capture(back)
    assert got.frames == ref.frames == len(read_fap(fap).frames) == 60 and got.fps == ref.fps == 30.0
    assert got.timecodes[:3] == ("00:00:00:00.000", "00:00:00:02.000", "00:00:00:04.000")
    err = A.mesh_error(ict_rig, ref, got)
    assert err.motion > 0.1 and err.ratio <= 0.06, err.ratio  # measured 0.0196 on these rows
    assert err.weight_error[IDX["tongueOut"]] == pytest.approx(ref.weights[:, IDX["tongueOut"]].mean())
    # the eye angles come back within a FAP unit; the take's head columns are zero and stay so
    assert np.abs(got.eyes[:, :, :2] - ref.eyes[:, :, :2]).max() <= ANGLE_TOL
    assert not got.head.any() and not got.eyes[:, :, 2].any()
    # the gaze shapes follow the angles by the rule fitted on the take
    look = [IDX[n] for n in ARKIT_NAMES if n.startswith("eyeLook")]
    assert np.abs(got.weights[:, look] - ref.weights[:, look]).mean() < 0.02


def test_the_cli_encodes_a_capture_as_the_library_does(fapplay, cut, round_trip, tmp_path):
    run = fapplay("encode", cut, "--bank", "ict@rig", "-o", tmp_path / "c.fap")
    assert run.code == 0, run.err
    assert "wrote" in run.err and "60 frames at 30 fps" in run.err
    # the same stream (the header line names the file)
    assert (tmp_path / "c.fap").read_text().split("\n", 1)[1] == round_trip[1].read_text().split("\n", 1)[1]


def test_a_capture_json_plays_back_to_named_weights_json(cut, round_trip, tmp_path):
    ref, fap, back = round_trip
    result = fapstream.play(fap, tmp_path / "w.json", bank="ict@rig")
    data = json.loads((tmp_path / "w.json").read_text())
    assert data["names"] == list(ARKIT_NAMES) and len(data["frames"]) == 60
    got, csv = read_capture(tmp_path / "w.json"), read_capture(back)
    assert np.abs(got.weights - csv.weights).max() < 1e-6 and np.abs(got.eyes - csv.eyes).max() < 1e-9
    # the manifest of w.json is w.json.json, beside it: no clash with the output
    assert result.manifest_path == str(tmp_path / "w.json.json") and (tmp_path / "w.json.json").is_file()


def test_a_capture_without_eye_angles_takes_its_gaze_from_the_look_shapes(ict_rig, tmp_path):
    frames = [{"categories": [{"categoryName": "_neutral", "score": 0.0},
                              {"categoryName": "eyeLookInLeft", "score": 0.5},
                              {"categoryName": "eyeLookOutRight", "score": 0.5},
                              {"categoryName": "jawOpen", "score": 0.2 * i}]} for i in range(3)]
    path = tmp_path / "mp.json"
    path.write_text(json.dumps({"fps": 25, "frames": frames}))
    done = A.encode_capture(path, "ict@rig", tmp_path / "mp.fap")
    assert done.frames == 3 and done.fps == 25
    assert any("eyeBlinkLeft" in w for w in done.warnings)  # the shapes no frame names
    stream = read_fap(tmp_path / "mp.fap")
    # both eyes turn toward the face's right (Live Link's yaw > 0, FAPs 23 and 24 < 0), from Live Link's rest
    left, right = (0.5 - A.GAZE_REST["in"]) * A.GAZE_RAD["yaw"], (0.5 + A.GAZE_REST["in"]) * A.GAZE_RAD["yaw"]
    assert stream.frames[0].values[22] * AU_RAD == pytest.approx(-left, abs=ANGLE_TOL)
    assert stream.frames[0].values[23] * AU_RAD == pytest.approx(-right, abs=ANGLE_TOL)


# -- banks without ARKit shapes ---------------------------------------------------------------------------------


def test_a_bank_without_arkit_shapes_is_refused_in_one_line(fapplay, cut, tmp_path):
    run = fapplay("encode", cut, "--bank", "default", "-o", tmp_path / "x.fap")
    assert run.code == 2
    lines = run.err.strip().splitlines()
    assert len(lines) == 1 and "cannot take ARKit weights" in lines[0] and "ict, ict@rig, an avatar file" in lines[0]
    assert not list(tmp_path.iterdir())


def test_a_stream_on_a_bank_without_arkit_shapes_gets_the_fitted_mapping(tmp_path, caplog):
    with caplog.at_level(logging.WARNING, logger="fapstream"):
        fapstream.play(SMILE, tmp_path / "d.csv", bank="default", frames="20:30")
    assert any("fitted mapping" in r.getMessage() and "ict@rig" in r.getMessage() for r in caplog.records)
    fapstream.play(SMILE, tmp_path / "i.csv", bank="ict@rig", frames="20:30")
    a, b = read_capture(tmp_path / "d.csv"), read_capture(tmp_path / "i.csv")
    assert a.frames == 10 and a.timecodes[0] == "00:00:00:48.000"  # frame 20 at 25 fps: 0.8 s
    assert np.array_equal(a.weights, b.weights) and a.weights[:, IDX["mouthSmileLeft"]].max() > 0.2


# -- nothing written on failure ------------------------------------------------------------------------------------


def test_arkit_outputs_write_nothing_on_failure(round_trip, tmp_path, monkeypatch):
    _, fap, _ = round_trip
    with pytest.raises(ConfigError, match="one per shape.*regions=off"):
        fapstream.play(fap, tmp_path / "r.csv", bank="ict@rig", solver_options={"regions": "on"})
    with pytest.raises(ConfigError, match="rbf solver adds a displacement"):
        fapstream.play(fap, tmp_path / "r.csv", bank="ict@rig", solver="rbf")

    def broken(*args, **kwargs):
        raise OSError("disk full")

    monkeypatch.setattr(A, "solved_capture", broken)
    for name in ("w.csv", "w.json"):
        with pytest.raises(OSError, match="disk full"):
            fapstream.play(fap, tmp_path / name, bank="ict@rig")
    assert not list(tmp_path.iterdir())


@pytest.mark.slow
def test_a_take_round_trips_through_a_held_out_avatar_via_the_cli(fapplay, cut, tmp_path):
    # issue 24: encode a Live Link take on an avatar the project has never seen (FPs found on it), play the stream
    # back on it to Live Link CSV: the same header and frame count, and its own mesh within 0.06 of the motion
    from avatars import write_avatar

    avatar = write_avatar(tmp_path, "glb", seed=3).path
    fap, back = tmp_path / "c.fap", tmp_path / "back.csv"
    run = fapplay("encode", cut, "--bank", avatar, "-o", fap)
    assert run.code == 0, run.err
    run = fapplay(fap, "--bank", avatar, "-o", back)
    assert run.code == 0, run.err
    assert back.read_text(encoding="utf-8").splitlines()[0] == cut.read_text(encoding="utf-8").splitlines()[0]
    ref, got = read_capture(cut), read_capture(back)
    assert got.frames == ref.frames == 60
    err = A.mesh_error(fapstream.load_bank(str(avatar)), ref, got)
    assert err.motion > 0 and err.ratio <= 0.06, err.ratio
