#!/usr/bin/env python
"""Solver speed side by side on one core: frames/s of the fast weight-space GAs (the default, with its residual
step, beside the default before it), the literal mesh-averaging paper GA, and the baselines, on the same
FAP-encoded targets.

Usage: python scripts/bench_solvers.py [--frames N] [--bank default --bank ict:PATH ...]
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")  # one core, as the player's solve stage uses
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from fapstream.bank.encode import FapEncoder  # noqa: E402
from fapstream.bank.sources import load_bank  # noqa: E402
from fapstream.mpeg4.motion import FapToMotion  # noqa: E402
from fapstream.solvers.base import make_solver  # noqa: E402
from fapstream.solvers.evaluate import fap_targets  # noqa: E402
from fapstream.solvers.reference import literal_paper_ga  # noqa: E402


def targets(bank, n, seed=0):
    """n FAP-encoded targets of random sparse blends of the bank, one weight in three negative (so no bounded
    blend reproduces them and the residual step has work to do)."""
    rng = np.random.default_rng(seed)
    conv, enc = FapToMotion(bank.fp_ids, bank.fapu), FapEncoder(bank, rotations=False)
    out = []
    for i in range(n):
        w = np.zeros(bank.K)
        w[rng.choice(bank.K, 3, replace=False)] = rng.uniform(0.3, 0.9, 3) * [1, 1, -0.5]
        out.append(fap_targets(bank, conv, enc, i, bank.displacement(w)))
    return out


def rate(fn, items, repeat=1):
    """Items per second of fn over items (best of repeat)."""
    fn(items[0])  # compile / warm caches
    best = np.inf
    for _ in range(repeat):
        t = time.perf_counter()
        for it in items:
            fn(it)
        best = min(best, time.perf_counter() - t)
    return len(items) / best


def main() -> None:
    """Print the table."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=200)
    ap.add_argument("--bank", action="append")
    args = ap.parse_args()
    for spec in args.bank or ["default"]:
        bank = load_bank(spec)
        tg = targets(bank, args.frames)
        print(f"bank {spec}: K={bank.K}, V={bank.V}, {len(tg)} frames, ~{int(np.mean([t.mask.sum() for t in tg]))} "
              "constrained components")
        rows = []
        for name, opts in (("ga", {}), ("ga", {"residual": "bank"}), ("ga", {"regions": "4", "residual": "off"}),
                           ("ga", {"regions": "off"}), ("ga-paper", {}), ("nnls", {}), ("rbf", {})):
            s = make_solver(name, bank, seed=0, **opts)
            label = name + ("".join(f" {k}={v}" for k, v in opts.items()) or
                            f" (regions {s.layout if s.regions else 'off'}, residual "
                            f"{s.residual_step.mode if s.residual_step else 'off'})")
            if name == "ga" and opts == {"regions": "4", "residual": "off"}:
                label += " (the default before)"
            rows.append((label, rate(s.solve, tg, repeat=3)))
            if name == "ga" and not opts and s.residual_step is not None and s.residual_step.adds_field:
                coef = next(c for c in (s.solve(t).coef for t in tg) if c is not None)
                rows.append(("  its smooth field made into vertices (render side, per frame)",
                             rate(lambda c, s=s: s.field(c, np.float32), [coef] * 50, repeat=3)))
        paper = make_solver("ga-paper", bank, seed=0)

        def literal(t, bank=bank, paper=paper):
            prob = paper.problem(t, t.mask)
            literal_paper_ga(bank, prob, paper.draw(paper.R), paper.movable, paper.R, paper.wcap)

        lit = rate(literal, tg[: max(3, args.frames // 20)])
        rows.append(("ga-paper literal (whole meshes)", lit))
        fast = dict(rows)["ga-paper (regions 4, residual off)"]
        print(f"{'solver':<62} {'frames/s':>10} {'ms/frame':>9}")
        for label, r in rows:
            print(f"{label:<62} {r:>10.0f} {1000 / r:>9.3f}")
        print(f"fast ga-paper / literal = {fast / lit:.0f}x\n")


if __name__ == "__main__":
    main()
