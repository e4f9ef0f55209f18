"""fapplay check and its pytest API: golden frames of .fap renders pass when unchanged, fail (with difference
images) when the rig or camera changes, and match the player's own output frames exactly."""

import json
import os
import re
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from fapstream.cli import main
from fapstream.errors import ConfigError
from fapstream.pipeline.goldens import default_frames, frame_file, parse_frame_list
from fapstream.pipeline.play import PlayOptions, play
from fapstream.testing import assert_fap_matches_golden, check_fap_frames, load_png

ROOT = Path(__file__).resolve().parent.parent
SMILE = str(ROOT / "samples" / "smile.fap")
TINYRIG = ROOT / "tests" / "data" / "tinyrig"
SMALL = ["--size", "160x128", "--range", "0:10"]  # frames 0..9 of smile, small pictures: quick
# how the library's messages point at updating the goldens (it names no flag since issue 21: "the update option")
UPDATE_HINT = re.compile(r"--update|the update option")


@pytest.fixture(scope="module")
def goldens(tmp_path_factory):
    """Goldens of smile.fap frames 0, 4, 9 at 160x128 (made once for the module: main() itself, as the fapplay
    fixture is per test)."""
    d = tmp_path_factory.mktemp("golden") / "smile"
    assert main(["check", SMILE, "--golden", str(d), "--update", "-q", *SMALL]) == 0
    return d


def test_update_writes_goldens_and_their_options(goldens):
    assert sorted(p.name for p in goldens.iterdir()) == ["frame_0000.png", "frame_0004.png", "frame_0009.png",
                                                         "golden.json"]
    info = json.loads((goldens / "golden.json").read_text())
    assert info["frames"] == [0, 4, 9]
    assert info["input"] == "smile.fap"
    assert info["options"]["size"] == [160, 128]
    assert info["options"]["bank"] == "default"
    assert info["options"]["frames"] == [0, 10]
    assert len(info["input_sha256"]) == 64
    assert load_png(goldens / "frame_0004.png").shape == (128, 160, 3)


def test_check_passes_on_unchanged_goldens(goldens, fapplay):
    code, out, err = fapplay("check", SMILE, "--golden", str(goldens), *SMALL)
    assert code == 0, err
    lines = out.strip().splitlines()
    assert len(lines) == 3
    assert all(": pass" in ln for ln in lines)  # one line per frame
    assert "note:" not in out
    assert "3 frame(s) match" in err


def test_golden_frames_are_the_players_own_frames(goldens, tmp_path):
    play(SMILE, tmp_path / "f_%04d.png", PlayOptions(size=(160, 128), frames=(0, 10)))
    for f in (0, 4, 9):
        np.testing.assert_array_equal(load_png(tmp_path / f"f_{f:04d}.png"), load_png(goldens / frame_file(f)))


def test_check_fails_on_another_camera_with_difference_images(goldens, tmp_path, fapplay):
    fails = tmp_path / "fails"
    code, out, err = fapplay("check", SMILE, "--golden", str(goldens), *SMALL, "--camera", "yaw=30",
                         "--failures", str(fails))
    assert code == 1
    frame_lines = [ln for ln in out.splitlines() if ln.startswith("frame")]
    assert len(frame_lines) == 3
    assert all(": FAIL" in ln for ln in frame_lines)
    assert "camera {} -> {'yaw_deg': 30.0}" in out  # says which option differs from the goldens'
    assert "check failed: 3 of 3 frame(s) differ" in err
    for f in (0, 4, 9):
        for kind in ("actual", "expected", "diff"):
            assert (fails / f"frame_{f:04d}-{kind}.png").is_file()
    np.testing.assert_array_equal(load_png(fails / "frame_0004-expected.png"), load_png(goldens / "frame_0004.png"))
    assert not (load_png(fails / "frame_0004-actual.png") == load_png(goldens / "frame_0004.png")).all()


def test_check_fails_on_another_rig(goldens, fapplay):
    bank = f"dir:{TINYRIG}"
    code, out, err = fapplay("check", SMILE, "--golden", str(goldens), *SMALL, "--bank", bank, "--frames", "4")
    assert code == 1
    assert out.splitlines()[0].startswith("frame    4: FAIL")
    assert f"bank 'default' -> '{bank}'" in out
    assert "the bank differs" in out
    assert (goldens / "_failures" / "frame_0004-diff.png").is_file()  # the default place: DIR/_failures
    code, out, err = fapplay("check", SMILE, "--golden", str(goldens), *SMALL, "--frames", "4")
    assert code == 0
    assert not (goldens / "_failures" / "frame_0004-diff.png").exists()  # stale images go


def test_check_errors_are_one_line_and_exit_2(goldens, tmp_path, fapplay):
    cases = [
        (["--frames", "500"], "frames: 500 outside the output frames 0-9"),
        (["--frames", "a,b"], "--frames: expected frame numbers"),
        (["--tolerance", "pixels=3"], "--tolerance: unknown tolerance key 'pixels'"),
        (["--tolerance", "mean=x"], "--tolerance: tolerance mean: expected a number"),
    ]
    for extra, message in cases:
        code, out, err = fapplay("check", SMILE, "--golden", str(goldens), *SMALL, *extra)
        assert code == 2, (extra, err)
        assert message in err, (extra, err)
        assert len(err.strip().splitlines()) == 1, (extra, err)
    code, out, err = fapplay("check", SMILE, "--golden", str(tmp_path / "none"), *SMALL)
    assert code == 2, err
    assert "no such golden folder" in err
    assert UPDATE_HINT.search(err), err  # says how to make them


def test_a_missing_golden_frame_fails(goldens, fapplay):
    code, out, err = fapplay("check", SMILE, "--golden", str(goldens), *SMALL, "--frames", "0,3")
    assert code == 1
    assert "frame    0: pass" in out
    assert "frame    3: missing" in out
    assert UPDATE_HINT.search(out), out


def test_tolerance_decides(goldens, fapplay):
    # a small turn of the camera: the default tolerance fails it, a loose one lets it through
    code, out, _ = fapplay("check", SMILE, "--golden", str(goldens), *SMALL, "--frames", "9", "--camera", "yaw=3")
    assert code == 1
    assert "camera {} -> {'yaw_deg': 3.0}" in out
    code, out, _ = fapplay("check", SMILE, "--golden", str(goldens), *SMALL, "--frames", "9", "--camera", "yaw=3",
                       "--tolerance", "pixel=255,fraction=1,mean=255", "--json")
    assert code == 0
    data = json.loads(out)
    assert data["status"] == "pass"
    assert data["frames"] == [9]
    assert data["results"][0]["max_abs_diff"] > 0


def test_python_api(goldens, tmp_path):
    res = check_fap_frames(SMILE, goldens, size="160x128", frames=[0, 9], options=PlayOptions(frames=(0, 10)))
    assert res.passed
    assert [f.frame for f in res.frames] == [0, 9]
    assert all(f.status == "pass" for f in res.frames)
    assert res.frames[0].comparison.max_abs_diff == 0

    with pytest.raises(AssertionError, match=r"1 of 1 frame\(s\) differ") as info:
        assert_fap_matches_golden(SMILE, goldens, frames=[4], options=PlayOptions(frames=(0, 10)), size="160x128",
                                  camera={"yaw": -20}, failure_dir=tmp_path / "f")
    assert "frame    4: FAIL" in str(info.value)
    assert (tmp_path / "f" / "frame_0004-diff.png").is_file()

    fresh = tmp_path / "fresh"
    res = assert_fap_matches_golden(SMILE, fresh, update=True, size="160x128", frames=[2],
                                    options=PlayOptions(frames=(0, 10)))
    assert res.updated
    assert (fresh / "frame_0002.png").is_file()
    with pytest.raises(ConfigError, match="play options: size: expected WxH"):
        check_fap_frames(SMILE, goldens, size="100x100")


def test_frame_lists():
    assert parse_frame_list("0,10,20") == [0, 10, 20]
    assert parse_frame_list("3:6") == [3, 4, 5]
    assert parse_frame_list([9, 1, 1]) == [1, 9]
    assert default_frames(0, 75) == [0, 37, 74]
    assert default_frames(0, 1) == [0]
    with pytest.raises(ConfigError):
        parse_frame_list("-1")


@pytest.mark.slow
def test_pytest_plugin_for_rig_authors(tmp_path):
    # a rig author's suite: `pytest -p fapstream.pytest_plugin --update-goldens` once, then plain pytest
    test = tmp_path / "test_rig.py"
    test.write_text(textwrap.dedent(f"""
        import pytest

        def test_smile(fap_golden):
            fap_golden({SMILE!r}, "goldens/smile", size="160x128", frames=[4], camera={{"yaw": 10}})

        def test_a_turned_camera_is_caught(fap_golden, request):
            if request.config.getoption("--update-goldens"):
                pytest.skip("checks only")
            with pytest.raises(AssertionError, match="frame    4: FAIL"):
                fap_golden({SMILE!r}, "goldens/smile", size="160x128", frames=[4], camera={{"yaw": 40}})
    """))
    env = {**os.environ, "PYTHONDONTWRITEBYTECODE": "1"}
    cmd = [sys.executable, "-m", "pytest", "-q", "-p", "fapstream.pytest_plugin", "-p", "no:cacheprovider",
           str(test)]
    first = subprocess.run(cmd + ["--update-goldens"], cwd=tmp_path, capture_output=True, text=True, env=env)
    assert first.returncode == 0, first.stdout + first.stderr
    assert (tmp_path / "goldens" / "smile" / "frame_0004.png").is_file()
    again = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True, env=env)
    assert again.returncode == 0, again.stdout + again.stderr
    assert "2 passed" in again.stdout, again.stdout + again.stderr
