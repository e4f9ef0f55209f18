"""fapplay batch: validation before rendering, broken jobs reported while the rest run, --resume, golden checks in
a batch, the local and dask executors giving identical frames, and the example configs in configs/."""

import json
import os
import shutil
import textwrap
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from batchrun import run_here

import fapstream.pipeline.batch as batch_module
from fapstream.cli import main
from fapstream.errors import ConfigError
from fapstream.pipeline.batch import (
    JobResult,
    JobSpec,
    default_summary_path,
    prepare_batch,
    resume_reason,
    run_batch,
    run_local,
    show_paths,
)
from fapstream.pipeline.config import load_batch, load_config
from fapstream.pipeline.play import PlayOptions
from fapstream.pipeline.provenance import versions
from fapstream.testing import load_png, read_video_frames

ROOT = Path(__file__).resolve().parent.parent
SAMPLES = ROOT / "samples"
DATA = ROOT / "tests" / "data" / "batch"


def write(path: Path, text: str) -> Path:
    path.write_text(textwrap.dedent(text).lstrip())
    return path


def run(capsys, *argv):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def hidden_leftovers(folder: Path) -> list[str]:
    """Temporary files of atomic writes (``.name.part-...``) anywhere under ``folder``."""
    return sorted(str(p.relative_to(folder)) for p in folder.rglob(".*"))


# ----------------------------------------------------------------------------------------- validation


@pytest.mark.parametrize("job, message", [
    ("sizee: 160x128", "jobs.yaml:7: jobs[1].sizee: unknown key"),
    ("size: 161x128", "jobs.yaml:7: jobs[1].size: expected WxH with multiples of 16, got 161x128"),
    ("seed: many", "jobs.yaml:7: jobs[1].seed: expected a whole number >= 0, got 'many'"),
    ("audio: nope.wav", "jobs.yaml:7: jobs[1].audio: no such file"),
    ("frames: 10-50", "jobs.yaml:7: jobs[1].frames: expected START:END"),
    ("tolerance: {pixels: 3}", "jobs.yaml:7: jobs[1].tolerance: unknown tolerance key 'pixels'"),
    ("golden_frames: [1, 2]", "jobs.yaml:5: jobs[1] (b).golden_frames: given without golden"),
    ("golden: missing_goldens", "jobs.yaml:5: jobs[1] (b).golden: no such folder"),
])
def test_an_invalid_file_stops_before_anything_renders(tmp_path, capsys, job, message):
    batch = write(tmp_path / "jobs.yaml", f"""
        defaults:
          size: 160x128
        jobs:
          - {{input: {SAMPLES}/smile.fap, output: out/a.mp4}}
          - name: b
            input: {SAMPLES}/smile.fap
            {job}
            output: out/b.mp4
    """)
    code, out, err = run(capsys, "batch", batch)
    assert code == 2
    assert message in err, err
    assert err.startswith("fapplay: error: "), err
    assert len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "out").exists()  # nothing ran, not even the valid job


# ------------------------------------------------------------------------------------- broken jobs


@pytest.mark.slow
def test_broken_jobs_are_reported_and_the_others_still_run(tmp_path, capsys):
    batch = write(tmp_path / "jobs.yaml", f"""
        defaults:
          size: 160x128
          frames: 0:6
        jobs:
          - name: good_mp4
            input: {SAMPLES}/smile.fap
            output: out/good.mp4
          - name: corrupt_fap            # exists, but does not parse
            input: {DATA}/corrupt.fap
            output: out/corrupt.mp4
          - name: bad_bank               # a bank file that fails to load
            input: {SAMPLES}/smile.fap
            output: out/bad_bank.mp4
            bank: {DATA}/not_a_bank.npz
          - name: bad_audio              # audio ffmpeg cannot decode
            input: {SAMPLES}/smile.fap
            output: out/bad_audio.mp4
            audio: {DATA}/not_audio.wav
          - name: good_frames
            input: {SAMPLES}/surprise.fap
            output: out/frames/s_%04d.png
            frames: 0:3
    """)
    summary = tmp_path / "summary.json"
    code, out, err = run(capsys, "batch", batch, "--summary", summary, "--workers", "1")
    assert code == 1
    out_dir = tmp_path / "out"
    assert sorted(os.listdir(out_dir)) == ["frames", "good.mp4", "good.mp4.json"]  # nothing of the broken jobs
    assert sorted(os.listdir(out_dir / "frames")) == ["s.png.json", "s_0000.png", "s_0001.png", "s_0002.png"]
    assert hidden_leftovers(out_dir) == []
    assert read_video_frames(out_dir / "good.mp4").shape == (6, 128, 160, 3)

    # one line per failure, naming the job, the file and the cause
    failed = [ln for ln in err.splitlines() if ln.startswith("fapplay: failed: ")]
    assert len(failed) == 3
    expected = [f"job 1 'corrupt_fap': {DATA}/corrupt.fap:11: expected a finite number, found 'oops'",
                f"job 2 'bad_bank' ({SAMPLES}/smile.fap): {DATA}/not_a_bank.npz: not a readable bank file",
                f"job 3 'bad_audio' ({SAMPLES}/smile.fap): audio {DATA}/not_audio.wav: ffmpeg cannot read"]
    for line, text in zip(failed, expected, strict=True):
        assert show_paths(text) in line  # paths inside the working folder are shown relative to it
    assert "2 of 5 jobs ok (0 skipped), 3 failed" in err

    table = out.splitlines()
    assert table[0].split() == ["#", "job", "status", "golden", "frames", "seconds", "output"]
    assert [row.split()[:3] for row in table[1:]] == [["0", "good_mp4", "ok"], ["1", "corrupt_fap", "FAILED"],
                                                     ["2", "bad_bank", "FAILED"], ["3", "bad_audio", "FAILED"],
                                                     ["4", "good_frames", "ok"]]

    data = json.loads(summary.read_text())
    assert data["ok"] is False
    assert data["counts"] == {"ok": 2, "skipped": 0, "failed": 3}
    assert data["executor"] == "local"
    assert data["batch"] == str(batch)
    jobs = data["jobs"]
    assert [j["status"] for j in jobs] == ["ok", "failed", "failed", "failed", "ok"]
    assert jobs[0]["frames"] == 6
    assert jobs[0]["output"] == str(out_dir / "good.mp4")
    assert jobs[0]["error"] is None
    assert jobs[0]["manifest"] == str(out_dir / "good.mp4.json")
    assert jobs[4]["frames"] == 3
    assert "corrupt.fap:11" in jobs[1]["error"]
    assert jobs[1]["frames"] is None
    manifest = json.loads((out_dir / "good.mp4.json").read_text())
    assert manifest["options"]["workers"] == 1  # the --workers override reached the job
    assert manifest["batch"]["job"] == "good_mp4"
    assert str(SAMPLES / "smile.fap") in manifest["batch"]["inputs"]


@pytest.mark.slow
def test_a_crashing_worker_process_fails_only_its_job():
    specs = [JobSpec(job) for job in load_batch(str(_crash_batch())).jobs]
    results = []
    run_local(specs, 2, results.append, func=fake_job)
    by_name = {r.name: r for r in results}
    assert sorted(by_name) == ["a", "b", "crash", "d"]
    assert by_name["crash"].status == "failed"
    assert "worker process died" in by_name["crash"].error
    assert all(by_name[n].status == "ok" for n in ("a", "b", "d"))


def _crash_batch() -> Path:
    import tempfile

    d = Path(tempfile.mkdtemp(prefix="crash-batch-"))
    return write(d / "jobs.yaml", f"""
        jobs:
          - {{name: a, input: {SAMPLES}/smile.fap, output: a.mp4}}
          - {{name: crash, input: {SAMPLES}/smile.fap, output: crash.mp4}}
          - {{name: b, input: {SAMPLES}/smile.fap, output: b.mp4}}
          - {{name: d, input: {SAMPLES}/smile.fap, output: d.mp4}}
    """)


def fake_job(spec):
    """A job function for the pool test: the job named crash kills its process, the others succeed at once."""
    if spec.job.name == "crash":
        time.sleep(0.2)
        os._exit(3)
    return JobResult(spec.job.index, spec.job.name, "ok", spec.job.input, spec.job.output)


# ------------------------------------------------------------------------------------------ --resume


@pytest.mark.slow
def test_resume_skips_current_jobs_and_reruns_changed_ones(tmp_path):
    # jobs in this process keep the test quick; the pool is tested above and below
    fap = tmp_path / "smile.fap"
    shutil.copy(SAMPLES / "smile.fap", fap)
    text = f"""
        defaults:
          size: 160x128
          frames: 0:4
        jobs:
          - name: a
            input: smile.fap
            output: out/a.mp4
          - name: b
            input: {SAMPLES}/surprise.fap
            output: out/b/f_%04d.png
            seed: SEED
    """
    batch = write(tmp_path / "jobs.yaml", text.replace("SEED", "1"))

    def statuses(**kw):
        report = run_here(str(batch), **kw)
        return [r.status for r in report.results]

    assert statuses() == ["ok", "ok"]
    out = tmp_path / "out"
    stamp = {p: p.stat().st_mtime_ns for p in (out / "a.mp4", out / "b" / "f_0000.png", out / "a.mp4.json")}
    assert statuses(resume=True) == ["skipped", "skipped"]
    assert all(p.stat().st_mtime_ns == t for p, t in stamp.items())  # nothing was rewritten

    os.utime(fap)  # touched but unchanged (a fresh checkout): the hash says it is the same
    batch.write_text(textwrap.dedent(text).lstrip().replace("SEED", "2"))  # b's config changed
    assert statuses(resume=True) == ["skipped", "ok"]
    assert (out / "a.mp4").stat().st_mtime_ns == stamp[out / "a.mp4"]
    assert json.loads((out / "b" / "f.png.json").read_text())["options"]["seed"] == 2

    with open(fap, "a") as fh:
        fh.write("# an edit\n")  # a's input changed
    # --workers cannot change an output, so b stays current
    assert statuses(resume=True, overrides={"workers": 1}) == ["ok", "skipped"]

    job_a, job_b = load_batch(str(batch)).jobs
    now = versions()
    assert resume_reason(job_a, now) is None
    assert resume_reason(replace(job_a, options=replace(job_a.options, size=(320, 240))), now) == \
        "options changed (size)"
    assert resume_reason(job_a, {**now, "fapstream": "0.0.1"}) == "library versions changed"
    (out / "b" / "f_0002.png").unlink()  # a missing output frame
    assert resume_reason(job_b, now) == "output missing"
    assert statuses(resume=True) == ["skipped", "ok"]


# ------------------------------------------------------------------------------------ golden checks


@pytest.mark.slow
def test_golden_checks_in_a_batch(tmp_path):
    text = f"""
        defaults:
          size: 160x128
          frames: 0:12
        jobs:
          - name: front
            input: {SAMPLES}/smile.fap
            output: out/front.mp4
            golden: goldens/front
            golden_frames: [0, 11]
            tolerance: {{pixel: 8, fraction: 0.002, mean: 1.0}}
            CAMERA
    """
    batch = write(tmp_path / "jobs.yaml", text.replace("CAMERA", ""))
    with pytest.raises(ConfigError, match=r"jobs\[0\] \(front\).golden: no such folder .*the update_goldens option"):
        run_here(str(batch))
    report = run_here(str(batch), update_goldens=True)
    assert report.ok
    assert report.results[0].golden_status() == "updated"
    assert sorted(os.listdir(tmp_path / "goldens" / "front")) == ["frame_0000.png", "frame_0011.png", "golden.json"]

    # the check runs even when --resume skips the render
    report = run_here(str(batch), resume=True)
    assert report.ok
    assert report.table().splitlines()[1].split()[2:4] == ["skipped", "pass"]

    batch.write_text(textwrap.dedent(text).lstrip().replace("CAMERA", "camera: {yaw: 25}"))
    report = run_here(str(batch))
    r = report.results[0]
    assert not report.ok
    assert report.table().splitlines()[1].split()[2:4] == ["FAILED", "FAIL"]
    assert r.message().startswith("job 0 'front'")
    assert "golden check failed: 2 of 2 frame(s) differ" in r.message()
    assert r.golden["status"] == "fail"
    assert r.golden["failed_frames"] == [0, 11]
    assert any("camera" in n for n in r.golden["notes"])
    assert (tmp_path / "goldens" / "front" / "_failures" / "frame_0011-diff.png").is_file()
    assert (tmp_path / "out" / "front.mp4").is_file()  # the render itself succeeded and is kept to look at
    assert report.to_json()["jobs"][0]["golden"]["failure_dir"] == str(tmp_path / "goldens" / "front" / "_failures")


# ------------------------------------------------------------------------------------------ executors


@pytest.mark.slow  # ~9 s: two process pools and a LocalCluster
def test_dask_local_cluster_and_local_executor_give_identical_frames(tmp_path):
    pytest.importorskip("distributed")
    text = f"""
        defaults:
          size: 160x128
          frames: 0:5
        jobs:
          - name: frames
            input: {SAMPLES}/smile.fap
            output: OUT/smile/f_%04d.png
          - name: lossless
            input: {SAMPLES}/surprise.fap
            output: OUT/surprise.mp4
            crf: 0
            camera: {{yaw: 20}}
          - name: broken
            input: {DATA}/corrupt.fap
            output: OUT/broken.mp4
    """
    reports = {}
    for executor in ("local", "dask"):
        batch = write(tmp_path / f"{executor}.yaml", text.replace("OUT", executor))
        reports[executor] = run_batch(str(batch), executor=executor, jobs=2)
    for executor, report in reports.items():
        assert [r.status for r in report.results] == ["ok", "ok", "failed"], executor
        assert "corrupt.fap:11" in report.results[2].error
    assert reports["dask"].executor == "dask"
    assert reports["dask"].scheduler.startswith(("tcp://", "inproc://"))
    # the dask jobs really ran in other processes than the local ones
    assert {r.worker for r in reports["dask"].results}.isdisjoint(r.worker for r in reports["local"].results)
    local, dask = tmp_path / "local", tmp_path / "dask"
    for i in range(5):
        np.testing.assert_array_equal(load_png(local / "smile" / f"f_{i:04d}.png"),
                                      load_png(dask / "smile" / f"f_{i:04d}.png"))
    a, b = read_video_frames(local / "surprise.mp4"), read_video_frames(dask / "surprise.mp4")
    assert a.shape == (5, 128, 160, 3)
    np.testing.assert_array_equal(a, b)
    assert not (dask / "broken.mp4").exists()


ORPHAN = """
import os, sys, time
from fapstream.util.signals import exit_on_sigterm, watch_parent

exit_on_sigterm(once=False)
watch_parent(os.getppid(), "test-parent", grace_s=0.5)
print("ready", flush=True)
try:
    time.sleep(60)
except SystemExit:
    open(sys.argv[1], "w").write("unwound")
    time.sleep(60)  # as a pool process waits for its next job: the watcher ends it anyway
"""


def test_a_pool_process_whose_batch_was_killed_unwinds_its_job_and_exits(tmp_path):
    import signal
    import subprocess
    import sys

    def running(pid):  # a zombie (exited, not reaped where no init reaps) counts as gone
        try:
            with open(f"/proc/{pid}/stat") as f:
                return f.read().split(")")[-1].split()[0] != "Z"
        except OSError:
            return False

    mark = tmp_path / "unwound"
    parent = subprocess.Popen([sys.executable, "-c", "import subprocess, sys, time\n"
                               "p = subprocess.Popen([sys.executable, '-c', sys.argv[1], sys.argv[2]])\n"
                               "print(p.pid, flush=True)\ntime.sleep(60)", ORPHAN, str(mark)],
                              stdout=subprocess.PIPE, text=True)
    try:
        child = int(parent.stdout.readline())
        assert parent.stdout.readline().strip() == "ready"
        parent.send_signal(signal.SIGKILL)
        parent.wait(timeout=10)
        deadline = time.monotonic() + 15
        while running(child) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not running(child)
        assert mark.read_text() == "unwound"
    finally:
        parent.kill()
        parent.wait()


# --------------------------------------------------------------------------------------- small parts


def test_batch_arguments_name_the_options(tmp_path, monkeypatch):
    import sys

    from fapstream.errors import MissingDependency

    batch = write(tmp_path / "jobs.yaml", f"""
        jobs:
          - {{input: {SAMPLES}/smile.fap, output: out/a.mp4}}
    """)
    assert batch_module.EXECUTORS == ("local", "dask")
    with pytest.raises(ConfigError, match=r"^executor: expected one of local, dask, got 'inline'$"):
        run_batch(str(batch), executor="inline")
    with pytest.raises(ConfigError, match=r"^jobs: expected a whole number >= 1, got 0$"):
        run_batch(str(batch), jobs=0)
    with pytest.raises(ConfigError, match=r"^scheduler tcp://h:1: a scheduler address needs executor: dask, got "
                                          r"executor: local$"):
        run_batch(str(batch), scheduler="tcp://h:1")
    monkeypatch.setitem(sys.modules, "distributed", None)  # as if dask were not installed
    with pytest.raises(MissingDependency, match=r"^executor: dask needs dask\.distributed, which is not installed: "
                                                r"pip install 'fapstream\[dask\]'$"):
        run_batch(str(batch), executor="dask")
    assert not (tmp_path / "out").exists()


def test_summary_path_and_overrides(tmp_path):
    batch = write(tmp_path / "jobs.yaml", f"""
        jobs:
          - {{input: {SAMPLES}/smile.fap, output: out/x/a.mp4}}
          - {{input: {SAMPLES}/smile.fap, output: out/y/b.gif, workers: 2}}
    """)
    b = load_batch(str(batch))
    assert default_summary_path(b) == str(tmp_path / "out" / "jobs.summary.json")
    p = prepare_batch(b, {"gl": "osmesa", "workers": None})
    assert [j.options.gl for j in p.jobs] == ["osmesa", "osmesa"]
    assert [j.options.workers for j in p.jobs] == [None] * 2
    assert [j.options.gl for j in b.jobs] == ["auto", "auto"]


def test_the_example_configs_are_valid():
    for path in sorted((ROOT / "configs").glob("batch_*.yaml")):
        batch = load_batch(str(path))
        for job in batch.jobs:
            target = job.output or job.options.export_meshes
            assert Path(target).resolve().is_relative_to(ROOT / "out"), (path, target)  # outputs go under out/
    samples = load_batch(str(ROOT / "configs" / "batch_samples.yaml"))
    assert sorted(Path(j.input).name for j in samples.jobs) == sorted(p.name for p in SAMPLES.glob("*.fap"))
    styles = load_batch(str(ROOT / "configs" / "batch_styles.yaml"))
    kinds = {os.path.splitext(j.output or "")[1] for j in styles.jobs}
    assert {".mp4", ".gif", ".png", ""} <= kinds
    assert any(j.options.export_meshes for j in styles.jobs)


def test_the_default_config_is_the_defaults(tmp_path, capsys):
    from fapstream.pipeline.goldens import render_frames

    opts = load_config(str(ROOT / "configs" / "default.yaml"))
    assert replace(opts, camera={}, background=None) == PlayOptions()  # spelled-out defaults, nothing else
    small = dict(size=(160, 128), frames=(0, 6))
    a = render_frames(SAMPLES / "smile.fap", [5], replace(opts, **small)).images[5]
    b = render_frames(SAMPLES / "smile.fap", [5], PlayOptions(**small)).images[5]
    np.testing.assert_array_equal(a, b)
    # and it works as documented: fapplay FILE -o OUT --config configs/default.yaml
    code, _, err = run(capsys, SAMPLES / "smile.fap", "-o", tmp_path / "x.gif", "--config",
                       ROOT / "configs" / "default.yaml", "--size", "160x128", "--frames", "0:3")
    assert code == 0, err
    assert (tmp_path / "x.gif").is_file(), err
