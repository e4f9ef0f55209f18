#!/usr/bin/env python
"""Time building banks: the default bank from nothing (head build + recipes), from a cached head, and
a load of the cached bank; the same for ICT-FaceKit when ../shared is present.

Usage: python scripts/bench_bank.py. A temporary cache folder is used, so the user's cache stays.
"""

from __future__ import annotations

import os
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
ICT = ROOT.parent / "shared" / "facebanks" / "ict-facekit"


def timed(fn):
    """(result, seconds) of one call."""
    t = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - t


def main() -> None:
    """Print the timings."""
    with tempfile.TemporaryDirectory() as tmp:
        os.environ["FAPSTREAM_CACHE"] = tmp
        from fapstream.bank import sources
        from fapstream.bank.bank import build_bank
        from fapstream.head import build as head

        bank, cold = timed(lambda: sources.load_bank("default"))
        print(f"default bank ({bank.K} entries, {bank.V} vertices), nothing cached: {cold:6.2f} s "
              "(head build + bank build + cache writes)")
        head._memory.clear()
        sources._built_bank.cache_clear()
        rig, t_rig = timed(head.default_rig)
        _, t_build = timed(lambda: build_bank(rig, "default"))
        _, t_rigbank = timed(lambda: build_bank(rig, "rig"))
        print(f"  head from the disk cache {t_rig:6.3f} s, key-expression bank build {t_build:6.3f} s, "
              f"rig bank build {t_rigbank:6.3f} s")
        head._memory.clear()
        sources._built_bank.cache_clear()
        _, warm = timed(lambda: sources.load_bank("default"))
        print(f"default bank, cached: {warm:6.3f} s")
        if (ICT / "generic_neutral_mesh.obj").is_file():
            spec = f"ict:{ICT}"
            b, t1 = timed(lambda: sources.load_bank(spec))
            sources._built_bank.cache_clear()
            _, t2 = timed(lambda: sources.load_bank(spec))
            print(f"ICT-FaceKit bank ({b.K} entries, {b.V} vertices): nothing cached {t1:6.2f} s, cached {t2:6.3f} s")


if __name__ == "__main__":
    main()
