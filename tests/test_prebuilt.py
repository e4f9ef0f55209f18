"""The package's prebuilt cache entries (fapstream/data/prebuilt, scripts/make_prebuilt.py): a fresh install's
first play on the built-in head unpacks them instead of building, they are what a build gives today, and a bad
one costs a build, never an error."""

from __future__ import annotations

import json
import lzma
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from test_cache import Text  # the toy cache entry of the cache helper's own tests

from fapstream.bank import sources
from fapstream.bank.bank import Bank, build_bank
from fapstream.bank.recipes import load_recipes
from fapstream.head import build as head
from fapstream.util import cache

ROOT = Path(__file__).resolve().parent.parent
STALE = "stale: run python scripts/make_prebuilt.py and commit fapstream/data/prebuilt"


def _entries(folder: Path) -> set[str]:
    return {p.name for p in folder.iterdir() if p.is_file()}


def test_first_play_unpacks_every_prebuilt_entry_and_builds_nothing(tmp_path):
    """A play on the built-in head in an empty cache ends with exactly the prebuilt entries, byte for byte: a
    key that changed (the generator, the bank code, the recipes, the occlusion bake) would leave an entry the
    package does not hold."""
    shipped = {p.name[: -len(cache.PREBUILT_SUFFIX)] for p in cache.PREBUILT_DIR.glob("*" + cache.PREBUILT_SUFFIX)}
    assert {n.split("-")[0] for n in shipped} == {"head", "bank", "ao"}
    folder = tmp_path / "cache"
    env = {**os.environ, "FAPSTREAM_CACHE": str(folder)}
    r = subprocess.run([sys.executable, "-m", "fapstream", str(ROOT / "samples" / "smile.fap"), "-o",
                        str(tmp_path / "one.png"), "--frames", "0:1", "-q"], env=env, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert _entries(folder) == shipped, STALE
    for name in shipped:
        packed = lzma.decompress((cache.PREBUILT_DIR / (name + cache.PREBUILT_SUFFIX)).read_bytes())
        assert (folder / name).read_bytes() == packed, name


def test_prebuilt_head_and_bank_are_what_a_build_gives(tmp_path, monkeypatch):
    """The shipped head and bank hold what building them now gives (the head bit for bit; the bank to float
    noise: its layouts come from k-means and a BLAS may round differently)."""
    monkeypatch.setenv("FAPSTREAM_CACHE", str(tmp_path / "cache"))
    monkeypatch.setattr(head, "_memory", {})
    key = head.generator_key()
    packed = cache.prebuilt_file(head.CACHE_KIND, key)
    assert packed.is_file(), STALE
    unpacked = tmp_path / "head.npz"
    unpacked.write_bytes(lzma.decompress(packed.read_bytes()))
    shipped_rig = head._load(unpacked)  # noqa: SLF001 - the head cache's own reader
    built_rig = head.build_head_rig()
    assert sources.rig_fingerprint(shipped_rig) == sources.rig_fingerprint(built_rig)

    rec = load_recipes(sources.default_recipes("default"))
    bank_key = sources.bank_cache_key(built_rig, rec)
    packed = cache.prebuilt_file(sources.BANK_CACHE_KIND, bank_key)
    assert packed.is_file(), STALE
    unpacked = tmp_path / "bank.npz"
    unpacked.write_bytes(lzma.decompress(packed.read_bytes()))
    shipped, built = Bank.load(unpacked), build_bank(built_rig, rec)
    with np.load(unpacked) as a:
        names = a.files
    built.save(tmp_path / "built.npz")
    with np.load(unpacked) as a, np.load(tmp_path / "built.npz") as b:
        assert sorted(names) == sorted(b.files)
        for name in names:
            if name == "json":  # the recipes' path is where they were read (a prebuilt bank: another checkout)
                meta_a, meta_b = (json.loads(str(z[name])) for z in (a, b))
                assert Path(meta_a["meta"].pop("recipes")).name == Path(meta_b["meta"].pop("recipes")).name
                assert meta_a == meta_b
            elif a[name].dtype.kind == "f":
                np.testing.assert_allclose(a[name], b[name], rtol=1e-5, atol=1e-6, err_msg=name)
            else:
                assert np.array_equal(a[name], b[name]), name
    assert shipped.labels == built.labels
    # loaded as a bank word, the unpacked bank names this checkout's recipes
    sources._built_bank.cache_clear()
    try:
        assert sources.load_bank("default").meta["recipes"] == rec.source
    finally:
        sources._built_bank.cache_clear()


@pytest.fixture
def toy_prebuilt(tmp_path, monkeypatch) -> Path:
    """An empty cache and an empty prebuilt folder of one's own."""
    monkeypatch.setenv("FAPSTREAM_CACHE", str(tmp_path / "cache"))
    monkeypatch.setattr(cache, "PREBUILT_DIR", tmp_path / "prebuilt")
    (tmp_path / "prebuilt").mkdir()
    return tmp_path / "prebuilt"


def test_a_prebuilt_entry_is_unpacked_instead_of_built(toy_prebuilt, tmp_path):
    cache.prebuilt_file("toy", "k1", ".txt").write_bytes(lzma.compress(b"ok:shipped"))
    toy = Text()
    assert toy.run() == "shipped"
    assert toy.builds == 0
    assert (tmp_path / "cache" / "toy-k1.txt").read_text() == "ok:shipped"  # in the cache from now on


@pytest.mark.parametrize("content", [b"not xz at all", lzma.compress(b"garbage"), b""], ids=["not-xz", "bad", "empty"])
def test_a_bad_prebuilt_entry_costs_a_build_not_an_error(toy_prebuilt, tmp_path, content):
    cache.prebuilt_file("toy", "k1", ".txt").write_bytes(content)
    toy = Text()
    assert toy.run() == "built"
    assert toy.builds == 1
    assert (tmp_path / "cache" / "toy-k1.txt").read_text() == "ok:built"
