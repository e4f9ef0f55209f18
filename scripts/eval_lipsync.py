#!/usr/bin/env python
"""Lip-sync timing from audio, measured: PocketSphinx's phones against espeak-ng's own phoneme timings.

Each sentence is synthesised with ``fapstream.speech.espeak.synthesize`` (its phoneme events are the truth),
written to WAV and read back with ``read_audio`` (the path a user's recording takes), then timed twice:
``align`` (with the transcript) and ``recognise_phones`` (audio alone).

Method:

- *Onset error.* The truth's phones and the recognised ones (silences left out of both) are matched in order
  by an edit alignment over viseme classes (``fapstream.speech.phonemes.viseme``): substituting a phone of the
  same viseme costs 0, another viseme 1, inserting or deleting 1; onset distance enters as a tie-breaker only
  (0.05 per 100 ms, at most 0.05), so it picks between equally good alignments without pulling phones of
  different classes together. The error is ``|recognised start - truth start|`` over matched pairs *of the
  same viseme*; "matched" is their share of the truth's phones. espeak-ng reports some phones with zero
  duration (a post-vocalic ``l`` before ``z`` is folded into the vowel and its event lands on the next
  phone's); those have no onset in the audio and are left out (counted under "zero-length").
  The truth is ``synthesize``'s default, which starts a stop at its closure silence rather than at the
  release espeak-ng's event marks (the lips close at the closure; PocketSphinx's stop models include it).
- *Viseme match.* At 25 fps, each frame's dominant viseme is the one whose phones cover most of the frame
  (silence is viseme 0); the share of frames where recognised and truth agree, over all frames and over the
  frames where the truth is speaking.
- *Speed.* Wall time of ``align`` / ``recognise_phones`` (WAV reading included, decoders warm) per second of
  audio, on one core.

Usage: python scripts/eval_lipsync.py [--json docs/eval/lipsync.json] [--tune]
(``--tune`` sweeps recognise_phones' phone-LM weight on a separate set of sentences, not the evaluated ones.)
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from collections import Counter

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from fapstream.speech import recognise  # noqa: E402
from fapstream.speech.espeak import synthesize, write_wav  # noqa: E402
from fapstream.speech.phonemes import is_silence, viseme  # noqa: E402
from fapstream.util.atomic import atomic_path  # noqa: E402

FPS = 25
SENTENCES = [
    "The quick brown fox jumps over the lazy dog.",
    "She sells sea shells by the sea shore.",
    "Peter Piper picked a peck of pickled peppers.",
    "How much wood would a woodchuck chuck?",
    "Please call Stella and ask her to bring these things with her from the store.",
    "My mother thinks the weather will be fine tomorrow.",
    "Could you show me the way to the nearest station, please?",
    "Bob bought a big blue balloon for the baby.",
    "Five vivid violets arrived in a heavy van.",
    "Think through the theory before you throw it away.",
    "The judge urged the jury to choose justice.",
    "Red lorries and yellow lorries rolled along the road.",
    "We were walking in the woods when it began to rain.",
    "Good morning! I hope you slept well.",
    "Is it true that the museum opens at nine on Sundays?",
    "A thousand ships sailed out of the harbour at dawn.",
    "Never underestimate the power of a quiet conversation.",
    "Measure the pleasure of leisure in the treasure of time.",
    "Oh no, I forgot my umbrella again!",
    "Kate keeps a cat, a goat and a kangaroo in the garden.",
    "Under the old oak tree, the children played until sunset.",
    "Fresh fish and chips are sold on Friday evenings.",
    "Why would anyone want to argue about the colour of the sky?",
    "Thank you very much for your patience and understanding.",
]
# for --tune only: never the evaluated sentences
TUNING = [
    "A small boat drifted slowly toward the rocky shore.",
    "Jack quickly moved up front and seized the big ball of wax.",
    "The early bird catches the worm, but the second mouse gets the cheese.",
    "Every morning she drinks a cup of tea in the garden.",
    "Please remember to lock the door before you leave.",
    "He played the violin beautifully at the concert.",
]


def visemes(phones):
    """Viseme of each phone, in its own alphabet."""
    return [viseme(p.symbol, p.alphabet) for p in phones]


def speech(phones):
    """The phones that are not silence."""
    return [p for p in phones if not is_silence(p.symbol, p.alphabet)]


def match(truth, rec):
    """Edit alignment of two phone lists over viseme classes; (truth index, rec index) pairs of the same viseme."""
    vt, vr = visemes(truth), visemes(rec)
    n, m = len(truth), len(rec)
    cost = np.zeros((n + 1, m + 1))
    cost[:, 0] = np.arange(n + 1)
    cost[0, :] = np.arange(m + 1)
    back = np.zeros((n + 1, m + 1), dtype=np.int8)  # 0 diagonal, 1 up (deletion), 2 left (insertion)
    back[1:, 0], back[0, 1:] = 1, 2
    for i in range(1, n + 1):
        for j in range(1, m + 1):
            tie = 0.05 * min(abs(truth[i - 1].start - rec[j - 1].start) / 0.1, 1.0)
            diag = cost[i - 1, j - 1] + (0.0 if vt[i - 1] == vr[j - 1] else 1.0) + tie
            up, left = cost[i - 1, j] + 1.0, cost[i, j - 1] + 1.0
            k = int(np.argmin((diag, up, left)))
            cost[i, j], back[i, j] = (diag, up, left)[k], k
    pairs = []
    i, j = n, m
    while i > 0 or j > 0:
        k = back[i, j]
        if k == 0:
            if vt[i - 1] == vr[j - 1]:
                pairs.append((i - 1, j - 1))
            i, j = i - 1, j - 1
        elif k == 1:
            i -= 1
        else:
            j -= 1
    return pairs[::-1]


def frame_visemes(phones, duration):
    """Dominant viseme of each 1/FPS frame: the viseme whose phones overlap the frame most."""
    n = int(np.ceil(duration * FPS))
    cover = np.zeros((n, 15))
    for p, v in zip(phones, visemes(phones), strict=True):
        k0, k1 = int(p.start * FPS), min(int(np.ceil(p.end * FPS)), n)
        for k in range(k0, k1):
            cover[k, v] += max(0.0, min(p.end, (k + 1) / FPS) - max(p.start, k / FPS))
    return cover.argmax(axis=1)


def at(phones, t):
    """The symbol of the phone sounding at time t."""
    return next((p.symbol for p in phones if p.start <= t < p.end), phones[-1].symbol)


def score(truth_all, rec_all, duration):
    """Onset errors (s), matched / zero-length / truth counts, and frame viseme agreement for one sentence."""
    truth = [p for p in speech(truth_all) if p.duration > 0]
    zero = len(speech(truth_all)) - len(truth)
    rec = speech(rec_all)
    pairs = match(truth, rec)
    errors = [abs(rec[j].start - truth[i].start) for i, j in pairs]
    ft, fr = frame_visemes(truth_all, duration), frame_visemes(rec_all, duration)
    talking = ft != 0
    confusions = [f"{at(truth_all, (k + 0.5) / FPS)}/{at(rec_all, (k + 0.5) / FPS)}"
                  for k in np.nonzero(ft != fr)[0]]
    return {"errors": errors, "matched": len(pairs), "truth": len(truth), "zero": zero, "confusions": confusions,
            "frames": int(len(ft)), "frames_equal": int(np.sum(ft == fr)),
            "speech_frames": int(talking.sum()), "speech_frames_equal": int(np.sum((ft == fr) & talking))}


def summarise(rows, seconds, audio_seconds):
    """Median / p90 onset error (ms), matched share, frame match shares, s per audio second."""
    errors = np.concatenate([r["errors"] for r in rows]) * 1000
    total = sum(r["truth"] for r in rows)
    return {
        "onset_median_ms": round(float(np.median(errors)), 1),
        "onset_p90_ms": round(float(np.percentile(errors, 90)), 1),
        "onset_mean_ms": round(float(np.mean(errors)), 1),
        "phones_matched": round(sum(r["matched"] for r in rows) / total, 3),
        "viseme_frame_match": round(sum(r["frames_equal"] for r in rows) / sum(r["frames"] for r in rows), 3),
        "viseme_speech_frame_match": round(sum(r["speech_frames_equal"] for r in rows)
                                           / sum(r["speech_frames"] for r in rows), 3),
        "seconds_per_audio_second": round(seconds / audio_seconds, 4),
        "truth_phones": total,
        # phones (truth/recognised) at the centres of frames whose visemes differ: what the misses are made of
        "top_frame_confusions": dict(Counter(c for r in rows for c in r["confusions"]).most_common(8)),
        "zero_length_truth_phones": sum(r["zero"] for r in rows),
    }


def run(sentences, folder, modes=("transcript", "audio only"), release_truth=False):
    """Synthesise, write, read back and time each sentence; per-mode rows and wall times (and, with
    release_truth, the transcript mode scored against espeak-ng's unchanged event times too)."""
    rows = {m: [] for m in modes}
    if release_truth:
        rows.update({f"{m}, truth at stop releases": [] for m in modes})
    times = {m: 0.0 for m in rows}
    audio = 0.0
    for k, text in enumerate(sentences):
        s = synthesize(text)
        path = os.path.join(folder, f"s{k:02d}.wav")
        write_wav(path, s.samples, s.rate)
        x, rate = recognise.read_audio(path)
        duration = len(x) / rate
        audio += duration
        raw = synthesize(text, closures=False).phones if release_truth else None
        for mode in modes:
            t = time.perf_counter()
            rec = recognise.align(path, text) if mode == "transcript" else recognise.recognise_phones(path)
            times[mode] += time.perf_counter() - t
            rows[mode].append(score(s.phones, rec, duration))
            if release_truth:
                times[f"{mode}, truth at stop releases"] = times[mode]
                rows[f"{mode}, truth at stop releases"].append(score(raw, rec, duration))
    return rows, times, audio


def closures(sentences, folder) -> dict:
    """Bilabial closure on the built-in head: for every p, b, m of espeak-ng's truth, whether the rendered mesh
    closes the lips within the phone's time, with the stream made from the truth (fapplay say) and from the
    aligned phones (fapplay lipsync --text). Closed = the outer-lip gap (FP 8.1 above 8.2) within 2 % of the
    mouth-nose distance of its rest value, or pressed tighter."""
    from fapstream.bank.sources import load_bank
    from fapstream.pipeline.options import PlayOptions
    from fapstream.pipeline.play import play
    from fapstream.speech.stream import write_phones_fap

    bank = load_bank("default")
    fp = dict(zip(bank.fp_ids, bank.fp_vertex, strict=True))
    tol = 0.02 * bank.fapu.MNS0
    out = {"truth": [0, 0], "transcript": [0, 0]}
    for k, text in enumerate(sentences):
        s = synthesize(text)
        path = os.path.join(folder, f"c{k:02d}.wav")
        write_wav(path, s.samples, s.rate)
        for kind, phones in (("truth", s.phones), ("transcript", recognise.align(path, text))):
            fap, npz = os.path.join(folder, "c.fap"), os.path.join(folder, "c.npz")
            write_phones_fap(fap, phones, FPS)
            play(fap, None, PlayOptions(video=False, export_meshes=npz))
            with np.load(npz) as z:
                gap = z["positions"][:, fp["8.1"], 1] - z["positions"][:, fp["8.2"], 1]
            rest = gap[0]
            for p in s.phones:
                if viseme(p.symbol, "espeak") != 1:
                    continue
                a, b = int(np.floor(p.start * FPS)), int(np.ceil(p.end * FPS)) + 1
                out[kind][1] += 1
                out[kind][0] += bool((gap[a:b] <= rest + tol).any())  # at rest or pressed together
    return {kind: {"closed": c, "bilabials": n, "share": round(c / max(n, 1), 3)} for kind, (c, n) in out.items()}


def tune(folder):
    """Sweep the allphone LM weight and insertion penalty on the tuning sentences; print a table."""
    print(f"{'lw':>5} {'wip':>6} {'onset med':>10} {'p90':>6} {'matched':>8} {'frames':>7}")
    for lw in (0.25, 0.5, 1.0, 2.0, 6.5):
        for wip in (0.65, 10.0, 100.0):
            recognise.ALLPHONE_LW, recognise.ALLPHONE_WIP = lw, wip
            recognise._decoders.pop("allphone", None)
            rows, times, audio = run(TUNING, folder, modes=("audio only",))
            r = summarise(rows["audio only"], times["audio only"], audio)
            print(f"{lw:>5} {wip:>6} {r['onset_median_ms']:>10} {r['onset_p90_ms']:>6} {r['phones_matched']:>8} "
                  f"{r['viseme_frame_match']:>7}")


def main() -> None:
    """Print the table and write the JSON."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", default=os.path.join(os.path.dirname(__file__), "..", "docs", "eval", "lipsync.json"))
    ap.add_argument("--tune", action="store_true", help="sweep recognise_phones' LM weight on the tuning set")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="fapstream-eval-lipsync-") as folder:
        if args.tune:
            tune(folder)
            return
        warm = synthesize("warm up")  # load both decoders outside the timing
        recognise.align(warm, "warm up")
        recognise.recognise_phones(warm)
        rows, times, audio = run(SENTENCES, folder, release_truth=True)
        closed = closures(SENTENCES, folder)
    result = {
        "sentences": len(SENTENCES),
        "audio_seconds": round(audio, 2),
        "voice": "en-us",
        "fps": FPS,
        "allphone": {"lw": recognise.ALLPHONE_LW, "wip": recognise.ALLPHONE_WIP},
        "method": "truth = espeak-ng phoneme events (stops from their closure silence; 'stop releases' rows: "
                  "the events unchanged); phones matched in order by an edit alignment over viseme classes (same "
                  "viseme 0, other 1, indel 1, onset distance as tie-breaker); onset error over same-viseme "
                  "pairs, zero-length truth phones left out; frame match = dominant viseme per 25 fps frame",
        "modes": {m: summarise(rows[m], times[m], audio) for m in rows},
        "bilabial_closure": closed,
    }
    print(f"{len(SENTENCES)} sentences, {audio:.1f} s of espeak-ng en-us speech, truth = its phoneme events")
    print(f"{'mode':<37} {'onset med':>10} {'p90':>7} {'matched':>8} {'viseme frames':>14} {'(speech)':>9} "
          f"{'s / audio s':>12}")
    for m, r in result["modes"].items():
        print(f"{m:<37} {r['onset_median_ms']:>8.1f}ms {r['onset_p90_ms']:>5.1f}ms {r['phones_matched']:>8.1%} "
              f"{r['viseme_frame_match']:>14.1%} {r['viseme_speech_frame_match']:>9.1%} "
              f"{r['seconds_per_audio_second']:>12.3f}")
    for m, r in list(result["modes"].items())[:2]:
        print(f"{m}: most frequent (truth/recognised) phones in mismatched frames: "
              + ", ".join(f"{c} {n}" for c, n in list(r["top_frame_confusions"].items())[:6]))
    for kind, c in closed.items():
        print(f"bilabial closure, stream from the {kind}: {c['closed']} of {c['bilabials']} p/b/m close the lips "
              f"on the built-in head ({c['share']:.0%})")
    path = os.path.abspath(args.json)
    os.makedirs(os.path.dirname(path), exist_ok=True)
    with atomic_path(path) as tmp, open(tmp, "w") as f:
        json.dump(result, f, indent=1)
        f.write("\n")
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
