"""The shared pipeline: prepare, solved frames read while the solve runs, outputs by extension."""

import threading
import time
from pathlib import Path

import numpy as np
import pytest

from fapstream.errors import ConfigError, FapstreamError
from fapstream.pipeline.frames import FAILED
from fapstream.pipeline.options import PlayOptions
from fapstream.pipeline.outputs import OUTPUTS, PngOutput, RenderedOutput, output_for
from fapstream.pipeline.prepare import prepare

ROOT = Path(__file__).resolve().parent.parent
SMILE = ROOT / "samples" / "smile.fap"


@pytest.fixture(scope="module")
def bank(default_bank):
    return default_bank


def test_prepare_checks_everything_before_work_and_solves_the_range(tmp_path, bank):
    p = prepare(SMILE, PlayOptions(size=(160, 128), frames=(5, 25)), bank=bank, output=str(tmp_path / "a.mp4"))
    assert (p.start, p.end, p.n) == (5, 25, 20)
    assert p.settings.size == (160, 128)
    whole = prepare(SMILE, PlayOptions(), bank=bank, render=False)
    a = p.source(p.solve(str(tmp_path)))
    assert len(a) == 20
    assert whole.settings is None
    with pytest.raises(ConfigError, match="unknown kind .avi"):
        prepare(SMILE, PlayOptions(), bank=bank, output=str(tmp_path / "a.avi"))


def test_solved_frames_wait_for_the_solve_and_stop_when_it_fails(tmp_path, bank):
    p = prepare(SMILE, PlayOptions(frames=(0, 30)), bank=bank, render=False)
    stream = p.new_stream(str(tmp_path), shared=True)
    source = p.source(stream)
    got = {}

    def reader():
        got["pos"] = source.positions(29)
        got["at"] = stream.solved.value

    t = threading.Thread(target=reader)
    t.start()
    time.sleep(0.2)
    assert t.is_alive()
    assert "pos" not in got  # nothing solved yet: the reader waits
    p.solve_into(stream)
    t.join(10)
    assert got["at"] == 30
    ref = prepare(SMILE, PlayOptions(frames=(0, 30)), bank=bank, render=False)
    (tmp_path / "ref").mkdir()
    np.testing.assert_array_equal(got["pos"], ref.source(ref.solve(str(tmp_path / "ref"))).positions(29))
    (tmp_path / "failed").mkdir()
    failed = p.source(p.new_stream(str(tmp_path / "failed"), shared=True))
    failed.solved.solved.value = FAILED  # what solve_into sets when the solve raises or is cancelled
    with pytest.raises(FapstreamError, match="solve failed"):
        failed.positions(0)


def test_outputs_are_one_table_by_extension():
    assert isinstance(output_for("a.MP4"), RenderedOutput)
    assert isinstance(output_for("f_%04d.png"), PngOutput)
    assert {".mp4", ".m4v", ".mov", ".mkv", ".gif", ".png"} <= set(OUTPUTS)
    assert PngOutput().workers("sheet.png", 50, None) == 0
    assert PngOutput().workers("f_%04d.png", 50, 1) == 1
    with pytest.raises(ConfigError, match="unknown kind"):
        output_for("clip.webm")


def test_thrust_travels_in_the_frame_targets(bank):
    from fapstream.mpeg4 import FapFrame, FapToMotion

    conv = FapToMotion(bank.fp_ids, bank.fapu)
    t = conv(FapFrame.from_values(0, {27: 100, 28: -50}))
    es = bank.fapu.unit("ES")
    np.testing.assert_allclose(t.thrust, [100 * es, -50 * es])


def test_a_failing_solve_is_the_error_reported_when_render_processes_wait_for_it(tmp_path, bank, monkeypatch):
    from fapstream.pipeline import prepare as prepare_module
    from fapstream.pipeline.play import play

    def broken(*a, **k):
        raise FapstreamError("smile.fap:40: the solve broke here")

    monkeypatch.setattr(prepare_module, "solve_into", broken)
    out = tmp_path / "c.mp4"
    with pytest.raises(FapstreamError, match="the solve broke here"):
        play(SMILE, out, PlayOptions(size=(64, 48), workers=2), bank=bank)
    assert not out.exists()


def test_a_renderer_stops_waiting_when_the_solving_process_is_gone(tmp_path, bank):
    import subprocess
    import sys

    p = prepare(SMILE, PlayOptions(frames=(0, 10)), bank=bank, render=False)
    stream = p.new_stream(str(tmp_path), shared=True)
    stream.owner = int(subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True,
                                      text=True).stdout)  # a process that has exited
    with pytest.raises(FapstreamError, match="solving the stream is gone"):
        p.source(stream).positions(0)
