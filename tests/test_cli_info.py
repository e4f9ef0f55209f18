"""``fapplay info`` and the samples."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from fapstream.cli import main
from fapstream.mpeg4 import read_fap

ROOT = Path(__file__).resolve().parent.parent
SAMPLES = sorted((ROOT / "samples").glob("*.fap"))


def test_samples_exist_and_are_standard():
    names = {p.stem for p in SAMPLES}
    assert {"smile", "surprise", "speech", "blink_turn", "expressions", "visemes"} <= names
    for p in SAMPLES:
        s = read_fap(p, strict=True)
        assert len(s.frames) == s.header.nframes > 10


def test_samples_are_what_the_generator_writes(tmp_path):
    subprocess.run([sys.executable, str(ROOT / "scripts" / "make_samples.py"), "-o", str(tmp_path)], check=True,
                   capture_output=True)
    for p in SAMPLES:
        assert (tmp_path / p.name).read_bytes() == p.read_bytes(), p.name


def test_info_json(capsys):
    assert main(["info", str(ROOT / "samples" / "smile.fap"), "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["version"] == "2.1" and d["fps"] == 25 and d["frames"] == 75
    assert d["duration_s"] == pytest.approx(3.0)
    assert 59 in d["faps_used"] and 3 not in d["faps_used"]
    assert d["warnings"] == []
    lo, hi = d["ranges"]["59"]
    assert lo == 0 and hi == 260


def test_info_json_reports_warnings(tmp_path, capsys):
    p = tmp_path / "greta style.fap"
    p.write_text("2.1 a name 25 1\n" + " ".join(["0"] * 2 + ["1"] + ["0"] * 66) + "\n0 12\n")
    assert main(["info", str(p), "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["faps_used"] == [3] and d["name"] == "a name"
    assert any("69 mask flags" in w for w in d["warnings"])


def test_info_text_and_errors(tmp_path, capsys):
    assert main(["info", str(ROOT / "samples" / "visemes.fap")]) == 0
    out = capsys.readouterr().out
    assert "viseme" in out and "duration" in out
    bad = tmp_path / "bad.fap"
    bad.write_text("2.1 x 25 1\n" + "0 " * 68 + "\n0 1\n")
    assert main(["info", str(bad)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("fapplay: error: ") and "bad.fap:3" in err and len(err.strip().splitlines()) == 1


def test_python_dash_m_works():
    r = subprocess.run([sys.executable, "-m", "fapstream", "info", str(ROOT / "samples" / "speech.fap"), "--json"],
                       capture_output=True, text=True, check=True)
    assert json.loads(r.stdout)["frames"] == 100
