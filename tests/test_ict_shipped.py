"""ICT-FaceKit ships in the package: the word ``ict`` plays on it with no download, and it is the upstream files."""

import hashlib
import tarfile
from pathlib import Path

import pytest
from PIL import Image

from fapstream.bank.sources import BankSpec, load_rig, rig_fingerprint
from fapstream.errors import ConfigError
from fapstream.importers.ict import ARCHIVE_NAME, NEUTRAL_NAME, ict_shape_table, shipped_archive

ROOT = Path(__file__).resolve().parent.parent
SMILE = str(ROOT / "samples" / "smile.fap")
WHEEL_BUDGET = 15 * 1024 * 1024  # what the shipped face may add to the wheel


def test_the_words_ict_and_ict_at_rig_parse_and_round_trip(tmp_path):
    spec = BankSpec.parse("ict")
    assert (spec.kind, spec.rig, spec.recipes) == ("rig", "ict", "default")
    assert str(spec) == "ict"
    rig = BankSpec.parse("ict@rig")
    assert (rig.rig, rig.recipes) == ("ict", "rig")
    assert str(rig) == "ict@rig"
    assert spec.resolved(str(tmp_path)) == spec  # a word, not a path: nothing to resolve
    assert spec.files() == []
    assert BankSpec.parse("ict:some/where").rig == "ict:some/where"
    with pytest.raises(ConfigError, match=r"expected .*ict\[@rig\]"):
        BankSpec.parse("icts")


def test_the_shipped_copy_is_small_licensed_and_sourced():
    folder = shipped_archive().parent
    assert sum(p.stat().st_size for p in folder.iterdir()) <= WHEEL_BUDGET
    licence = (folder / "LICENSE").read_text(encoding="utf-8")
    assert "MIT License" in licence
    assert "USC Institute for Creative Technologies" in licence
    sources = (folder / "SOURCES.md").read_text(encoding="utf-8")
    assert "da5f95a607f5e6b37755b38d3385d7f2853732e5" in sources
    with tarfile.open(shipped_archive()) as tf:
        names = {Path(m.name).name for m in tf.getmembers() if m.isfile()}
    assert NEUTRAL_NAME in names
    assert {n[:-4] for n in names} - {NEUTRAL_NAME[:-4]} == set(ict_shape_table().shape_au)


def _digests(members: dict) -> dict:
    return {name: hashlib.sha256(data).hexdigest() for name, data in members.items()}


def _archive_files(path) -> dict:
    with tarfile.open(path) as tf:
        return {Path(m.name).name: tf.extractfile(m).read() for m in tf.getmembers() if m.isfile()}


@pytest.mark.slow
def test_the_shipped_files_are_the_upstream_files_unmodified(ict_dir):
    ours = _digests(_archive_files(shipped_archive()))
    upstream = _digests(_archive_files(ict_dir / ARCHIVE_NAME))
    upstream[NEUTRAL_NAME] = hashlib.sha256((ict_dir / NEUTRAL_NAME).read_bytes()).hexdigest()
    assert ours == upstream
    assert rig_fingerprint(load_rig("ict")) == rig_fingerprint(load_rig(f"ict:{ict_dir}"))


@pytest.mark.slow
def test_bank_ict_plays_with_no_other_file(tmp_path, monkeypatch, fapplay):
    monkeypatch.setenv("FAPSTREAM_CACHE", str(tmp_path / "cache"))  # cold: parsed from the shipped archive
    monkeypatch.setenv("FAPSTREAM_SHARED", str(tmp_path / "no-shared"))
    out = tmp_path / "ict.png"
    code, _, err = fapplay(SMILE, "--bank", "ict", "-o", str(out), "--frames", "10:11", "--size", "160x128")
    assert code == 0, err
    assert Image.open(out).size == (160, 128)
