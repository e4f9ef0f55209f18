"""Morph targets of a bank: one per bank entry, or one per entry and solving region.

A solver that works per region gives each region its own weights (``(R, K)``), and the player blends
them with the bank's soft region weights ``rho (V, R)`` (rows sum to 1). A glTF morph target has one
weight, so region-split targets are ``rho[:, r] * disp[k]``: with weight ``w[r, k]`` on each, their sum
is exactly the player's blend. Whole-face solutions (``R = 1``) play on split targets too (every region
of an entry gets the same weight, and the region weights sum to 1). Targets that are zero everywhere
(an entry that never moves a region) are left out.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..bank.bank import Bank
from ..errors import ConfigError

SPLIT, WHOLE = "split", "whole"
LAYOUTS = (SPLIT, WHOLE)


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

    def deltas(self, bank: Bank, field: np.ndarray) -> np.ndarray:
        """(N, V, 3) float32 per-target deltas of a per-entry field (K, V, 3), split by region like the targets."""
        out = np.empty((len(self), bank.V, 3), np.float32)
        rho = np.asarray(bank.regions, np.float32)
        for n, (k, r) in enumerate(zip(self.entry, self.region, strict=True)):
            out[n] = field[k] if r < 0 else field[k] * rho[:, r, None]
        return out


def target_layout(bank: Bank, layout: str = SPLIT) -> TargetLayout:
    """The targets of ``bank`` in ``layout`` (SPLIT: entry x region, WHOLE: entries), zero targets left out."""
    if layout not in LAYOUTS:
        raise ConfigError(f"morph target layout {layout!r}: choose one of {', '.join(LAYOUTS)}")
    if bank.K == 0:
        raise ConfigError(f"bank {bank.name!r} has no entries: there is nothing to export as morph targets")
    moves = np.abs(bank.disp).max(axis=2) > 0  # (K, V)
    names, entry, region = [], [], []
    if layout == WHOLE or bank.regions.shape[1] == 1:
        for k, label in enumerate(bank.labels):
            if moves[k].any():
                names.append(label), entry.append(k), region.append(-1)
        layout = WHOLE
    else:
        inside = np.asarray(bank.regions) > 0  # (V, R)
        for k, label in enumerate(bank.labels):
            for r, rname in enumerate(bank.region_names):
                if (moves[k] & inside[:, r]).any():
                    names.append(f"{label}@{rname}"), entry.append(k), region.append(r)
    if not names:
        raise ConfigError(f"bank {bank.name!r}: every entry equals the neutral; there is nothing to export")
    return TargetLayout(tuple(names), np.array(entry, np.int64), np.array(region, np.int64), layout)
