#!/usr/bin/env python
"""First play on a fresh install against a warm one: what a user's very first play costs (issue 26).

Side by side in one run, the same clip played by ``python -m fapstream CLIP -o out.mp4 --size S --bank B -q``,
each time in a fresh process. Each run starts with every cache empty, as after ``pip install``: the bank cache
(a fresh FAPSTREAM_CACHE: the built-in head, its bank, their ambient occlusion, unpacked from the package's
prebuilt entries where it has them) and numba's kernel cache (a fresh NUMBA_CACHE_DIR):

- ``first``: both caches empty: the player runs the numpy mirrors of the kernels and starts the one
  background compile;
- ``second``: straight after, on the same cache, while that compile (usually) still runs: a user's
  immediate second play;
- ``warm``: on the same cache once the compile has finished: the compiled kernels, loaded from the cache;
- ``warm_busy``: on a warm cache while a background compile (of another empty cache) runs beside it: how
  much the compile slows a play.

The goal is ``first / warm <= 1.5``. Then the per-frame cost of the kernels on each path (in this process):
the ``ga`` and ``ga-paper`` solves and the float32 blend a renderer asks for.

Usage: python scripts/bench_firstrun.py [--runs N] [--size WxH] [--bank SPEC ...] [--fap CLIP]
(by default the first 100 frames of samples/speech.fap, the built-in bank, and ICT-FaceKit when it is at
/work/shared/facebanks/ict-facekit).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
ICT = Path("/work/shared/facebanks/ict-facekit")


def make_clip(path: str, frames: int = 100) -> str:
    """The first ``frames`` frames of the samples, back to back (renumbered), as a .fap at ``path``."""
    from fapstream.mpeg4 import FapFrame, read_fap, write_fap

    pool = []
    for name in ("speech", "smile", "blink_turn", "surprise", "expressions", "visemes"):
        pool += read_fap(ROOT / "samples" / f"{name}.fap").frames
    write_fap(path, [FapFrame(i, f.mask, f.values, f.viseme, f.expression) for i, f in enumerate(pool[:frames])],
              25, name="firstrun")
    return path


def _env(numba_cache: str | None = None, cache: str | None = None) -> dict:
    env = dict(os.environ)
    env.pop("FAPSTREAM_KERNELS", None)  # the default, auto: what a user gets
    if numba_cache is not None:
        env["NUMBA_CACHE_DIR"] = numba_cache
    if cache is not None:
        env["FAPSTREAM_CACHE"] = cache
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(ROOT), env.get("PYTHONPATH")) if p)
    return env


def _python(code: str, env: dict) -> None:
    r = subprocess.run([sys.executable, "-c", code], env=env, cwd=ROOT, capture_output=True, text=True)
    if r.returncode != 0:
        raise SystemExit(f"failed: {code}\n{r.stderr[-3000:]}")


def play_seconds(fap: str, out: str, size: str, bank: str, numba_cache: str, cache: str | None = None) -> float:
    """Wall-clock seconds of one ``fapplay`` in a fresh process, start-up included (what a user waits)."""
    cmd = [sys.executable, "-m", "fapstream", fap, "-o", out, "--size", size, "--bank", bank, "-q"]
    t = time.perf_counter()
    r = subprocess.run(cmd, env=_env(numba_cache, cache), cwd=ROOT, capture_output=True, text=True)
    dt = time.perf_counter() - t
    if r.returncode != 0:
        raise SystemExit(f"fapplay failed:\n{r.stderr[-3000:]}")
    return dt


class _Cache:
    """A numba cache folder, seen through fapstream.solvers.jit (which reads NUMBA_CACHE_DIR when asked)."""

    def __init__(self, folder: str):
        self.folder = folder

    def _call(self, fn, *args):
        from fapstream.solvers import jit

        old = os.environ.get("NUMBA_CACHE_DIR")
        os.environ["NUMBA_CACHE_DIR"] = self.folder
        try:
            return getattr(jit, fn)(*args)
        finally:
            if old is None:
                os.environ.pop("NUMBA_CACHE_DIR")
            else:
                os.environ["NUMBA_CACHE_DIR"] = old

    def warm(self) -> bool:
        """Whether the marker of a finished compile of the current kernels is there."""
        return self._call("marker_path").is_file()

    def compiling(self) -> bool:
        """Whether a background compile holds this folder's lock."""
        return self._call("background_running")

    def wait(self, timeout: float = 1800.0) -> float:
        """Wait for its background compile to finish; returns the seconds waited."""
        t = time.perf_counter()
        if not self._call("wait_for_background", timeout):
            raise SystemExit(f"the background compile in {self.folder} did not finish in {timeout:.0f} s")
        return time.perf_counter() - t

    def start_compile(self) -> int | None:
        """Start a background compile into this folder (as a cold play would)."""
        return self._call("start_background_compile")


def measure(fap_path: str, size: str = "640x480", bank: str = "default", runs: int = 3) -> dict:
    """Play fap_path first on empty caches (bank and kernels), then again while its background compile runs,
    then warm; and warm beside a running compile. ``runs`` repetitions (each with its own empty caches);
    medians reported.

    Returns seconds per run and the medians and ratios (``ratio`` = first / warm, the goal is <= 1.5).
    """
    fap_path = os.fspath(fap_path)
    with tempfile.TemporaryDirectory(prefix="fapstream-firstrun-") as tmp:
        out = os.path.join(tmp, "out.mp4")
        # a reference with every cache warm: the bank cache, and the kernels compiled
        warm_bank = os.path.join(tmp, "bank-warm")
        _python(f"from fapstream.bank.sources import load_bank; load_bank({bank!r})", _env(cache=warm_bank))
        warm_ref = _Cache(os.path.join(tmp, "warm"))
        env = _env(warm_ref.folder)
        env["FAPSTREAM_KERNELS"] = "compiled"
        _python("from fapstream.solvers import jit; jit.compile_into_cache()", env)
        play_seconds(fap_path, out, size, bank, warm_ref.folder, warm_bank)  # disk caches, ffmpeg, GL: all warm
        rows = []
        for i in range(runs):
            cold = _Cache(os.path.join(tmp, f"cold-{i}"))
            fresh = os.path.join(tmp, f"bank-{i}")  # this run's bank cache: empty for its first play
            row = {"first": play_seconds(fap_path, out, size, bank, cold.folder, fresh)}
            t_first_end = time.perf_counter()
            row["compiling_after_first"] = cold.compiling()
            row["second_cache_warm"] = cold.warm()
            row["second"] = play_seconds(fap_path, out, size, bank, cold.folder, fresh)
            row["compiling_after_second"] = cold.compiling()
            cold.wait()
            row["compile_done_s_after_first"] = time.perf_counter() - t_first_end
            row["warm_cache_warm"] = cold.warm()
            row["warm"] = play_seconds(fap_path, out, size, bank, cold.folder, fresh)
            busy = _Cache(os.path.join(tmp, f"busy-{i}"))
            row["busy_compile_started"] = busy.start_compile() is not None
            row["warm_busy"] = play_seconds(fap_path, out, size, bank, warm_ref.folder, warm_bank)
            row["compiling_after_warm_busy"] = busy.compiling()
            busy.wait()
            rows.append(row)
    med = {k: statistics.median(r[k] for r in rows) for k in ("first", "second", "warm", "warm_busy")}
    return {"fap": fap_path, "size": size, "bank": bank, "runs": rows, "median": med,
            "ratio": med["first"] / med["warm"], "ratio_vs_warm_busy": med["first"] / med["warm_busy"],
            "ratio_second": med["second"] / med["warm"]}


def kernel_costs(fap_path: str, bank: str = "default", repeat: int = 3) -> dict:
    """ms per frame of the ga and ga-paper solves and of the float32 blend, compiled and numpy (best of repeat)."""
    import numpy as np

    from fapstream.bank.sources import load_bank
    from fapstream.mpeg4 import read_fap
    from fapstream.mpeg4.motion import FapToMotion
    from fapstream.solvers import jit
    from fapstream.solvers.base import make_solver

    b = load_bank(bank)
    conv = FapToMotion(b.fp_ids, b.fapu)
    targets = [conv(f) for f in read_fap(fap_path).frames]
    out: dict = {}
    weights = {}
    try:
        for path in ("compiled", "numpy"):
            jit.use(path)
            for name in ("ga", "ga-paper"):
                best = float("inf")
                for _ in range(repeat):
                    s = make_solver(name, b, seed=0)
                    t = time.perf_counter()
                    ws = [s.solve(x).weights for x in targets]
                    best = min(best, time.perf_counter() - t)
                out[f"{name} {path}"] = 1e3 * best / len(targets)
                weights[name, path] = np.stack(ws)
            ws = list(weights["ga", path])
            view = make_solver("ga", b).bank  # the bank in the layout ga's weights blend with
            best = float("inf")
            for _ in range(repeat):
                t = time.perf_counter()
                for w in ws:
                    view.positions(w, np.float32)
                best = min(best, time.perf_counter() - t)
            out[f"blend {path}"] = 1e3 * best / len(ws)
    finally:
        jit.use("compiled")
    out["identical"] = all(np.array_equal(weights[n, "compiled"], weights[n, "numpy"]) for n in ("ga", "ga-paper"))
    return out


def main() -> None:
    """Print the table."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--size", default="640x480")
    ap.add_argument("--bank", action="append", help="bank spec (repeatable; default: default, and ict if present)")
    ap.add_argument("--fap", help="the clip (default: the first 100 frames of the samples)")
    ap.add_argument("--json", help="also write the results here")
    args = ap.parse_args()
    banks = args.bank or ["default"] + ([f"ict:{ICT}"] if (ICT / "generic_neutral_mesh.obj").is_file() else [])
    results = []
    with tempfile.TemporaryDirectory() as tmp:
        fap = args.fap or make_clip(os.path.join(tmp, "clip100.fap"), 100)
        for spec in banks:
            res = measure(fap, args.size, spec, args.runs)
            res["kernels_ms_per_frame"] = kernel_costs(fap, spec)
            results.append(res)
            m = res["median"]
            print(f"bank {spec}, {args.size}, {args.runs} run(s), medians (seconds, start-up included):")
            print(f"  first (every cache empty)           {m['first']:6.2f}")
            print(f"  second (background compile running) {m['second']:6.2f}   ratio to warm {res['ratio_second']:.2f}")
            print(f"  warm (compile finished)             {m['warm']:6.2f}")
            print(f"  warm beside a background compile    {m['warm_busy']:6.2f}")
            print(f"  first / warm = {res['ratio']:.2f} (goal <= 1.5); first / warm beside a compile = "
                  f"{res['ratio_vs_warm_busy']:.2f}")
            for r in res["runs"]:
                print(f"    run: first {r['first']:.2f}  second {r['second']:.2f} (compile running: "
                      f"{r['compiling_after_first']}/{r['compiling_after_second']})  warm {r['warm']:.2f}  "
                      f"warm_busy {r['warm_busy']:.2f}  compile finished {r['compile_done_s_after_first']:.1f} s "
                      "after the first play")
            k = res["kernels_ms_per_frame"]
            print("  kernels, ms per frame:   compiled    numpy")
            for name in ("ga", "ga-paper", "blend"):
                print(f"    {name:<22}{k[f'{name} compiled']:9.2f}{k[f'{name} numpy']:9.2f}")
            print(f"    identical weights: {k['identical']}\n")
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=2) + "\n")


if __name__ == "__main__":
    main()
