"""Time the built-in head rig: a cold build (no cache) and a load from the disk cache.

Usage: .venv/bin/python scripts/bench_head.py [--repeat N]
The disk cache used here is a temporary folder, so the user's cache is left alone.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time

from fapstream.head import build as head


def main() -> int:
    """Print cold-build and cached-load times of the built-in head."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=1, help="cold builds to time (best is reported)")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        os.environ["FAPSTREAM_CACHE"] = tmp
        cold = []
        for _ in range(max(args.repeat, 1)):
            t = time.perf_counter()
            rig = head.build_head_rig()
            cold.append(time.perf_counter() - t)
        head._memory.clear()
        t = time.perf_counter()
        head.default_rig()  # no file yet: builds and writes the cache
        first = time.perf_counter() - t
        head._memory.clear()
        t = time.perf_counter()
        head.default_rig()
        load = time.perf_counter() - t
        t = time.perf_counter()
        head.default_rig()
        mem = time.perf_counter() - t
        size = head.cache_path().stat().st_size
    print(f"vertices {rig.n_vertices}, triangles {len(rig.faces)}, targets {len(rig.targets)}, FPs {len(rig.fp)}")
    print(f"cold build (no cache):      {min(cold):7.3f} s")
    print(f"first default_rig (+write): {first:7.3f} s")
    print(f"cached load from disk:      {load * 1000:7.1f} ms  ({size / 1e6:.1f} MB)")
    print(f"in-memory default_rig:      {mem * 1e6:7.1f} us")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
