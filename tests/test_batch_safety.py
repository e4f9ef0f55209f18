"""Batch data safety, checked before any job runs: no job writes (output, exported meshes, manifest) over a file a
job reads (input, audio, bank or recipes file, a rig folder) or another job writes, however the paths are spelled
(symlinked folders, frame patterns); batch checks are linear and the job count is bounded; --resume trusts an
output only when it is readable and complete."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import textwrap
from dataclasses import replace
from pathlib import Path

import limits
import pytest
from batchrun import run_here

from fapstream.cli import main
from fapstream.errors import ConfigError
from fapstream.pipeline.batch import output_problem, resume_reason
from fapstream.pipeline.config import MAX_JOBS, check_paths, load_batch
from fapstream.pipeline.provenance import versions

ROOT = Path(__file__).resolve().parent.parent
SAMPLES = ROOT / "samples"
TINYRIG = ROOT / "tests" / "data" / "tinyrig"
CPU_SECONDS = 20  # of CPU, not wall-clock, time: loading the most jobs takes about 3


def write(path: Path, text: str) -> Path:
    """Write dedented ``text`` to ``path``."""
    path.write_text(textwrap.dedent(text).lstrip())
    return path


@pytest.fixture
def folder(tmp_path):
    """A batch folder with a .fap, a bank file, an audio file and a symlink ``link`` to its folder ``real``."""
    shutil.copy(SAMPLES / "smile.fap", tmp_path / "smile.fap")
    (tmp_path / "mybank.npz").write_bytes(b"a bank file (the checks only need it to exist)")
    (tmp_path / "voice.mp4").write_bytes(b"an audio file")
    (tmp_path / "real").mkdir()
    (tmp_path / "link").symlink_to(tmp_path / "real", target_is_directory=True)
    return tmp_path


def refused(batch: Path, capsys) -> str:
    """The batch is refused (exit 2) with one line, and nothing was written."""
    before = sorted(p.name for p in batch.parent.rglob("*"))
    code = main(["batch", str(batch)])
    err = capsys.readouterr().err
    assert code == 2, err
    assert len(err.strip().splitlines()) == 1, err
    assert err.startswith("fapplay: error: "), err
    assert sorted(p.name for p in batch.parent.rglob("*")) == before
    with pytest.raises(ConfigError) as e:
        load_batch(str(batch))
    assert err.strip() == f"fapplay: error: {e.value}"
    return str(e.value)


# -- 4. what a job writes never lands on what a job reads or another job writes --------------------------------


def test_export_meshes_over_another_jobs_bank_is_refused(folder, capsys):
    """The issue's example: job B's export_meshes is the bank job A reads."""
    batch = write(folder / "jobs.yaml", """
        jobs:
          - name: A
            input: smile.fap
            output: out/a.mp4
            bank: mybank.npz
          - name: B
            input: smile.fap
            output: out/b.mp4
            export_meshes: mybank.npz
    """)
    msg = refused(batch, capsys)
    assert msg.startswith(f"{batch}:9: jobs[1] (B).export_meshes: would overwrite {folder}/mybank.npz, "
                          f"the bank file of jobs[0] (A) (bank at line 5)"), msg
    assert msg.endswith("expected outputs apart from every file a job reads")


def test_two_spellings_of_one_output_through_a_symlinked_folder(folder, capsys):
    batch = write(folder / "jobs.yaml", """
        jobs:
          - {name: A, input: smile.fap, output: real/x.mp4}
          - {name: B, input: smile.fap, output: link/x.mp4}
    """)
    msg = refused(batch, capsys)
    assert msg == (f"{batch}:3: jobs[1] (B).output: would overwrite {folder}/real/x.mp4 (written as "
                   f"{folder}/link/x.mp4), the output of jobs[0] (A) (output at line 2, named {folder}/real/x.mp4); "
                   "expected every output to be written by one job")


@pytest.mark.parametrize("key, value, role, line", [
    ("output", "smile.gif", "input", 2),           # job A's input is named like a GIF
    ("output", "link/../voice.mp4", "audio file", 2),
    ("export_meshes", "link/../mybank.npz", "bank file", 3),  # the key's own line, inside the flow mapping
])
def test_an_output_over_another_jobs_input_audio_or_bank(folder, capsys, key, value, role, line):
    shutil.copy(folder / "smile.fap", folder / "smile.gif")
    batch = write(folder / "jobs.yaml", f"""
        jobs:
          - {{name: A, input: {"smile.gif" if role == "input" else "smile.fap"}, output: out/a.mp4, audio: voice.mp4,
              bank: mybank.npz}}
          - name: B
            input: smile.fap
            {key}: {value}
            {"" if key == "output" else "output: out/b.mp4"}
    """)
    msg = refused(batch, capsys)
    assert msg.startswith(f"{batch}:6: jobs[1] (B).{key}: would overwrite ")
    assert f"the {role} of jobs[0] (A)" in msg
    assert f"at line {line}" in msg


def test_a_symlinked_file_is_compared_by_its_target(folder, capsys):
    (folder / "real" / "bank.npz").write_bytes(b"bank")
    (folder / "alias.npz").symlink_to(folder / "real" / "bank.npz")
    batch = write(folder / "jobs.yaml", """
        jobs:
          - {name: A, input: smile.fap, output: out/a.mp4, bank: real/bank.npz}
          - {name: B, input: smile.fap, output: out/b.mp4, export_meshes: alias.npz}
    """)
    msg = refused(batch, capsys)
    assert f"would overwrite {folder}/real/bank.npz (written as {folder}/alias.npz), the bank file of jobs[0]" in msg


def test_a_job_writing_over_its_own_bank_or_input(folder, capsys):
    batch = write(folder / "jobs.yaml", """
        defaults:
          bank: mybank.npz
        jobs:
          - {name: A, input: smile.fap, output: out/a.mp4, export_meshes: mybank.npz}
    """)
    msg = refused(batch, capsys)
    assert msg.startswith(f"{batch}:4: jobs[0] (A).export_meshes: would overwrite {folder}/mybank.npz, its own bank "
                          "file (bank at line 2)"), msg


@pytest.mark.parametrize("first, second", [("out/f_%04d.png", "out/f_0003.png"), ("out/f_0003.png", "out/f_%04d.png"),
                                           ("out/f_%04d.png", "link/../out/f_12345.png")])
def test_a_frame_pattern_and_a_file_it_would_write(folder, capsys, first, second):
    batch = write(folder / "jobs.yaml", f"""
        jobs:
          - {{name: A, input: smile.fap, output: {first}}}
          - {{name: B, input: smile.fap, output: {second}}}
    """)
    msg = refused(batch, capsys)
    assert "would overwrite" in msg
    assert "expected every output to be written by one job" in msg
    assert "jobs[0] (A)" in msg
    assert "jobs[1] (B)" in msg


def test_a_frame_pattern_over_another_jobs_input(folder, capsys):
    shutil.copy(folder / "smile.fap", folder / "real" / "f_0007.png")
    batch = write(folder / "jobs.yaml", """
        jobs:
          - {name: A, input: real/f_0007.png, output: out/a.mp4}
          - {name: B, input: smile.fap, output: link/f_%04d.png}
    """)
    msg = refused(batch, capsys)
    assert msg.startswith(f"{batch}:3: jobs[1] (B).output: would overwrite {folder}/real/f_0007.png (written as "
                          f"{folder}/link/f_%04d.png), the input of jobs[0] (A)"), msg


def test_two_jobs_writing_one_manifest(folder, capsys):
    batch = write(folder / "jobs.yaml", """
        jobs:
          - {name: A, input: smile.fap, output: out/f_%04d.png}
          - {name: B, input: smile.fap, output: out/f.png}
    """)
    msg = refused(batch, capsys)
    assert msg.startswith(f"{batch}:3: jobs[1] (B).output: its manifest {folder}/out/f.png.json would overwrite "
                          "the manifest of jobs[0] (A)"), msg


def test_writing_inside_a_rig_folder(folder, capsys):
    shutil.copytree(TINYRIG, folder / "rig")
    batch = write(folder / "jobs.yaml", """
        defaults:
          bank: dir:rig
        jobs:
          - {name: A, input: smile.fap, output: out/a.mp4}
          - {name: B, input: smile.fap, video: false, export_meshes: link/../rig/meshes/m_%04d.obj}
    """)
    msg = refused(batch, capsys)
    assert msg.startswith(f"{batch}:5: jobs[1] (B).export_meshes: writes {folder}/rig/meshes/m_%04d.obj inside the "
                          f"dir: rig folder of jobs[0] (A) (bank at line 2"), msg


def test_jobs_that_only_share_what_they_read_are_fine(folder):
    batch = write(folder / "jobs.yaml", """
        defaults:
          bank: mybank.npz
          audio: voice.mp4
        jobs:
          - {name: A, input: smile.fap, output: out/f_%04d.png}
          - {name: B, input: smile.fap, output: out/g_%04d.png}
          - {name: C, input: link/../smile.fap, output: out/f_0003.gif}
          - {name: D, input: smile.fap, output: out/f_%04d.gif}  # no pattern: a GIF is one file, named so
          - {name: E, input: smile.fap, output: real/x.mp4, export_meshes: real/x.npz}
          - {name: F, input: smile.fap, output: out/v2_%03d.png}
    """)
    assert [j.name for j in load_batch(str(batch)).jobs] == list("ABCDEF")


def test_run_batch_checks_again_after_overrides(folder):
    batch = load_batch(str(write(folder / "jobs.yaml", """
        jobs:
          - {name: A, input: smile.fap, output: out/a.mp4}
          - {name: B, input: smile.fap, output: out/b.mp4}
    """)))
    with pytest.raises(ConfigError, match=r"jobs\[1\] \(B\)\.export_meshes: would overwrite .*/out/m\.npz, the "
                                          r"exported meshes of jobs\[0\] \(A\)"):
        run_here(batch, overrides={"export_meshes": str(folder / "out" / "m.npz")})
    assert not (folder / "out").exists()
    a, b = batch.jobs
    with pytest.raises(ConfigError, match=r"jobs\[1\] \(B\)\.output: would overwrite"):
        check_paths(replace(batch, jobs=[a, replace(b, output=a.output)]))


# -- 3. linear checks, bounded job count --------------------------------------------------------------------------


def load_limited(path: Path) -> subprocess.CompletedProcess:
    """load_batch(path) in a child under the memory and CPU limits; fail the test if the limits killed it."""
    code = textwrap.dedent("""
        import sys
        from fapstream.errors import ConfigError
        from fapstream.pipeline.config import load_batch
        try:
            print(len(load_batch(sys.argv[1]).jobs))
        except ConfigError as e:
            print(e)
    """)
    proc = subprocess.run([sys.executable, "-c", code, str(path)], preexec_fn=limits.limiter(CPU_SECONDS),
                          capture_output=True, text=True)
    assert proc.returncode == 0, f"exit {proc.returncode} (a negative one is the limits' signal): {proc.stderr[-2000:]}"
    return proc


def many_jobs(folder: Path, n: int) -> Path:
    """A batch of ``n`` jobs writing into one folder: videos, PNG sequences and their manifests side by side."""
    lines = ["defaults:", "  size: 160x128", "jobs:"]
    for i in range(n):
        out = f"out/j{i}_%04d.png" if i % 3 == 0 else f"out/j{i}.mp4"
        lines.append(f"  - {{input: smile.fap, output: {out}, seed: {i}, camera: {{yaw: {i % 60}}}}}")
    return write(folder / "many.yaml", "\n".join(lines) + "\n")


@pytest.mark.slow
def test_the_most_jobs_a_batch_file_may_hold_load_within_bounds(folder):
    proc = load_limited(many_jobs(folder, MAX_JOBS))
    assert proc.stdout.strip() == str(MAX_JOBS), proc.stdout


@pytest.mark.slow
def test_one_job_more_is_refused_at_its_line(folder):
    batch = many_jobs(folder, MAX_JOBS + 1)
    proc = load_limited(batch)
    assert proc.stdout.strip() == (f"{batch}:{MAX_JOBS + 4}: jobs[{MAX_JOBS}]: expected at most {MAX_JOBS:,} jobs in "
                                   f"one batch file, got {MAX_JOBS + 1:,} (split it into several files)"), proc.stdout


def test_a_duplicate_name_names_both_jobs(folder):
    batch = write(folder / "jobs.yaml", """
        jobs:
          - {name: A, input: smile.fap, output: out/a.mp4}
          - {name: A, input: smile.fap, output: out/b.mp4}
    """)
    with pytest.raises(ConfigError) as e:
        load_batch(str(batch))
    assert str(e.value) == f"{batch}:3: jobs[1].name: duplicate job name 'A' (jobs[0] has it)"


# -- 5. --resume trusts only complete outputs ----------------------------------------------------------------------


def _truncate(path: Path, keep: float) -> None:
    data = path.read_bytes()
    path.write_bytes(data[:int(len(data) * keep)])


@pytest.fixture(scope="module")
def rendered(tmp_path_factory):
    """One small render of every output kind, through a batch (so the manifests have the batch section)."""
    folder = tmp_path_factory.mktemp("resume")
    batch = write(folder / "jobs.yaml", f"""
        defaults:
          size: 160x128
          frames: 0:4
          workers: 1
        jobs:
          - {{name: video, input: {SAMPLES}/smile.fap, output: out/v.mp4}}
          - {{name: gif, input: {SAMPLES}/smile.fap, output: out/g.gif}}
          - {{name: png, input: {SAMPLES}/smile.fap, output: out/p.png, frames: "0:1"}}
          - {{name: frames, input: {SAMPLES}/smile.fap, output: out/s/f_%04d.png}}
          - {{name: npz, input: {SAMPLES}/smile.fap, video: false, export_meshes: out/m.npz}}
          - {{name: obj, input: {SAMPLES}/smile.fap, video: false, export_meshes: out/o/o_%04d.obj}}
    """)
    report = run_here(str(batch))
    assert [r.status for r in report.results] == ["ok"] * 6, [r.error for r in report.results]
    return batch


FILES = {"video": "out/v.mp4", "gif": "out/g.gif", "png": "out/p.png", "frames": "out/s/f_0002.png",
         "npz": "out/m.npz", "obj": "out/o/o_0001.obj"}


@pytest.mark.parametrize("name", list(FILES))
@pytest.mark.parametrize("damage", ["empty", "truncated"])
def test_a_damaged_output_is_not_current(rendered, name, damage):
    job = next(j for j in load_batch(str(rendered)).jobs if j.name == name)
    now = versions()
    assert resume_reason(job, now) is None
    path = rendered.parent / FILES[name]
    saved = path.read_bytes()
    try:
        _truncate(path, 0 if damage == "empty" else 0.6)
        reason = resume_reason(job, now)
        assert reason is not None, reason
        assert reason.startswith("output "), reason
        assert FILES[name].split("/")[-1] in reason, reason
        assert ("is empty" in reason) == (damage == "empty"), reason
    finally:
        path.write_bytes(saved)
    assert resume_reason(job, now) is None


def test_fewer_frames_than_the_manifest_records_is_not_current(rendered):
    job = next(j for j in load_batch(str(rendered)).jobs if j.name == "video")
    manifest = json.loads((rendered.parent / "out" / "v.mp4.json").read_text())
    assert output_problem(job, manifest) is None
    assert output_problem(job, {**manifest, "frames": 5}).endswith("v.mp4 holds 4 of the 5 frames the manifest "
                                                                    "records")
    assert output_problem(job, {**manifest, "frames": None}) == "manifest records no frame count"


def test_resume_renders_a_zero_byte_output_again(rendered):
    out = rendered.parent / "out"
    report = run_here(str(rendered), resume=True)
    assert [r.status for r in report.results] == ["skipped"] * 6
    (out / "v.mp4").write_bytes(b"")
    _truncate(out / "s" / "f_0001.png", 0.5)
    report = run_here(str(rendered), resume=True)
    assert [r.status for r in report.results] == ["ok", "skipped", "skipped", "ok", "skipped", "skipped"]
    from fapstream.testing import probe_media

    assert probe_media(out / "v.mp4").frames == 4
    job = next(j for j in load_batch(str(rendered)).jobs if j.name == "frames")
    assert resume_reason(job, versions()) is None
