"""``fapplay info`` and the samples."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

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


def test_info_json(fapplay):
    r = fapplay("info", ROOT / "samples" / "smile.fap", "--json")
    assert r.code == 0, r.err
    d = json.loads(r.out)
    assert d["version"] == "2.1"
    assert d["fps"] == 25
    assert d["frames"] == 75
    assert d["duration_s"] == pytest.approx(3.0)
    assert 59 in d["faps_used"]
    assert 3 not in d["faps_used"]
    assert d["warnings"] == []
    lo, hi = d["ranges"]["59"]
    assert lo == 0
    assert hi == 260


def test_info_json_reports_warnings(tmp_path, fapplay):
    p = tmp_path / "greta style.fap"
    p.write_text("2.1 a name 25 1\n" + " ".join(["0"] * 2 + ["1"] + ["0"] * 66) + "\n0 12\n")
    r = fapplay("info", p, "--json")
    assert r.code == 0, r.err
    d = json.loads(r.out)
    assert d["faps_used"] == [3]
    assert d["name"] == "a name"
    assert any("69 mask flags" in w for w in d["warnings"])


def test_info_text_and_errors(tmp_path, fapplay):
    r = fapplay("info", ROOT / "samples" / "visemes.fap")
    assert r.code == 0, r.err
    assert "viseme" in r.out
    assert "duration" in r.out
    bad = tmp_path / "bad.fap"
    bad.write_text("2.1 x 25 1\n" + "0 " * 68 + "\n0 1\n")
    code, _, err = fapplay("info", bad)
    assert code == 2
    assert err.startswith("fapplay: error: "), err
    assert "bad.fap:3" in err
    assert len(err.strip().splitlines()) == 1, err


def test_usage_errors_help_and_version_return_their_codes(fapplay):
    """main() returns argparse's exit codes instead of exiting: 2 for a usage error, 0 for --help and --version."""
    code, _, err = fapplay("info")
    assert code == 2
    assert err == "fapplay: error: info: the following arguments are required: file (see fapplay info --help)\n"
    code, out, _ = fapplay("info", "--help")
    assert code == 0
    assert "--strict" in out
    code, out, _ = fapplay("--version")
    assert code == 0
    assert out.startswith("fapstream ")


@pytest.mark.slow
def test_python_dash_m_works_and_exits_with_mains_code():
    """A process of its own, the one the suite keeps for this: ``python -m fapstream`` and the exit code that
    main()'s return value becomes."""
    r = subprocess.run([sys.executable, "-m", "fapstream", "info", str(ROOT / "samples" / "speech.fap"), "--json"],
                       capture_output=True, text=True, check=True)
    assert json.loads(r.stdout)["frames"] == 100
    r = subprocess.run([sys.executable, "-m", "fapstream", "info"], capture_output=True, text=True)
    assert r.returncode == 2, r.stderr
    assert r.stderr.startswith("fapplay: error: info: "), r.stderr
