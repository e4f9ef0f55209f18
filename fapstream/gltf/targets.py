"""Morph targets of a bank: one per bank entry, or one per entry and solving region.

A solver that works per region gives each region its own weights (``(R, K)``), and the player blends
them with the bank's soft region weights ``rho (V, R)`` (rows sum to 1). A glTF morph target has one
weight, so region-split targets are ``rho[:, r] * disp[k]``: with weight ``w[r, k]`` on each, their sum
is exactly the player's blend. Whole-face solutions (``R = 1``) play on split targets too (every region
of an entry gets the same weight, and the region weights sum to 1). Targets that are zero everywhere
(an entry that never moves a region) are left out.

A clip's asset carries only the targets its animation *uses* (:meth:`TargetLayout.used`): a target whose
weight stays within :data:`USED_WEIGHT` of zero on every frame is left out, with its column of the animation's
weights, so leaving it out moves no vertex by more than ``USED_WEIGHT`` times the target's largest delta (a
millionth of it). A bank export and a weights-only clip keep every target: clips stream onto those by name.

Bounds, checked before any delta is made: at most :data:`MAX_TARGETS` candidate targets (entries x regions,
or entries), so a small bank file with many regions cannot ask for gigabytes of deltas; and at least one
visible part with faces (:func:`drawn_parts`), since an asset without primitives shows nothing.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..bank.bank import Bank
from ..errors import ConfigError
from ..util.text import shorten

SPLIT, WHOLE = "split", "whole"
LAYOUTS = (SPLIT, WHOLE)
MAX_TARGETS = 4096  # morph targets of one asset (entries x regions): engines and viewers slow down long before
USED_WEIGHT = 1e-6  # a clip uses a target whose |weight| exceeds this on some frame


@dataclass(frozen=True)
class TargetLayout:
    """The morph targets of an asset: N targets, each a bank entry (in one region, or the whole face)."""

    names: tuple[str, ...]  # (N,) e.g. "joy_high@upper_left", or "joy_high" for whole entries
    entry: np.ndarray  # (N,) int64 bank entry of each target
    region: np.ndarray  # (N,) int64 region column of the bank's region weights, -1 for a whole entry
    layout: str  # SPLIT or WHOLE

    def __len__(self) -> int:
        return len(self.names)

    def weights(self, solved: np.ndarray) -> np.ndarray:
        """(F, N) float32 target weights of (F, R, K) solved weights (R = 1: whole-face solutions)."""
        w = np.asarray(solved, np.float32)
        if w.ndim != 3:
            raise ConfigError(f"solved weights must be (frames, R, K), got {w.shape}")
        if self.layout == WHOLE:
            if w.shape[1] != 1:
                raise ConfigError(f"whole-entry targets play whole-face solutions only; these have {w.shape[1]} "
                                  "regions (export with split targets)")
            return w[:, 0, self.entry]
        rows = np.zeros(len(self), np.int64) if w.shape[1] == 1 else self.region
        return w[:, rows, self.entry]

    def used(self, solved: np.ndarray) -> "TargetLayout":
        """The targets whose weight in the (F, R, K) solved weights exceeds :data:`USED_WEIGHT` in magnitude on some
        frame, in the same order (possibly none)."""
        keep = np.abs(self.weights(solved)).max(axis=0) > USED_WEIGHT
        return TargetLayout(tuple(n for n, k in zip(self.names, keep, strict=True) if k), self.entry[keep],
                            self.region[keep], self.layout)

    def delta(self, n: int, field: np.ndarray, rho: np.ndarray, rows: np.ndarray | None = None) -> np.ndarray:
        """(V, 3) float32 delta of target ``n`` from a per-entry field (K, V, 3) and the region weights ``rho``
        (V, R) float32, split by region like the target; ``rows``: only those vertices. One target at a time,
        so an export holds the bank and its output, never every target's full-mesh delta."""
        k, r = int(self.entry[n]), int(self.region[n])
        d = field[k] if rows is None else field[k][rows]
        if r < 0:
            return np.asarray(d, np.float32)
        w = rho[:, r] if rows is None else rho[rows, r]
        return (d * w[:, None]).astype(np.float32, copy=False)


def drawn_parts(bank: Bank, materials=None) -> list[tuple[int, str, object, np.ndarray]]:
    """(part index, name, material, triangles (T, 3)) of every visible part with faces, as the renderer draws
    them; ConfigError when there is none (hidden parts such as the cornea are left out)."""
    from ..render.materials import material_for

    face_part = bank.face_part if bank.face_part is not None else np.zeros(len(bank.faces), np.int64)
    out = []
    for p, name in enumerate(bank.part_names):
        m = material_for(name, materials)
        tris = bank.faces[face_part == p]
        if m.visible and len(tris):
            out.append((p, name, m, tris))
    if not out:
        raise ConfigError(f"bank {shorten(bank.name)!r}: nothing to draw: every part is hidden or has no faces, so a "
                          "glTF asset of it would have no primitives (expected a visible part with triangles)")
    return out


def target_layout(bank: Bank, layout: str = SPLIT) -> TargetLayout:
    """The targets of ``bank`` in ``layout`` (SPLIT: entry x region, WHOLE: entries), zero targets left out."""
    if layout not in LAYOUTS:
        raise ConfigError(f"morph target layout {layout!r}: choose one of {', '.join(LAYOUTS)}")
    if bank.K == 0:
        raise ConfigError(f"bank {shorten(bank.name)!r} has no entries: there is nothing to export as morph targets")
    R = bank.regions.shape[1]
    if R == 0:
        raise ConfigError(f"bank {shorten(bank.name)!r}: region layout {shorten(bank.layout)} has no regions; expected "
                          "at least one")
    whole = layout == WHOLE or R == 1
    candidates = bank.K if whole else bank.K * R
    if candidates > MAX_TARGETS:
        raise ConfigError(f"bank {shorten(bank.name)!r}: {bank.K:,} entries x {R:,} regions make {candidates:,} "
                          f"morph targets; expected at most {MAX_TARGETS:,} (choose a layout with fewer regions, or "
                          "whole-entry targets)")
    drawn_parts(bank)
    moves = np.zeros((bank.K, bank.V), bool)  # entry by entry: no temporary the size of every entry at once
    for k in range(bank.K):
        moves[k] = np.any(bank.disp[k] != 0, axis=1)
    names, entry, region = [], [], []
    if whole:
        for k, label in enumerate(bank.labels):
            if moves[k].any():
                names.append(label), entry.append(k), region.append(-1)
        layout = WHOLE
    else:
        touched = moves.astype(np.float32) @ (np.asarray(bank.regions) > 0).astype(np.float32) > 0  # (K, R)
        for k, label in enumerate(bank.labels):
            for r, rname in enumerate(bank.region_names):
                if touched[k, r]:
                    names.append(f"{label}@{rname}"), entry.append(k), region.append(r)
    if not names:
        raise ConfigError(f"bank {shorten(bank.name)!r}: every entry equals the neutral; there is nothing to export")
    return TargetLayout(tuple(names), np.array(entry, np.int64), np.array(region, np.int64), layout)
