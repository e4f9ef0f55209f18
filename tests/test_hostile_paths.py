"""An output that destroys an input: every command resolves its outputs (side files included: a ``.gltf``'s
``.bin``, the manifest, exported meshes, a sequence's frames) to real paths before any work and refuses, with
one line naming both roles (exit 2), an output that is an input or another output, by the same name, a
symlink, ``dir/../name`` or a hard link. Each case is generated in a fresh folder; afterwards the inputs are
byte-identical and the folder holds no new file. :func:`fapstream.util.paths.check_distinct` itself is tested
first; one CLI case runs in a child under resource limits (tests/limits.py), as the other hostile tests do."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import limits
import pytest

from fapstream.errors import ConfigError
from fapstream.util.paths import Numbered, check_distinct

ROOT = Path(__file__).resolve().parent.parent
SMILE = ROOT / "samples" / "smile.fap"
SMALL = ["--size", "160x128", "--frames", "0:2", "-q"]


# -- check_distinct -----------------------------------------------------------------------------------------


def _files(tmp_path):
    src = tmp_path / "in.fap"
    src.write_text("data")
    return src


def test_distinct_paths_pass_and_none_entries_are_skipped(tmp_path):
    src = _files(tmp_path)
    check_distinct({"stream": src, "audio": None, "config": ""}, {"output": tmp_path / "a.mp4",
                                                                   "manifest": tmp_path / "a.mp4.json",
                                                                   "export_meshes": None})
    check_distinct({"stream": src, "audio": src}, {"output": tmp_path / "a.mp4"})  # two roles may read one file


@pytest.mark.parametrize("how", ["name", "relative", "symlink", "dotdot", "hardlink"])
def test_an_output_that_is_an_input_is_refused_naming_both_roles(tmp_path, monkeypatch, how):
    src = _files(tmp_path)
    (tmp_path / "sub").mkdir()
    if how == "name":
        out = str(src)
    elif how == "relative":
        monkeypatch.chdir(tmp_path)
        out = "in.fap"
    elif how == "symlink":
        out = tmp_path / "sub" / "link.mp4"
        out.symlink_to(src)
    elif how == "dotdot":
        out = f"{tmp_path}/sub/../in.fap"
    else:
        out = tmp_path / "hard.mp4"
        os.link(src, out)
    with pytest.raises(ConfigError, match=r"^output .*: is the stream file this run reads \(.*in\.fap\); expected a "
                                          r"different path, so the stream file is not overwritten$"):
        check_distinct({"stream": src}, {"output": out})


def test_two_outputs_that_are_one_file_are_refused_existing_or_not(tmp_path):
    out = tmp_path / "clip.png"
    link = tmp_path / "m.npz"
    link.symlink_to(out)  # dangling: the output does not exist yet
    with pytest.raises(ConfigError, match=r"^export_meshes .*m\.npz: is also the output \(.*clip\.png\); expected a "
                                          "different path for each output$"):
        check_distinct({}, {"output": out, "export_meshes": link})
    out.write_bytes(b"old")
    with pytest.raises(ConfigError, match="is also the output"):
        check_distinct({}, {"output": out, "export_meshes": link})


def test_a_numbered_set_clashes_with_the_names_it_writes_or_removes(tmp_path):
    frames = tmp_path / "frames"
    frames.mkdir()
    src = frames / "f_0007.png"
    src.write_text("an input someone named like a frame")
    pattern = str(frames / "f_%04d.png")
    # a set that replaces its whole set removes f_0007.png even when it writes fewer frames
    with pytest.raises(ConfigError, match=r"^output .*f_%04d\.png \(frame f_0007\.png\): is the stream file"):
        check_distinct({"stream": src}, {"output": Numbered(pattern)})
    # a counted set writes 0..count-1 only
    check_distinct({"stream": src}, {"output": Numbered(pattern, 7)})
    with pytest.raises(ConfigError, match=r"\(frame f_0007\.png\): is the stream file"):
        check_distinct({"stream": src}, {"output": Numbered(pattern, 8)})
    check_distinct({"stream": src}, {"output": Numbered(str(frames / "f_%03d.png"), 100)})  # f_007.png, not f_0007
    check_distinct({"stream": src}, {"output": Numbered(str(frames / "g_%04d.png"))})


def test_a_numbered_set_finds_links_and_linked_folders(tmp_path):
    src = _files(tmp_path)
    frames = tmp_path / "frames"
    frames.mkdir()
    os.link(src, frames / "f_0001.png")  # an existing frame that is the input by a hard link
    with pytest.raises(ConfigError, match=r"\(frame f_0001\.png\): is the stream file this run reads"):
        check_distinct({"stream": src}, {"output": Numbered(str(frames / "f_%04d.png"), 2)})
    take = tmp_path / "take_1.fap"
    take.write_text("data")
    alias = tmp_path / "alias"
    alias.symlink_to(tmp_path)  # the input's folder under another name
    with pytest.raises(ConfigError, match=r"\(frame take_1\.fap\): is the stream file this run reads"):
        check_distinct({"stream": take}, {"output": Numbered(str(alias / "take_%d.fap"), 2), "other": None})
    with pytest.raises(ConfigError, match="is also the output"):
        check_distinct({}, {"output": Numbered(str(frames / "f_%04d.png")),
                            "export_meshes": Numbered(str(alias / "frames" / "f_%04d.png"), 3)})
    with pytest.raises(ConfigError, match="one %d or %0Nd field"):
        Numbered(str(tmp_path / "plain.png"))


# -- every command ------------------------------------------------------------------------------------------


def _stream(path: Path) -> str:
    shutil.copyfile(SMILE, path)
    return str(path)


def _case(tmp_path: Path, name: str):
    """(argv, the inputs to keep, the roles the error names) of one generated case."""
    t = tmp_path
    if name == "audio same name":
        (t / "song.mp4").write_bytes(b"\0\1 a recording\n" * 64)
        return [_stream(t / "in.fap"), "-o", t / "song.mp4", "--audio", t / "song.mp4", *SMALL], \
            ["song.mp4", "in.fap"], ("output", "audio")
    if name == "stream by symlink":
        _stream(t / "in.fap")
        (t / "link.gif").symlink_to(t / "in.fap")
        return [t / "in.fap", "-o", t / "link.gif", *SMALL], ["in.fap"], ("output", "stream")
    if name == "bank by dotdot":
        (t / "b.npz").write_bytes(b"PK a bank")
        (t / "sub").mkdir()
        return [_stream(t / "in.fap"), "--no-video", "--bank", t / "b.npz", "--export-meshes",
                f"{t}/sub/../b.npz", *SMALL], ["b.npz", "in.fap"], ("export_meshes", "bank")
    if name == "stream by hard link":
        _stream(t / "in.fap")
        os.link(t / "in.fap", t / "still.png")
        return [t / "in.fap", "-o", t / "still.png", *SMALL], ["in.fap"], ("output", "stream")
    if name == "gltf buffer":
        return [_stream(t / "clip.bin"), "-o", t / "clip.gltf", *SMALL], ["clip.bin"], ("output buffer", "stream")
    if name == "manifest":
        (t / "clip.mp4.json").write_text("size: 160x128\n")
        return [_stream(t / "in.fap"), "-o", t / "clip.mp4", "--config", t / "clip.mp4.json", *SMALL], \
            ["clip.mp4.json", "in.fap"], ("manifest", "config")
    if name == "export onto output":
        (t / "m.npz").symlink_to(t / "clip.png")
        return [_stream(t / "in.fap"), "-o", t / "clip.png", "--export-meshes", t / "m.npz", *SMALL], ["in.fap"], \
            ("export_meshes", "output")
    if name == "obj export frame":
        return [_stream(t / "in_0001.obj"), "--no-video", "--export-meshes", t / "in_%04d.obj", *SMALL], \
            ["in_0001.obj"], ("export_meshes", "stream")
    if name == "png sequence frame":
        return [_stream(t / "f_0042.png"), "-o", t / "f_%04d.png", *SMALL], ["f_0042.png"], ("output", "stream")
    if name == "encode onto meshes":
        (t / "m.npz").write_bytes(b"PK meshes")
        return ["encode", t / "m.npz", "-o", t / "m.npz", "-q"], ["m.npz"], ("output", "meshes")
    if name == "encode onto bank":
        (t / "m.npz").write_bytes(b"PK meshes")
        (t / "b.npz").write_bytes(b"PK a bank")
        return ["encode", t / "m.npz", "--bank", t / "b.npz", "-o", t / "b.npz", "-q"], ["m.npz", "b.npz"], \
            ("output", "bank")
    if name == "bank export by symlink":
        (t / "b.npz").write_bytes(b"PK a bank")
        (t / "face.glb").symlink_to(t / "b.npz")
        return ["bank", "export", t / "b.npz", "-o", t / "face.glb", "-q"], ["b.npz"], ("output", "bank")
    if name == "bank export buffer":
        (t / "b.npz").write_bytes(b"PK a bank")
        os.link(t / "b.npz", t / "face.bin")
        return ["bank", "export", t / "b.npz", "-o", t / "face.gltf", "-q"], ["b.npz"], ("output buffer", "bank")
    if name == "bank preview":
        (t / "b.npz").write_bytes(b"PK a bank")
        (t / "sheet.png").symlink_to(t / "b.npz")
        return ["bank", "preview", t / "b.npz", "-o", t / "sheet.png", "-q"], ["b.npz"], ("output", "bank")
    raise AssertionError(name)


CASES = ["audio same name", "stream by symlink", "bank by dotdot", "stream by hard link", "gltf buffer", "manifest",
         "export onto output", "obj export frame", "png sequence frame", "encode onto meshes", "encode onto bank",
         "bank export by symlink", "bank export buffer", "bank preview"]


def _tree(folder: Path) -> dict:
    """Every entry under ``folder``: relative name -> symlink target, or the file's bytes (folders: None)."""
    found = {}
    for dirpath, dirs, files in os.walk(folder):
        for n in dirs + files:
            p = Path(dirpath, n)
            rel = str(p.relative_to(folder))
            found[rel] = ("link", os.readlink(p)) if p.is_symlink() else None if p.is_dir() else p.read_bytes()
    return found


def _assert_refused(code: int, err: str, roles: tuple[str, str]) -> None:
    lines = err.strip().splitlines()
    assert code == 2, err
    assert len(lines) == 1, err
    line = lines[0]
    out_role, in_role = roles
    assert line.startswith(f"fapplay: error: {out_role} "), line
    assert f"is the {in_role} file this run reads" in line or f"is also the {in_role} (" in line, line


@pytest.mark.parametrize("name", CASES)
def test_an_output_that_would_destroy_an_input_is_one_line_and_writes_nothing(tmp_path, fapplay, name):
    argv, kept, roles = _case(tmp_path, name)
    before = _tree(tmp_path)
    code, _, err = fapplay(*argv)
    _assert_refused(code, err, roles)
    assert _tree(tmp_path) == before  # inputs byte-identical, no new file (no temporary, no manifest)
    for n in kept:
        assert (tmp_path / n).is_file()


def test_the_gltf_buffer_case_under_resource_limits(tmp_path):
    argv, _, roles = _case(tmp_path, "gltf buffer")
    before = _tree(tmp_path)
    proc = limits.run_limited("import sys\nfrom fapstream.cli import main\nsys.exit(main(sys.argv[1:]))\n",
                              *map(str, argv), cpu_seconds=20)
    _assert_refused(proc.returncode, proc.stderr, roles)
    assert _tree(tmp_path) == before
