"""Hostile input, round 3 (issue 22): glTF assets that could not be opened, a small bank asking for gigabytes,
full disks and unwritable folders, banks whose metadata overflows JSON or whose layouts are empty, file text
that acts on a terminal, misleading frame-range messages, and batch outputs checked by play's output table.

Each case is the README's promise: one line, exit 2, nothing left behind (an existing output pair intact).
What could blow up memory runs in a child under tests/limits.py's address-space and CPU limits."""

from __future__ import annotations

import dataclasses
import errno
import json
import os
import resource
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from gltf_validator import validate, validator_missing
from limits import limiter, run_limited

from fapstream.bank.bank import Bank
from fapstream.errors import BankError, ConfigError, FapstreamError
from fapstream.gltf.rebuild import GltfFile
from fapstream.gltf.targets import MAX_TARGETS
from fapstream.gltf.writer import Animation, write_gltf
from fapstream.util.atomic import atomic_path, atomic_paths
from fapstream.util.jsonio import write_json
from fapstream.util.text import has_control, one_line

ROOT = Path(__file__).resolve().parent.parent
SMILE = str(ROOT / "samples" / "smile.fap")


def _one_error_line(r, expect: str) -> str:
    lines = [ln for ln in r.err.strip().splitlines() if ln]
    assert r.code == 2, r.err
    assert len(lines) == 1, r.err
    assert lines[0].startswith("fapplay: error: "), r.err
    assert expect in lines[0], lines[0]
    assert not has_control(lines[0]), lines[0]
    return lines[0]


def _files(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir()) if p.is_file()}


def _anim(bank: Bank, frames: int = 3) -> Animation:
    w = np.zeros((frames, 1, bank.K))
    w[:, 0, 0] = np.linspace(0, 1, frames)
    return Animation(w, np.zeros((frames, 3)), np.zeros((frames, 2, 2)), np.zeros((frames, 2)), 25.0)


def _bank_member(src: Path, dst: Path, **members) -> Path:
    """A copy of the bank file ``src`` with some members replaced."""
    with np.load(src) as z:
        arrays = {k: z[k] for k in z.files}
    arrays.update(members)
    np.savez(dst, **arrays)
    return dst


@pytest.fixture(scope="module")
def toy_file(tmp_path_factory, rigbank) -> Path:
    path = tmp_path_factory.mktemp("bank") / "toy.npz"
    rigbank.save(path)
    return path


# ------------------------------------------------------------------------------------------- glTF outputs


@pytest.mark.parametrize("case", ["hidden parts", "no faces"])
def test_an_asset_with_no_primitives_is_refused(tmp_path, rigbank, fapplay, case):
    if case == "hidden parts":
        bank = dataclasses.replace(rigbank, part_names=("cornea",))
    else:
        bank = dataclasses.replace(rigbank, faces=np.zeros((0, 3), np.int32), face_part=np.zeros(0, np.int16))
    path = tmp_path / "bank.npz"
    bank.save(path)
    before = set(os.listdir(tmp_path))
    _one_error_line(fapplay("bank", "export", path, "-o", tmp_path / "face.glb"), "nothing to draw")
    _one_error_line(fapplay(SMILE, "--bank", path, "-o", tmp_path / "clip.gltf", "--frames", "0:2"),
                    "no primitives")
    assert set(os.listdir(tmp_path)) == before


@pytest.mark.slow
def test_a_buffer_name_with_spaces_hash_and_percent_is_a_valid_uri(tmp_path, rigbank):
    path = tmp_path / "my face #2 100%.gltf"
    write_gltf(path, rigbank, _anim(rigbank))
    doc = json.loads(path.read_text())
    assert doc["buffers"][0]["uri"] == "my%20face%20%232%20100%25.bin"
    assert (tmp_path / "my face #2 100%.bin").is_file()
    f = GltfFile(path)  # the rebuild reads the buffer through the URI
    assert np.allclose(f.positions(0)[np.isfinite(f.positions(0)[:, 0])],
                       rigbank.neutral[np.isfinite(f.positions(0)[:, 0])], atol=1e-5)
    if validator_missing() is None:
        report = validate(path)
        assert report["errors"] == 0 and report["warnings"] == 0, report


@pytest.mark.parametrize("fail", ["buffer write", "json write", "json replace"])
def test_a_failed_gltf_rerender_leaves_the_pair_as_it_was(tmp_path, rigbank, monkeypatch, fail):
    import fapstream.gltf.writer as writer
    import fapstream.util.atomic as atomic

    path = tmp_path / "face.gltf"
    write_gltf(path, rigbank)
    before = _files(tmp_path)
    assert set(before) == {"face.gltf", "face.bin"}
    if fail == "buffer write":
        def broken(self, fh, pad_to=1):
            fh.write(b"half")
            raise OSError(errno.EIO, "I/O error")
        monkeypatch.setattr(writer._Packer, "write", broken)
    elif fail == "json write":
        monkeypatch.setattr("pygltflib.GLTF2.gltf_to_json", lambda self, *a, **k: 1 / 0)
    else:  # the .bin is replaced, then replacing the .gltf fails: the old .bin must come back
        real = os.replace

        def replace(src, dst):
            if str(dst).endswith(".gltf"):
                raise OSError(errno.EXDEV, "cross-device link")
            return real(src, dst)
        monkeypatch.setattr(atomic.os, "replace", replace)
    with pytest.raises((OSError, ZeroDivisionError, FapstreamError)):
        write_gltf(path, rigbank, _anim(rigbank))  # a different asset: the bytes would differ
    monkeypatch.undo()
    assert _files(tmp_path) == before


def test_atomic_paths_replace_all_or_none(tmp_path):
    a, b = tmp_path / "a.txt", tmp_path / "b.txt"
    with atomic_paths(a, b) as (ta, tb):
        Path(ta).write_text("1")
        Path(tb).write_text("1")
    with pytest.raises(RuntimeError):
        with atomic_paths(a, b) as (ta, tb):
            Path(ta).write_text("2")
            raise RuntimeError("stop")
    assert a.read_text() == b.read_text() == "1"
    assert sorted(os.listdir(tmp_path)) == ["a.txt", "b.txt"]


def _regions_bank(rigbank, regions: int, step: float) -> Bank:
    """The toy rig's bank on a finer grid with ``regions`` hard regions (vertex i in region i % regions)."""
    from toyface import toy_rig

    from fapstream.bank.bank import build_bank

    bank = build_bank(toy_rig(step), "rig")
    rho = np.zeros((bank.V, regions), np.float32)
    rho[np.arange(bank.V), np.arange(bank.V) % regions] = 1.0
    return dataclasses.replace(bank, regions=rho, region_names=tuple(f"r{i}" for i in range(regions)),
                               meta={**bank.meta, "layout": "4"})


@pytest.mark.slow
def test_a_small_bank_with_256_regions_is_refused_up_front(tmp_path, rigbank):
    bank = _regions_bank(rigbank, 256, 0.25)
    path = tmp_path / "many.npz"
    bank.save(path)
    assert 2e6 < path.stat().st_size < 6e6 and bank.K * 256 > MAX_TARGETS
    proc = run_limited("""
        import sys
        from fapstream.cli import main
        sys.exit(main(["bank", "export", sys.argv[1], "--regions", "4", "-o", sys.argv[2]]))
        """, str(path), str(tmp_path / "face.glb"), cpu_seconds=60)
    assert proc.returncode == 2, proc.stderr[-2000:]
    assert f"expected at most {MAX_TARGETS:,}" in proc.stderr, proc.stderr
    assert os.listdir(tmp_path) == ["many.npz"]


@pytest.mark.slow
def test_many_regions_within_the_bound_export_in_bounded_memory(tmp_path, rigbank):
    """Targets are made one at a time: 200 regions x 19 entries on 4,200 vertices fits the 2 GiB limit with room
    (all the targets' full-mesh deltas at once were 2 x 190 MB, and grew with regions x entries x vertices)."""
    bank = _regions_bank(rigbank, 200, 0.25)
    path = tmp_path / "many.npz"
    bank.save(path)
    proc = run_limited("""
        import sys
        from fapstream.cli import main
        sys.exit(main(["bank", "export", sys.argv[1], "--regions", "4", "-o", sys.argv[2], "-q"]))
        """, str(path), str(tmp_path / "face.glb"), cpu_seconds=120)
    assert proc.returncode == 0, proc.stderr[-2000:]
    f = GltfFile(tmp_path / "face.glb")
    assert len(f.target_names()) <= bank.K * 200


# ------------------------------------------------------------------------------------ writes that fail


@pytest.mark.slow
def test_a_full_disk_is_one_line_naming_the_file_and_leaves_nothing(tmp_path, monkeypatch, fapplay):
    import fapstream.gltf.writer as writer

    def full(self, fh, pad_to=1):
        fh.write(b"half")
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(writer._Packer, "write", full)
    for name in ("clip.glb", "clip.gltf"):
        line = _one_error_line(fapplay(SMILE, "-o", tmp_path / name, "--frames", "0:2"), "no space left on device")
        assert name in line
    assert os.listdir(tmp_path) == []


def test_enospc_in_any_atomic_write_is_a_fapstream_error(tmp_path, monkeypatch):
    def full(*a, **k):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(json, "dump", full)
    with pytest.raises(FapstreamError, match=r"out\.json: cannot write it: no space left on device"):
        write_json(tmp_path / "out.json", {"a": 1})
    with pytest.raises(FapstreamError, match="t.bin: cannot write it: file too large"):
        with atomic_path(tmp_path / "t.bin"):
            raise OSError(errno.EFBIG, "File too large")
    with pytest.raises(OSError, match="an input"):  # an error that is not the write's keeps its own type
        with atomic_path(tmp_path / "t.bin"):
            raise OSError(errno.ENOENT, "an input", str(tmp_path / "in.fap"))
    assert os.listdir(tmp_path) == []


@pytest.mark.slow
@pytest.mark.parametrize("args", [
    ["bank", "export", "{bank}", "-o", "{tmp}/face.glb"],
    ["bank", "export", "{bank}", "-o", "{tmp}/face.gltf"],
    [SMILE, "--bank", "{bank}", "-o", "{tmp}/clip.glb", "--frames", "0:3"],
    [SMILE, "--no-video", "--export-meshes", "{tmp}/m.npz", "--bank", "{bank}", "--frames", "0:40"],
])
def test_a_file_size_limit_is_one_line_and_leaves_nothing(tmp_path, toy_file, args):
    """EFBIG for real: the child's RLIMIT_FSIZE is below the output's size (Python ignores SIGXFSZ)."""
    out = tmp_path / "out"
    out.mkdir()
    argv = [a.format(bank=toy_file, tmp=out) for a in args]
    limit = 20_000

    def limits():
        limiter(60)()
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    proc = subprocess.run([sys.executable, "-m", "fapstream", *argv, "-q"], capture_output=True, text=True,
                          preexec_fn=limits, cwd=tmp_path)
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and len(lines) == 1, proc.stderr[-2000:]
    assert "file too large" in lines[0], lines[0]
    assert os.listdir(out) == []


def test_an_unwritable_folder_is_found_before_any_work(tmp_path, fapplay):
    if os.geteuid() == 0:
        folder = Path("/proc")  # root may write anywhere the permission bits say no; not in /proc
    else:
        folder = tmp_path / "ro"
        folder.mkdir()
        folder.chmod(0o500)
    for args in (["bank", "export", "default", "-o", folder / "face.gltf"],
                 [SMILE, "-o", folder / "clip.glb", "--frames", "0:2"]):
        _one_error_line(fapplay(*args), "is not writable")


# --------------------------------------------------------------------------------------------- banks


@pytest.mark.parametrize("text, expect", [
    ('{"recipes": {}, "meta": {"kind": 1e999}}', "1e999 overflows a float"),
    ('{"recipes": {}, "meta": {"x": Infinity}}', "Infinity is not a finite number"),
    ('{"recipes": {}, "meta": {"x": NaN}}', "NaN is not a finite number"),
    ("[" * 100_000 + "]" * 100_000, "is not valid JSON"),
])
def test_bank_metadata_that_overflows_json_is_one_line(tmp_path, toy_file, fapplay, text, expect):
    path = _bank_member(toy_file, tmp_path / "b.npz", json=np.array(text))
    for args in (["bank", "info", path, "--json"], ["bank", "export", path, "-o", tmp_path / "f.glb"]):
        line = _one_error_line(fapplay(*args), expect)
        assert "member 'json'" in line
    assert sorted(os.listdir(tmp_path)) == ["b.npz"]


def test_a_bank_with_infinite_metadata_is_not_saved(tmp_path, rigbank):
    with pytest.raises(BankError, match="finite numbers"):
        dataclasses.replace(rigbank, meta={"x": float("inf")}).save(tmp_path / "b.npz")
    assert os.listdir(tmp_path) == []


def test_an_empty_region_layout_is_one_line(tmp_path, toy_file, fapplay):
    with np.load(toy_file) as z:
        V, P = len(z["neutral"]), len(z["fp_ids"])
    path = _bank_member(toy_file, tmp_path / "b.npz", layout_8_weights=np.zeros((V, 0), np.float32),
                        layout_8_names=np.array([], dtype=str), layout_8_fit=np.zeros((P, 0)))
    for args in (["bank", "export", path, "--regions", "8", "-o", tmp_path / "f.glb"],
                 [SMILE, "--bank", path, "--solver-option", "regions=8", "-o", tmp_path / "c.glb"]):
        _one_error_line(fapplay(*args), "a region layout needs at least one region")
    bank = Bank.load(toy_file)
    with pytest.raises(ConfigError, match="has no regions"):
        from fapstream.gltf.targets import target_layout

        target_layout(dataclasses.replace(bank, regions=np.zeros((bank.V, 0), np.float32), region_names=()))


# ------------------------------------------------------------------------------------------ messages


ESCAPES = "\x1b]0;pwned\x07\x1b[2J\x9b31m\u202e"


def test_bank_text_with_control_characters_is_refused_shown_escaped(tmp_path, rigbank, toy_file, fapplay):
    for field, value in (("name", np.array("evil" + ESCAPES)),
                         ("labels", np.array(["ok"] * (rigbank.K - 1) + ["l" + ESCAPES]))):
        path = _bank_member(toy_file, tmp_path / f"{field}.npz", **{field: value})
        for args in (["bank", "info", path], ["bank", "export", path, "-o", tmp_path / "f.glb"]):
            line = _one_error_line(fapplay(*args), "expected printable text")
            assert "\\x1b" in line
    with pytest.raises(BankError, match="expected printable text"):
        dataclasses.replace(rigbank, part_names=("skin\x1b[2J",)).check()


def test_fap_text_is_shown_escaped(tmp_path, fapplay):
    path = tmp_path / "name.fap"
    path.write_text(f"2.1 evil{ESCAPES} 25 1\n" + " ".join(["0"] * 68) + "\n0\n")
    r = fapplay("info", path)
    assert r.code == 0, r.err
    assert not has_control(r.out.replace("\n", "")), r.out
    assert "evil\\x1b]0;pwned\\x07" in r.out
    assert json.loads(fapplay("info", path, "--json").out)["name"].startswith("evil\x1b]0;pwned\x07")  # JSON: as is


@pytest.mark.parametrize("content", [bytes(range(1, 9)) * 600 + b" 25 1\n", os.urandom(20_000),
                                     b"2.1 x 25 1\n" + b"\x1b[2J" * 2000 + b"\n"])
def test_a_binary_file_given_to_info_is_one_short_line(tmp_path, fapplay, content):
    path = tmp_path / "bin.fap"
    path.write_bytes(content)
    r = fapplay("info", path)
    assert r.code == 2, r.err
    line = r.err.strip()
    assert "\n" not in line and not has_control(line), line
    assert len(line) < 400, len(line)


def test_one_line_escapes_c1_and_bidirectional_controls():
    assert one_line("a\x9bb\u202ec\u2066d\x85") == "a\\x9bb\\u202ec\\u2066d\\x85"
    assert one_line("tab\there\nnew") == "tab\\there\\nnew"
    assert not has_control("plain text, accents é and CJK 漢字")


@pytest.mark.parametrize("frames, expect", [
    ("5:5", "frames 5:5: an empty range"), ("10:5", "frames 10:5: an empty range"), (":0", "an empty range"),
    ("80:80", "outside the stream's 75 output frames"), ("0:100", "outside the stream's 75"),
    ("75:75", "outside the stream's 75"), ("-1:-1", "an empty range"),
])
def test_an_empty_frame_range_says_so(tmp_path, fapplay, frames, expect):
    _one_error_line(fapplay(SMILE, "-o", tmp_path / "x.png", f"--frames={frames}"), expect)
    assert os.listdir(tmp_path) == []


# -------------------------------------------------------------------------------------------- batches


def _batch(tmp_path: Path, jobs: str) -> Path:
    (tmp_path / "smile.fap").write_bytes(Path(SMILE).read_bytes())
    path = tmp_path / "jobs.yaml"
    path.write_text("defaults:\n  frames: '0:3'\njobs:\n" + textwrap.indent(textwrap.dedent(jobs).strip(), "  ")
                    + "\n")
    return path


def test_a_batch_takes_the_gltf_outputs_play_writes(tmp_path):
    from fapstream.pipeline.config import load_batch

    batch = load_batch(str(_batch(tmp_path, """
        - {input: smile.fap, output: a.glb}
        - {input: smile.fap, output: b.gltf, weights_only: true}
        - {input: smile.fap, output: c.mp4}
        """)))
    assert [os.path.basename(j.output) for j in batch.jobs] == ["a.glb", "b.gltf", "c.mp4"]


@pytest.mark.parametrize("jobs, expect", [
    ("- {input: smile.fap, output: clip.mp4, weights_only: true}",
     "jobs.yaml:4: jobs[0].weights_only: output "),
    ("- input: smile.fap\n  output: clip.png\n  weights_only: true",
     "jobs.yaml:6: jobs[0].weights_only: output "),
    ("- {input: smile.fap, output: clip.obj}", "jobs.yaml:4: jobs[0].output: output "),
    ("- {input: clip.bin, output: a.mp4}\n- {input: smile.fap, output: clip.gltf}",
     "jobs.yaml:5: jobs[1] (clip).output: its output buffer "),
])
def test_batch_output_conflicts_are_found_at_load_time_with_the_line(tmp_path, jobs, expect):
    from fapstream.pipeline.config import load_batch

    (tmp_path / "clip.bin").write_bytes(Path(SMILE).read_bytes())
    with pytest.raises(ConfigError) as e:
        load_batch(str(_batch(tmp_path, jobs)))
    assert str(e.value).startswith(str(tmp_path / "jobs.yaml")), e.value
    assert expect in str(e.value), e.value


def test_a_resumed_batch_reads_its_gltf_outputs(tmp_path, rigbank):
    from fapstream.pipeline.batch_resume import output_problem
    from fapstream.pipeline.config import load_batch

    batch = load_batch(str(_batch(tmp_path, "- {input: smile.fap, output: clip.gltf}")))
    job = batch.jobs[0]
    write_gltf(job.output, rigbank, _anim(rigbank, 3))
    assert output_problem(job, {"frames": 3}) is None
    assert "holds 3 of the 4 frames" in output_problem(job, {"frames": 4})
    (tmp_path / "clip.bin").unlink()
    assert "unreadable" in output_problem(job, {"frames": 3})
