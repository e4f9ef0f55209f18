"""Hostile outputs and numbers: targets that are folders, manifests that cannot be written, leftovers of killed
runs, out-of-range numbers from flags, YAML and Python, and the CLI's last-resort handler."""

import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from fapstream.cli import INTERNAL_ERROR, main
from fapstream.errors import ConfigError, FapstreamError
from fapstream.pipeline.options import PlayOptions
from fapstream.util.atomic import atomic_path, remove_leftovers, run_folder, temp_path_for

ROOT = Path(__file__).resolve().parent.parent
SMILE = str(ROOT / "samples" / "smile.fap")
SMALL = ["--size", "160x128", "--frames", "0:3", "-q"]


def _cli(args, cwd):
    return subprocess.run([sys.executable, "-m", "fapstream", *args], capture_output=True, text=True, cwd=cwd)


def _one_error_line(r, expect):
    lines = [ln for ln in r.stderr.strip().splitlines() if ln]
    assert r.returncode == 2, r.stderr
    assert len(lines) == 1, r.stderr
    assert lines[0].startswith("fapplay: error: "), r.stderr
    assert expect in lines[0], lines[0]


@pytest.mark.parametrize("case", ["output", "manifest", "export", "bank-build", "encode"])
def test_targets_that_are_folders_fail_before_any_work_and_leave_nothing(tmp_path, case):
    out = tmp_path / "clip.mp4"
    if case == "output":
        out.mkdir()
        args, expect = [SMILE, "-o", str(out), *SMALL], "clip.mp4: is a folder"
    elif case == "manifest":
        (tmp_path / "clip.mp4.json").mkdir()
        args, expect = [SMILE, "-o", str(out), *SMALL], "clip.mp4.json: is a folder"
    elif case == "export":
        (tmp_path / "m.npz").mkdir()
        args, expect = [SMILE, "--no-video", "--export-meshes", str(tmp_path / "m.npz"), *SMALL], "m.npz: is a folder"
    elif case == "bank-build":
        (tmp_path / "b.npz").mkdir()
        args, expect = ["bank", "build", "--rig", f"dir:{ROOT / 'tests' / 'data' / 'tinyrig'}", "-o",
                        str(tmp_path / "b.npz"), "-q"], "b.npz: is a folder"
    else:
        (tmp_path / "a.fap").mkdir()
        args, expect = ["encode", str(tmp_path / "x.npz"), "-o", str(tmp_path / "a.fap"), "-q"], ""
    r = _cli(args, tmp_path)
    if case == "encode":
        assert r.returncode == 2, r.stderr
        assert "fapplay: error: " in r.stderr, r.stderr
        assert "Traceback" not in r.stderr, r.stderr
    else:
        _one_error_line(r, expect)
    assert not out.is_file()
    assert not [p for p in tmp_path.iterdir() if ".part-" in p.name], list(tmp_path.iterdir())


def test_a_failed_rename_leaves_no_temporary(tmp_path):
    target = tmp_path / "t.bin"
    with pytest.raises(FapstreamError, match="t.bin: cannot replace it"):
        with atomic_path(target) as tmp:
            Path(tmp).write_bytes(b"data")
            target.mkdir()  # appears while writing: the rename fails
    assert list(tmp_path.iterdir()) == [target]


def test_leftovers_of_killed_runs_are_removed_by_the_next_write_of_the_same_output(tmp_path):
    target = tmp_path / "clip.mp4"
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    pid = int(dead.stdout)
    stale = tmp_path / f".clip.part-{pid}-abcdef.mp4"
    stale_dir = tmp_path / f".clip.part-{pid}-fedcba"
    mine = Path(temp_path_for(target))
    other = tmp_path / f".other.part-{pid}-abcdef.mp4"
    for p in (stale, mine, other):
        p.write_bytes(b"x")
    stale_dir.mkdir()
    removed = remove_leftovers(target)
    assert sorted(removed) == sorted([str(stale), str(stale_dir)])
    assert mine.exists()
    assert other.exists()  # a live process's temporary, and another output's, stay


def test_run_folders_of_dead_processes_are_removed(tmp_path, monkeypatch):
    import tempfile

    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    dead = int(subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True,
                              text=True).stdout)
    old = tmp_path / f"fapstream-{dead}-play-xyz"
    old.mkdir()
    (old / "records.bin").write_bytes(b"x")
    new = run_folder("play")
    assert not old.exists()
    assert os.path.isdir(new)
    assert f"fapstream-{os.getpid()}-play-" in new


KILL_SOLVE = """
import os, sys, time
from fapstream.pipeline import frames
original = frames.solve_into
def slow(*a, **k):
    print("solving", flush=True)
    time.sleep(60)
frames.solve_into = slow
from fapstream.pipeline import prepare
prepare.solve_into = slow
from fapstream.pipeline.play import PlayOptions, play
play({fap!r}, {out!r}, PlayOptions(size=(160, 128), workers=1))
"""


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGKILL])
def test_a_kill_during_the_solve_leaves_no_run_folder_behind(tmp_path, sig):
    env = {**os.environ, "TMPDIR": str(tmp_path / "tmp")}
    (tmp_path / "tmp").mkdir()
    script = tmp_path / "p.py"
    script.write_text(textwrap.dedent(KILL_SOLVE.format(fap=SMILE, out=str(tmp_path / "c.mp4"))))
    proc = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=env)
    assert proc.stdout.readline().strip() == "solving", proc.stderr.read()
    proc.send_signal(sig)
    proc.wait(timeout=30)
    left = list((tmp_path / "tmp").iterdir())
    if sig == signal.SIGTERM:
        assert left == []
    else:  # SIGKILL cannot be caught: the next run removes it
        assert len(left) == 1
        subprocess.run([sys.executable, "-c", "from fapstream.util.atomic import run_folder; run_folder('x')"],
                       env=env, check=True)
        assert [p.name.split("-")[1] for p in (tmp_path / "tmp").iterdir()] != [str(proc.pid)]


@pytest.mark.parametrize("flag, value, expect", [
    ("--size", "1048576x16", "--size: expected WxH of at most 8192x8192"),
    ("--fps", "inf", "--fps: expected a number in 0.001..1000"),
    ("--fps", "1e308", "--fps: expected a number in 0.001..1000"),
    ("--camera", "yaw=.nan", "--camera: camera.yaw: expected a number"),
    ("--camera", "pitch=120", "--camera: camera.pitch: expected -89..89"),
    ("--workers", "100000", "--workers: expected a whole number in 1..64"),
    ("--seed", "-1", "--seed: expected a whole number >= 0"),
    ("--crf", "99", "--crf: expected a whole number in 0..51"),
])
def test_out_of_range_numbers_give_one_line_naming_the_flag(tmp_path, flag, value, expect, capsys):
    assert main([SMILE, "-o", str(tmp_path / "c.mp4"), flag, value, "-q"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert expect in err[0], err
    assert not (tmp_path / "c.mp4").exists()


def test_the_same_limits_hold_in_yaml_and_from_python(tmp_path):
    from fapstream.pipeline.config import load_config

    cfg = tmp_path / "c.yaml"
    cfg.write_text("fps: .inf\n")
    with pytest.raises(ConfigError, match=r"c\.yaml:1: fps: expected a number in 0.001..1000"):
        load_config(str(cfg))
    with pytest.raises(ConfigError, match="^size: expected WxH of at most"):
        PlayOptions(size=(16384, 16)).check()


def test_an_unexpected_exception_is_one_line_with_exit_code_70(tmp_path, monkeypatch, capsys):
    import fapstream.pipeline.play as play_module

    def boom(*a, **k):
        raise ZeroDivisionError("a bug\nover two lines")

    monkeypatch.setattr(play_module, "prepare_checked", boom)
    assert main([SMILE, "-o", str(tmp_path / "c.mp4"), "-q"]) == INTERNAL_ERROR
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["fapplay: internal error: ZeroDivisionError: a bug / over two lines; run with --verbose for the "
                   "traceback"]


def test_a_png_sequence_replaces_its_whole_set_of_frames(tmp_path):
    import numpy as np

    from fapstream.render.writers import PngSequenceWriter

    seq = tmp_path / "f_%04d.png"
    (tmp_path / "keep.png").write_bytes(b"x")  # not part of the sequence
    for n in (5, 3):
        with PngSequenceWriter(str(seq), 25, (16, 16)) as w:
            for _ in range(n):
                w.append(np.zeros((16, 16, 3), np.uint8))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["f_0000.png", "f_0001.png", "f_0002.png", "keep.png"]


def test_a_killed_png_sequence_leaves_a_named_folder_the_next_run_removes(tmp_path):
    import numpy as np

    from fapstream.render.writers import PngSequenceWriter

    dead = int(subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True,
                              text=True).stdout)
    left = tmp_path / f".f_%04d.part-{dead}-abcdef"
    left.mkdir()
    (left / "f_0000.png").write_bytes(b"x")
    with PngSequenceWriter(str(tmp_path / "f_%04d.png"), 25, (16, 16)) as w:
        w.append(np.zeros((16, 16, 3), np.uint8))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["f_0000.png"]


def test_bank_preview_checks_its_output_before_rendering(tmp_path, capsys, monkeypatch):
    import fapstream.bank.preview as preview

    (tmp_path / "sheet.png").mkdir()
    monkeypatch.setattr(preview, "contact_sheet", lambda *a, **k: pytest.fail("rendered before the check"))
    assert main(["bank", "preview", "default", "-o", str(tmp_path / "sheet.png"), "-q"]) == 2
    assert "sheet.png: is a folder" in capsys.readouterr().err


@pytest.mark.parametrize("option, expect", [
    ("generations=abc", "generations: expected a whole number in 1..10000, got 'abc'"),
    ("generations=-5", "generations: expected a whole number in 1..10000, got -5"),
    ("generations=100000000", "generations: expected a whole number in 1..10000"),
    ("warm=bogus", "warm: expected one of elite, none, population, got 'bogus'"),
    ("nope=1", "unknown option 'nope'"),
])
def test_solver_options_are_checked_by_the_solvers_declarations(tmp_path, capsys, option, expect):
    assert main([SMILE, "-o", str(tmp_path / "c.mp4"), "--solver-option", option, "-q"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert "solver ga: " in err[0], err
    assert expect in err[0], err
    from fapstream.pipeline.config import load_batch

    b = tmp_path / "b.yaml"
    b.write_text(f"jobs:\n  - input: {SMILE}\n    output: o.mp4\n    solver: ga-paper\n"
                 f"    solver_options: {{warm: elite}}\n")
    with pytest.raises(ConfigError, match=r"b\.yaml:2: jobs\[0\]: solver_options: solver ga-paper: warm: expected one"):
        load_batch(str(b))
