"""The player end to end: every sample plays, frame counts and durations, audio, golden frames,
rotation signs, mesh export, the encode -> play round trip, and bad inputs."""

import json
import wave
from pathlib import Path

import numpy as np
import pytest

from fapstream.mpeg4 import FapFrame, write_fap
from fapstream.pipeline.play import PlayOptions, play
from fapstream.testing import assert_matches_golden, probe_media, read_video_frames

ROOT = Path(__file__).resolve().parent.parent
SAMPLES = sorted((ROOT / "samples").glob("*.fap"))
GOLDENS = ROOT / "tests" / "goldens" / "player"
SMALL = (160, 128)


@pytest.fixture(scope="module")
def bank(default_bank):
    return default_bank


def small(**kw):
    kw.setdefault("size", SMALL)
    kw.setdefault("workers", 1)
    return PlayOptions(**kw)


@pytest.mark.slow
@pytest.mark.parametrize("sample", SAMPLES, ids=lambda p: p.stem)
def test_every_sample_plays_to_mp4(sample, tmp_path, bank):
    out = tmp_path / f"{sample.stem}.mp4"
    res = play(sample, out, small(), bank=bank)
    info = probe_media(out)
    assert info.frames == res.frames > 10
    assert info.fps == pytest.approx(25.0)
    assert (info.width, info.height) == SMALL
    assert info.video_duration == pytest.approx(res.frames / 25.0, abs=1 / 25)
    manifest = json.loads((tmp_path / f"{sample.stem}.mp4.json").read_text())
    for key in ("input", "options", "seed", "solver", "versions", "gl_platform", "frames", "timings_s"):
        assert key in manifest
    assert {"fapstream", "pyrender", "PyOpenGL", "ffmpeg"} <= set(manifest["versions"])


def test_fps_resampling_and_frame_range(tmp_path, bank):
    sample = ROOT / "samples" / "smile.fap"  # 75 frames at 25 fps = 3 s
    out = tmp_path / "smile.mp4"
    play(sample, out, small(fps=10, frames=(5, 25)), bank=bank)
    info = probe_media(out)
    assert info.frames == 20
    assert info.fps == pytest.approx(10.0)


def _tone(path, seconds, rate=16000):
    t = np.arange(int(seconds * rate)) / rate
    data = (0.2 * np.sin(2 * np.pi * 440 * t) * 32767).astype(np.int16)
    with wave.open(str(path), "wb") as w:
        w.setnchannels(1)
        w.setsampwidth(2)
        w.setframerate(rate)
        w.writeframes(data.tobytes())


@pytest.mark.slow
@pytest.mark.parametrize("audio_seconds", [1.0, 9.0])
def test_audio_is_padded_or_trimmed_to_the_video(tmp_path, bank, audio_seconds):
    wav = tmp_path / "tone.wav"
    _tone(wav, audio_seconds)
    out = tmp_path / "speech.mp4"
    res = play(ROOT / "samples" / "speech.fap", out, small(audio=str(wav)), bank=bank)
    info = probe_media(out)
    assert info.audio_duration == pytest.approx(res.frames / 25.0, abs=1 / 25)
    assert info.video_duration == pytest.approx(res.frames / 25.0, abs=1 / 25)


GOLDEN_FRAMES = (0, 10, 40)


@pytest.mark.parametrize("frame", GOLDEN_FRAMES)
def test_golden_frames_of_a_short_sample(tmp_path, bank, frame, update_goldens):
    out = tmp_path / "f.png"
    play(ROOT / "samples" / "smile.fap", out, small(frames=(frame, frame + 1)), bank=bank)
    from PIL import Image

    img = np.asarray(Image.open(out).convert("RGB"))
    assert_matches_golden(img, GOLDENS / f"smile_{frame:04d}.png", update=update_goldens,
                          failure_dir=ROOT / "tests" / "_failures")


def _positions(bank, values, frames=1, tmp=None, **kw):
    """Exported meshes of a stream whose frames all carry ``values``."""
    fap = tmp / "rot.fap"
    write_fap(fap, [FapFrame.from_values(i, values) for i in range(frames)], 25)
    npz = tmp / "rot.npz"
    play(fap, None, PlayOptions(video=False, export_meshes=str(npz), **kw), bank=bank)
    with np.load(npz) as z:
        return z["positions"][-1].astype(float)


@pytest.mark.parametrize("fap, axis, sign, fp", [
    (49, 0, +1, "9.3"),   # head_yaw > 0: the nose tip moves toward the face's own left (+x)
    (48, 1, -1, "9.3"),   # head_pitch > 0: the head tilts down, the nose tip goes down
    (50, 0, -1, "11.4"),  # head_roll > 0: the top of the head tips toward the face's right (-x)
    (23, 0, +1, "3.5"),   # yaw_l_eyeball > 0: the left pupil looks toward +x
    (24, 0, +1, "3.6"),   # yaw_r_eyeball > 0: the right pupil looks toward +x too
    (25, 1, -1, "3.5"),   # pitch_l_eyeball > 0: the left pupil looks down
    (26, 1, -1, "3.6"),   # pitch_r_eyeball > 0: the right pupil looks down
])
def test_rotation_signs_follow_the_fap_table(tmp_path, bank, fap, axis, sign, fp):
    from fapstream.mpeg4.faps import fap as fap_row

    f = fap_row(fap)
    assert (np.array(f.direction)[axis] > 0) == (sign > 0)  # the test's expectation is the table's
    pos = _positions(bank, {fap: 20000}, tmp=tmp_path)  # 0.2 rad
    v = bank.fp_vertex[bank.fp_index(fp)]
    moved = pos[v] - bank.neutral[v]
    assert sign * moved[axis] > 0.2 * np.linalg.norm(moved) > 0
    if fap in (23, 25):
        other = bank.fp_vertex[bank.fp_index("3.6")]
        assert np.allclose(pos[other], bank.neutral[other], atol=1e-5)  # only the left eye turns


def test_head_rotation_is_rigid_about_the_pivot(tmp_path, bank):
    pos = _positions(bank, {49: 30000}, tmp=tmp_path)
    skull = [bank.fp_vertex[bank.fp_index(p)] for p in ("11.4", "9.3", "3.7", "3.12")]
    d0 = np.linalg.norm(bank.neutral[skull[0]] - bank.neutral[skull[1:]], axis=1)
    d1 = np.linalg.norm(pos[skull[0]] - pos[skull[1:]], axis=1)
    assert np.allclose(d0, d1, atol=1e-4)
    radius = np.linalg.norm(bank.neutral[skull[0]] - bank.pivot)
    assert np.linalg.norm(pos[skull[0]] - bank.pivot) == pytest.approx(radius, abs=1e-4)


def test_mesh_export_npz_and_obj(tmp_path, bank):
    npz = tmp_path / "m.npz"
    play(ROOT / "samples" / "smile.fap", None, PlayOptions(video=False, export_meshes=str(npz), frames=(0, 5)),
         bank=bank)
    with np.load(npz) as z:
        assert z["positions"].shape == (5, bank.V, 3)
        assert z["positions"].dtype == np.float32
        assert np.array_equal(z["faces"], bank.faces)
        assert float(z["fps"]) == 25.0
    pattern = tmp_path / "objs" / "m_%03d.obj"
    pattern.parent.mkdir()
    res = play(ROOT / "samples" / "smile.fap", tmp_path / "v.mp4",
               small(export_meshes=str(pattern), frames=(10, 13)), bank=bank)
    names = sorted(p.name for p in pattern.parent.iterdir())
    assert names == ["m_000.obj", "m_001.obj", "m_002.obj"]
    v_lines = [line for line in (pattern.parent / "m_001.obj").read_text().splitlines() if line.startswith("v ")]
    assert len(v_lines) == bank.V
    assert res.frames == 3


@pytest.mark.slow
def test_encode_then_play_reproduces_the_sequence(tmp_path, bank, fapplay):
    meshes = tmp_path / "orig.npz"
    play(ROOT / "samples" / "blink_turn.fap", None, PlayOptions(video=False, export_meshes=str(meshes)), bank=bank)
    fap = tmp_path / "enc.fap"
    assert fapplay("encode", meshes, "--bank", "default", "-o", fap, "-q").code == 0
    again = tmp_path / "again.npz"
    play(fap, None, PlayOptions(video=False, export_meshes=str(again)), bank=bank)
    with np.load(meshes) as a, np.load(again) as b:
        pa, pb = a["positions"], b["positions"]
    assert pa.shape == pb.shape
    err = np.linalg.norm(pa - pb, axis=2)[:, bank.skin_vertices].mean()
    motion = np.linalg.norm(pa - bank.neutral, axis=2)[:, bank.skin_vertices].mean()
    assert err < 0.05 * motion, (err, motion)


@pytest.mark.parametrize("case", ["missing", "corrupt", "bank", "size", "folder", "audio"])
def test_bad_inputs_give_one_line_errors_and_no_output(tmp_path, case, fapplay):
    good = str(ROOT / "samples" / "smile.fap")
    out = tmp_path / "clip.mp4"
    args = [good, "-o", str(out), "--size", "160x128"]
    expect = ""
    if case == "missing":
        args[0], expect = str(tmp_path / "nope.fap"), "no such .fap file"
    elif case == "corrupt":
        bad = tmp_path / "bad.fap"
        bad.write_text("2.1 x 25 2\n" + "1 " * 68 + "\n0 1 2\n")
        args[0], expect = str(bad), "bad.fap:3"
    elif case == "bank":
        args += ["--bank", "nosuchbank"]
        expect = "bank 'nosuchbank'"
    elif case == "size":
        args[-1], expect = "161x128", "multiples of 16"
    elif case == "folder":
        out = tmp_path / "no" / "such" / "dir" / "clip.mp4"
        args[2], expect = str(out), "does not exist"
    elif case == "audio":
        junk = tmp_path / "speech.wav"
        junk.write_bytes(b"this is not audio at all" * 50)
        args += ["--audio", str(junk)]
        expect = "speech.wav"
    r = fapplay(*args, cwd=tmp_path)
    assert r.code != 0
    lines = [line for line in r.err.strip().splitlines() if line]
    assert len(lines) == 1, r.err
    assert lines[0].startswith("fapplay: error: "), r.err
    assert expect in lines[0], lines[0]
    assert not out.exists()
    if out.parent.exists():
        assert not any(p.name.endswith((".mp4", ".json")) for p in out.parent.iterdir())


def test_help_lists_the_play_flags_and_examples(fapplay):
    r = fapplay("--help")
    assert r.code == 0
    for flag in ("--bank", "--solver", "--seed", "--size", "--fps", "--frames", "--audio", "--gl", "--camera",
                 "--masked", "--workers", "--config", "--export-meshes", "--no-video", "--quiet", "examples:"):
        assert flag in r.out, flag


def test_cli_plays_with_a_config_file_and_flags_override(tmp_path, fapplay):
    cfg = tmp_path / "c.yaml"
    cfg.write_text("size: 320x240\nfps: 5\nsolver: nnls\nframes: '0:4'\n")
    out = tmp_path / "c.mp4"
    r = fapplay(ROOT / "samples" / "smile.fap", "-o", out, "--config", cfg, "--size", "160x128", "-q")
    assert r.code == 0, r.err
    info = probe_media(out)
    assert (info.width, info.height) == SMALL
    assert info.frames == 4
    assert info.fps == pytest.approx(5)
    m = json.loads(Path(str(out) + ".json").read_text())
    assert m["solver"] == "nnls"


def test_png_sequence_and_gif(tmp_path, bank):
    seq = tmp_path / "seq" / "f_%04d.png"
    seq.parent.mkdir()
    play(ROOT / "samples" / "visemes.fap", seq, small(frames=(0, 3)), bank=bank)
    assert sorted(p.name for p in seq.parent.glob("*.png")) == ["f_0000.png", "f_0001.png", "f_0002.png"]
    gif = tmp_path / "v.gif"
    play(ROOT / "samples" / "visemes.fap", gif, small(frames=(0, 6)), bank=bank)
    assert len(read_video_frames(gif)) == 6


def test_png_of_a_clip_is_a_contact_sheet(tmp_path, bank):
    out = tmp_path / "sheet.png"
    play(ROOT / "samples" / "surprise.fap", out, small(), bank=bank)
    from PIL import Image

    img = Image.open(out)
    assert img.size == (4 * SMALL[0], 3 * (SMALL[1] + 18))  # 12 frames, 4 a row, a label under each
    one = tmp_path / "one.png"
    play(ROOT / "samples" / "surprise.fap", one, small(frames=(30, 31)), bank=bank)
    assert Image.open(one).size == SMALL  # a single frame stays a plain picture
