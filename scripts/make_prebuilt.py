#!/usr/bin/env python
"""Make the package's prebuilt cache entries (``fapstream/data/prebuilt``): what a fresh install's first play on
the built-in head would otherwise build on its critical path (the head, its default bank, their ambient
occlusion), so that first play costs about what a warm one does (issue 26; ``scripts/bench_play.py`` measures it).

A play of ``samples/smile.fap`` on the built-in head into an empty cache, with the existing prebuilt entries
out of the way, then every entry it wrote, xz-compressed under its own name (:func:`fapstream.util.cache.cached`
looks there on a miss). Entries are keyed by the content of their inputs, so run this again whenever
``tests/test_prebuilt.py`` says they are stale (the head generator, the bank code, the default recipes or the
renderer's occlusion bake changed). Usage: ``python scripts/make_prebuilt.py``.
"""

from __future__ import annotations

import lzma
import os
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
KINDS = ("head", "bank", "ao")  # the entries a first play on the built-in head builds


def main() -> int:
    with tempfile.TemporaryDirectory() as tmp:
        os.environ["FAPSTREAM_CACHE"] = os.path.join(tmp, "cache")
        sys.path.insert(0, str(ROOT))
        import fapstream
        from fapstream.util import cache

        out = cache.PREBUILT_DIR
        cache.PREBUILT_DIR = Path(tmp) / "no-prebuilt"  # build everything afresh
        fapstream.play(ROOT / "samples" / "smile.fap", os.path.join(tmp, "first.png"), frames="0:1")
        made = sorted(p for p in cache.cache_dir().iterdir() if p.is_file() and p.name.split("-")[0] in KINDS)
        kinds = {p.name.split("-")[0] for p in made}
        if kinds != set(KINDS):
            raise SystemExit(f"expected cache entries of {', '.join(KINDS)}, the play made {[p.name for p in made]}")
        out.mkdir(parents=True, exist_ok=True)
        for old in out.glob("*" + cache.PREBUILT_SUFFIX):
            old.unlink()
        for p in made:
            dst = out / (p.name + cache.PREBUILT_SUFFIX)
            dst.write_bytes(lzma.compress(p.read_bytes(), preset=9 | lzma.PRESET_EXTREME))
            print(f"{dst.relative_to(ROOT)}: {p.stat().st_size / 1e6:.1f} MB -> {dst.stat().st_size / 1e6:.2f} MB")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
