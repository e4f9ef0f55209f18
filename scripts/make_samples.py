#!/usr/bin/env python
"""Write the sample .fap streams in samples/ (deterministic; rerun after changing a curve).

Each sample is a few seconds at 25 fps, in FAPU, written with fapstream's own 2.1 writer:
smile, surprise, speech (jaw and lips), blink_turn (eyelids, gaze, head yaw/pitch),
expressions (FAP 2) and visemes (FAP 1).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from fapstream.mpeg4.fapfile import Expression, FapFrame, Viseme, write_fap

FPS = 25


def ease(t: np.ndarray) -> np.ndarray:
    """Smooth 0 -> 1 -> 0 bump over t in [0, 1] (raised cosine)."""
    return 0.5 - 0.5 * np.cos(2 * np.pi * np.clip(t, 0, 1))


def hold_bump(n: int, rise: float = 0.25, fall: float = 0.25) -> np.ndarray:
    """0 -> 1, hold, -> 0 over n frames, with smooth ramps taking the given fractions."""
    t = np.linspace(0, 1, n)
    up = np.clip(t / rise, 0, 1)
    down = np.clip((1 - t) / fall, 0, 1)
    s = np.minimum(up, down)
    return s * s * (3 - 2 * s)


def frames_from(curves: dict[int, np.ndarray]) -> list[FapFrame]:
    """Frames from per-FAP value curves (FAPU), rounded to integers as the standard text format writes them."""
    n = len(next(iter(curves.values())))
    return [FapFrame.from_values(i, {k: float(np.round(v[i])) for k, v in curves.items()}) for i in range(n)]


def smile() -> list[FapFrame]:
    """Neutral -> smile -> neutral: lip corners up and out, cheeks lifted, lower lids up a little."""
    s = hold_bump(75)
    return frames_from({
        53: 140 * s, 54: 140 * s, 59: 260 * s, 60: 260 * s,  # outer lip corners: out, up
        6: 120 * s, 7: 120 * s, 12: 200 * s, 13: 200 * s,  # inner lip corners
        41: 160 * s, 42: 160 * s,  # cheek bones lift
        21: 120 * s, 22: 120 * s,  # lower eyelids rise (cheek raiser squint)
        55: -40 * s, 56: -40 * s, 57: 30 * s, 58: 30 * s,  # lips stretch thin
        52: -60 * s, 5: -40 * s,
    })


def surprise() -> list[FapFrame]:
    """Brows up, eyes wide, jaw dropped."""
    s = hold_bump(60, 0.2, 0.35)
    return frames_from({
        31: 260 * s, 32: 260 * s, 33: 300 * s, 34: 300 * s, 35: 240 * s, 36: 240 * s,
        19: -180 * s, 20: -180 * s,  # upper lids open wider
        3: 600 * s, 5: -420 * s, 52: -450 * s, 10: -380 * s, 11: -380 * s, 57: -400 * s, 58: -400 * s,
        4: -40 * s, 51: -40 * s,
        53: -40 * s, 54: -40 * s,  # lip corners come in a little (rounded open mouth)
    })


def speech() -> list[FapFrame]:
    """Speech-like jaw and lip motion: syllables at ~4 Hz, some rounded, some spread, a closure."""
    n = 100
    t = np.arange(n) / FPS
    rng = np.random.default_rng(7)
    syll = np.abs(np.sin(np.pi * 4.2 * t)) ** 1.5
    amp = 0.6 + 0.4 * rng.random(n // 6 + 2).repeat(6)[:n]
    jaw = 480 * syll * amp
    env = np.clip(np.minimum(t / 0.3, (t[-1] - t) / 0.3), 0, 1)  # start and end at rest
    jaw *= env
    rounding = np.clip(np.sin(2 * np.pi * 0.9 * t + 1.0), 0, 1) * env  # "oo"/"oh" stretches
    closure = np.exp(-((t - 2.0) / 0.06) ** 2)  # a /p/: lips pressed
    jaw *= 1 - closure
    return frames_from({
        3: jaw,
        5: -0.75 * jaw + 60 * closure, 52: -0.85 * jaw + 60 * closure,
        10: -0.7 * jaw, 11: -0.7 * jaw, 57: -0.8 * jaw, 58: -0.8 * jaw,
        4: 40 * closure - 20 * syll * env, 51: 30 * closure,
        53: -110 * rounding + 30 * (1 - rounding) * syll, 54: -110 * rounding + 30 * (1 - rounding) * syll,
        6: -90 * rounding, 7: -90 * rounding,
        16: 120 * rounding, 17: 100 * rounding,
    })


def blink_turn() -> list[FapFrame]:
    """Two blinks while the head turns to its left and back, tilts down, and the eyes lead the turn."""
    n = 100
    i = np.arange(n)
    blink = np.zeros(n)
    for c in (22, 70):
        blink += np.clip(1 - np.abs(i - c) / 3.5, 0, 1)
    blink = np.clip(blink, 0, 1)
    turn = np.sin(np.pi * i / (n - 1)) ** 2
    lead = np.sin(np.pi * np.clip((i + 6) / (n - 1), 0, 1)) ** 2
    return frames_from({
        19: 1024 * blink, 20: 1024 * blink, 21: 150 * blink, 22: 150 * blink,
        49: 42000 * turn, 48: 9000 * np.sin(2 * np.pi * i / (n - 1)) ** 2,
        23: 18000 * (lead - turn * 0.6), 24: 18000 * (lead - turn * 0.6),
    })


def expressions() -> list[FapFrame]:
    """FAP 2 driven: joy, surprise, sadness, anger, a joy/surprise blend, each rising and falling."""
    seq = [(1, 0), (6, 0), (2, 0), (3, 0), (1, 6)]
    frames = []
    per = 30
    for k, (e1, e2) in enumerate(seq):
        s = hold_bump(per, 0.3, 0.3)
        for j in range(per):
            i1 = int(round(63 * s[j]))
            i2 = int(round(40 * s[j])) if e2 else 0
            frames.append(FapFrame.from_values(k * per + j, {}, expression=Expression(e1, i1, e2, i2, 0, 0)))
    return frames


# "hello, world": viseme sequence (FAP 1 numbers), each held for a few frames and cross-faded
_WORDS = [(0, 3), (4, 4), (11, 5), (8, 4), (13, 6), (0, 4), (14, 4), (13, 5), (9, 4), (8, 3), (4, 5), (0, 6)]


def visemes() -> list[FapFrame]:
    """FAP 1 driven: a viseme sequence with cross-fades (blend/63 of the current viseme)."""
    frames = []
    n = 0
    prev = 0
    for vis, length in _WORDS:
        for j in range(length):
            fade = min(1.0, (j + 1) / 3.0)  # three-frame cross-fade from the previous viseme
            frames.append(FapFrame.from_values(n, {}, viseme=Viseme(vis, prev, int(round(63 * fade)), 0)))
            n += 1
        prev = vis
    return frames


SAMPLES = {
    "smile": smile,
    "surprise": surprise,
    "speech": speech,
    "blink_turn": blink_turn,
    "expressions": expressions,
    "visemes": visemes,
}


def main() -> None:
    """Write every sample into the output folder (default: samples/)."""
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("-o", "--out", default=str(Path(__file__).resolve().parent.parent / "samples"))
    args = ap.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    for name, make in SAMPLES.items():
        frames = make()
        write_fap(out / f"{name}.fap", frames, FPS, name=f"{name}.fap")
        print(f"{out / (name + '.fap')}: {len(frames)} frames")


if __name__ == "__main__":
    main()
