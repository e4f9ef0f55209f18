"""The disk-cache helper (fapstream.util.cache.cached) and the three caches built on it: head, ICT meshes, banks."""

from __future__ import annotations

import dataclasses
import errno
import logging
import os
import shutil
from pathlib import Path

import numpy as np
import pytest
from toyface import toy_rig

from fapstream.bank import sources
from fapstream.head import build as head
from fapstream.importers import ict
from fapstream.util import cache
from fapstream.util.cache import cache_file, cached

TINY = Path(__file__).resolve().parent / "data" / "tinyrig"


@pytest.fixture
def folder(tmp_path, monkeypatch) -> Path:
    """An empty cache folder that FAPSTREAM_CACHE points at, with no prebuilt entries (tests/test_prebuilt.py)."""
    d = tmp_path / "cache"
    d.mkdir()
    monkeypatch.setenv("FAPSTREAM_CACHE", str(d))
    monkeypatch.setattr(cache, "PREBUILT_DIR", tmp_path / "no-prebuilt")
    return d


class Text:
    """A toy cache: build/save/load of a string, counting builds."""

    def __init__(self, value: str = "built"):
        self.value = value
        self.builds = 0

    def build(self) -> str:
        self.builds += 1
        return self.value

    @staticmethod
    def save(value: str, path: str) -> None:
        Path(path).write_text("ok:" + value)

    @staticmethod
    def load(path: Path) -> str:
        text = path.read_text()
        if not text.startswith("ok:"):
            raise ValueError("not a cache file")
        return text[3:]

    def run(self, **kw) -> str:
        return cached("toy", "k1", self.build, self.save, self.load, suffix=".txt", **kw)


def _names(d: Path) -> list[str]:
    return sorted(p.name for p in d.iterdir())


# ----- the helper ---------------------------------------------------------------------------------------


def test_built_once_then_loaded(folder):
    t = Text()
    assert t.run() == "built"
    assert t.builds == 1
    assert _names(folder) == ["toy-k1.txt"] == [cache_file("toy", "k1", ".txt").name]
    t.value = "other"
    assert t.run() == "built"
    assert t.builds == 1  # from the file, not rebuilt


@pytest.mark.parametrize("content", [b"garbage", b"", b"\x00\xff" * 10], ids=["text", "empty", "binary"])
def test_damaged_file_is_rebuilt_and_rewritten(folder, caplog, content):
    (folder / "toy-k1.txt").write_bytes(content)
    t = Text()
    with caplog.at_level(logging.INFO, logger="fapstream.util.cache"):
        assert t.run() == "built"
    assert t.builds == 1
    assert (folder / "toy-k1.txt").read_text() == "ok:built"
    rec = [r for r in caplog.records if "rebuilding toy cache" in r.getMessage()]
    assert rec
    assert rec[0].levelno == logging.INFO
    assert "toy-k1.txt" in rec[0].getMessage()


def test_read_only_folder_builds_in_memory(folder, monkeypatch, caplog):
    folder.chmod(0o555)
    if os.geteuid() == 0:  # root writes through mode bits: refuse writes to the folder as a read-only mount would
        real = os.access
        monkeypatch.setattr(os, "access", lambda p, mode, *a, **k: (False if mode & os.W_OK and
                                                                    os.path.abspath(p) == str(folder)
                                                                    else real(p, mode, *a, **k)))
    try:
        t = Text()
        with caplog.at_level(logging.INFO, logger="fapstream.util.cache"):
            assert t.run() == "built"
            assert t.run() == "built"
        assert t.builds == 2
        assert _names(folder) == []
        assert any("could not write toy cache" in r.getMessage() and r.levelno == logging.INFO for r in caplog.records)
    finally:
        folder.chmod(0o755)


def test_missing_folder_builds_in_memory(tmp_path, monkeypatch, caplog):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    monkeypatch.setenv("FAPSTREAM_CACHE", str(blocker / "sub"))  # cannot be created: a file is in the way
    t = Text()
    with caplog.at_level(logging.INFO, logger="fapstream.util.cache"):
        assert t.run() == "built"
    assert t.builds == 1
    assert blocker.read_text() == "x"
    assert any("no usable cache folder for toy" in r.getMessage() and r.levelno == logging.INFO
               for r in caplog.records)


def test_full_disk_leaves_nothing_and_is_not_fatal(folder, caplog):
    def save(value, path):
        Path(path).write_text("half a fi")
        raise OSError(errno.ENOSPC, "No space left on device")

    with caplog.at_level(logging.INFO, logger="fapstream.util.cache"):
        assert cached("toy", "k1", lambda: "v", save, Text.load, suffix=".txt") == "v"
    assert _names(folder) == []
    assert any("no space left" in r.getMessage().lower() for r in caplog.records)


def test_a_save_bug_is_a_warning_not_a_failure(folder, caplog):
    def save(value, path):
        raise TypeError("bug")

    with caplog.at_level(logging.INFO, logger="fapstream.util.cache"):
        assert cached("toy", "k1", lambda: "v", save, Text.load, suffix=".txt") == "v"
    assert _names(folder) == []
    assert any(r.levelno == logging.WARNING and "TypeError: bug" in r.getMessage() for r in caplog.records)


def test_a_build_that_raises_leaves_no_file(folder):
    def build():
        raise RuntimeError("no rig here")

    with pytest.raises(RuntimeError, match="no rig here"):
        cached("toy", "k1", build, Text.save, Text.load, suffix=".txt")
    assert _names(folder) == []


def test_write_is_atomic_and_leaves_no_temporary(folder):
    final = folder / "toy-k1.npz"
    seen = []

    def save(value, path):
        # a process killed here leaves only the hidden temporary, never a half file at the final name
        assert not final.exists()
        assert Path(path).parent == folder
        assert Path(path).name.startswith(".")
        assert path.endswith(".npz")
        with open(path, "wb") as fh:
            np.savez(fh, x=value)
        seen.append(path)

    def load(path):
        with np.load(path) as z:
            return z["x"].copy()

    assert cached("toy", "k1", lambda: np.arange(3), save, load).tolist() == [0, 1, 2]
    assert _names(folder) == ["toy-k1.npz"]
    assert not os.path.exists(seen[0])
    assert cached("toy", "k1", lambda: None, save, load).tolist() == [0, 1, 2]  # loaded, not built


def test_prune_removes_older_files_of_the_kind_only(folder):
    for name in ("toy-old1.txt", "toy-old2.txt", "toy-sub-k1.txt", "toy-old.npz", "other-k1.txt", ".toy-k1.part-1.txt"):
        (folder / name).write_text("ok:x")
    assert Text().run(prune=True) == "built"
    # a longer kind (toy-sub), another suffix, another kind and foreign hidden files stay
    assert _names(folder) == [".toy-k1.part-1.txt", "other-k1.txt", "toy-k1.txt", "toy-old.npz", "toy-sub-k1.txt"]


def test_bad_names_are_refused(folder):
    with pytest.raises(ValueError, match="may not hold '-'"):
        cached("toy", "a-b", lambda: 1, Text.save, Text.load, prune=True)
    for kind, key in (("toy", "../x"), ("", "k"), (".hidden", "k"), ("toy", "")):
        with pytest.raises(ValueError, match="cache (kind|key)"):
            cache_file(kind, key)


def test_util_imports_only_errors():
    # fapstream.util is the bottom layer
    text = Path(cache.__file__).read_text()
    imports = [line.split()[1] for line in text.splitlines() if line.startswith("from ..") or line.startswith("from .")]
    assert set(imports) <= {"..errors", ".atomic"}


# ----- the callers --------------------------------------------------------------------------------------


def _spy(monkeypatch, module) -> list[str]:
    """Record the kinds the module passes to the helper."""
    kinds = []

    def spy(kind, key, *a, **k):
        kinds.append(kind)
        return cached(kind, key, *a, **k)

    monkeypatch.setattr(module, "cached", spy)
    return kinds


def test_head_cache_uses_the_helper(folder, monkeypatch):
    key = head.generator_key()
    toy = toy_rig()
    toy = dataclasses.replace(toy, eye_vertices={"L": np.array([0]), "R": np.array([1])},
                              eye_centres={"L": np.zeros(3), "R": np.ones(3)},
                              meta={**toy.meta, "generator_key": key})
    kinds = _spy(monkeypatch, head)
    monkeypatch.setattr(head, "_memory", {})
    monkeypatch.setattr(head, "build_head_rig", lambda: toy)
    (folder / "head-0123456789abcdef.npz").write_bytes(b"an older generator's cache")
    rig = head.default_rig()
    assert kinds == ["head"]
    assert _names(folder) == [f"head-{key}.npz"] == [head.cache_path().name]
    assert rig.neutral.flags.writeable is False  # the in-memory copy is still the frozen shared one
    assert head.default_rig() is rig
    assert kinds == ["head"]  # memory first
    monkeypatch.setattr(head, "_memory", {})

    def no_build():
        raise AssertionError("built although cached")

    monkeypatch.setattr(head, "build_head_rig", no_build)
    again = head.default_rig()
    assert np.array_equal(again.neutral, toy.neutral)
    assert again.fp == toy.fp


def test_head_without_disk_skips_the_cache(folder, monkeypatch):
    kinds = _spy(monkeypatch, head)
    monkeypatch.setattr(head, "_memory", {})
    monkeypatch.setattr(head, "build_head_rig", toy_rig)
    head.default_rig(use_disk=False)
    assert kinds == []
    assert _names(folder) == []


def test_ict_cache_uses_the_helper(ict_dir, folder, tmp_path, monkeypatch):
    src_dir = tmp_path / "ict"
    src_dir.mkdir()
    shutil.copy(ict_dir / ict.NEUTRAL_NAME, src_dir / ict.NEUTRAL_NAME)
    shutil.copy(ict_dir / ict.NEUTRAL_NAME, src_dir / "browDown_L.obj")  # a shape that does not move: enough here
    kinds = _spy(monkeypatch, ict)
    first = ict.load_ict_meshes(src_dir)
    src = ict.find_sources(src_dir)
    name = cache_file(ict.cache_kind(src), ict.cache_key(src)).name
    assert name.startswith("ict-meshes-")
    assert _names(folder) == [name]
    assert kinds == [ict.cache_kind(src)]
    monkeypatch.setattr(ict, "parse_sources", lambda s: (_ for _ in ()).throw(AssertionError("parsed")))
    warm = ict.load_ict_meshes(src_dir)
    assert np.array_equal(warm.neutral.vertices, first.neutral.vertices)
    assert set(warm.shapes) == {"browDown_L"}
    # a changed source is a new key; the rebuild prunes the entry of the old version
    monkeypatch.undo()
    monkeypatch.setenv("FAPSTREAM_CACHE", str(folder))
    os.utime(src_dir / "browDown_L.obj", ns=(1, 1))
    ict.load_ict_meshes(src_dir)
    names = _names(folder)
    assert len(names) == 1
    assert names != [name]
    assert names[0].startswith(ict.cache_kind(src) + "-")
    # cache=False bypasses the cache entirely
    kinds = _spy(monkeypatch, ict)
    ict.load_ict_meshes(src_dir, cache=False)
    assert kinds == []


def test_bank_cache_uses_the_helper(folder, monkeypatch):
    sources._built_bank.cache_clear()
    try:
        kinds = _spy(monkeypatch, sources)
        bank = sources.load_bank(f"dir:{TINY}")
        names = _names(folder)
        assert kinds == ["bank"]
        assert len(names) == 1
        assert names[0].startswith("bank-")
        assert names[0].endswith(".npz")
        assert sources.load_bank(f"dir:{TINY}") is bank
        assert kinds == ["bank"]  # the in-memory lru_cache first
        sources._built_bank.cache_clear()

        def no_build(*a, **k):
            raise AssertionError("built although cached")

        monkeypatch.setattr(sources, "build_bank", no_build)
        again = sources.load_bank(f"dir:{TINY}")
        assert again.labels == bank.labels
        assert np.array_equal(again.disp, bank.disp)
        (folder / names[0]).write_bytes(b"damaged")
        sources._built_bank.cache_clear()
        with pytest.raises(AssertionError, match="built although cached"):  # damaged: it rebuilds
            sources.load_bank(f"dir:{TINY}")
    finally:
        sources._built_bank.cache_clear()
