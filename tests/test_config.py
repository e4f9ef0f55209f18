"""The YAML schema: values, paths and error messages with file, line and key path."""

import textwrap
from pathlib import Path

import pytest

from fapstream.errors import ConfigError
from fapstream.pipeline.config import load_batch, load_config

ROOT = Path(__file__).resolve().parent.parent


def write(tmp_path, text, name="c.yaml"):
    p = tmp_path / name
    p.write_text(textwrap.dedent(text))
    return p


def test_config_values(tmp_path):
    p = write(tmp_path, """\
        size: 320x240
        frames: 30:31
        camera: {yaw: 35, fov: 30}
        background: "#102030"
        workers: auto
        solver: ga-paper
        solver_options: {generations: 150}
    """)
    o = load_config(p)
    assert o.size == (320, 240)
    assert o.frames == (30, 31)  # not YAML 1.1's base-60 number 1831
    assert o.camera == {"yaw_deg": 35.0, "fov_deg": 30.0}
    assert o.background == pytest.approx((16 / 255, 32 / 255, 48 / 255))
    assert o.workers is None
    assert o.solver == "ga-paper"
    assert o.solver_options == {"generations": 150}


@pytest.mark.parametrize("text, where, what", [
    ("size: 641x480\n", ":1: size", "multiples of 16, got 641x480"),
    ("seed: 1\ncolour: red\n", ":2: colour", "unknown key"),
    ("solver: simplex\n", ":1: solver", "expected one of"),
    ("audio: nope.wav\n", ":1: audio", "no such file"),
    ("masked: 3\n", ":1: masked", "expected one of zero, hold, free"),
    ("camera: {yaw: left}\n", ":1: camera", "expected a number"),
])
def test_config_errors_name_file_line_and_key(tmp_path, text, where, what):
    p = write(tmp_path, text)
    with pytest.raises(ConfigError) as e:
        load_config(p)
    msg = str(e.value)
    assert msg.startswith(str(p)), msg
    assert where in msg, msg
    assert what in msg, msg


def test_batch_errors_name_the_job(tmp_path):
    sample = ROOT / "samples" / "smile.fap"
    p = write(tmp_path, f"""\
        defaults:
          size: 160x128
        jobs:
          - input: {sample}
            output: a.mp4
          - input: {sample}
            output: b.mp4
            size: 641x480
    """)
    with pytest.raises(ConfigError) as e:
        load_batch(p)
    assert f"{p}:8: jobs[1].size: expected WxH with multiples of 16, got 641x480" == str(e.value)


def test_batch_relative_paths_are_relative_to_the_file(tmp_path):
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "s.fap").write_bytes((ROOT / "samples" / "smile.fap").read_bytes())
    p = write(tmp_path, "jobs:\n  - input: sub/s.fap\n    output: out/x.mp4\n")
    b = load_batch(p)
    assert b.jobs[0].input == str(tmp_path / "sub" / "s.fap")
    assert b.jobs[0].output == str(tmp_path / "out" / "x.mp4")
