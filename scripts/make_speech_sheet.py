#!/usr/bin/env python
"""docs/img/speech_sheet_head.png and speech_sheet_ict.png: "papa, fifi, mama, sushi" spoken by espeak-ng, each
phone's centre frame cropped around the mouth, one row per word, on the built-in head and on ICT-FaceKit.

The real path of ``fapplay say``: espeak-ng's own phoneme timings -> visemes and lip FAPs -> the player.
Needs the speech extra (``pip install 'fapstream[speech]'``); ICT-FaceKit from ../shared when present.
Run from the repo root: ``python scripts/make_speech_sheet.py``.
"""

from __future__ import annotations

import os
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
TEXT = "papa, fifi, mama, sushi."
WORDS = ("papa", "fifi", "mama", "sushi")
SIZE = (640, 480)
CROP = (240, 180)  # (w, h) pixels around the mouth


def mouth_pixel(bank, camera, size) -> tuple[int, int]:
    """Where the mouth's centre (between FPs 8.1 and 8.2) lands in the picture: (x, y) pixels."""
    fp = dict(zip(bank.fp_ids, bank.fp_vertex, strict=True))
    p = bank.neutral[[fp["8.1"], fp["8.2"]]].mean(axis=0)
    cam = np.linalg.inv(camera.pose) @ np.append(p, 1.0)  # camera coordinates: it looks down -z
    f = 1.0 / np.tan(camera.yfov / 2.0)
    x_ndc, y_ndc = f / camera.aspect * cam[0] / -cam[2], f * cam[1] / -cam[2]
    return int((x_ndc + 1) / 2 * size[0]), int((1 - y_ndc) / 2 * size[1])


def sheet(spec: str, out: Path, phones) -> None:
    """Render the stream on ``spec``'s face and write the labelled sheet of the words' phones."""
    from fapstream.bank.sources import load_bank
    from fapstream.pipeline.frames import SolvedFrames
    from fapstream.pipeline.options import PlayOptions
    from fapstream.pipeline.prepare import framing_vertices, prepare
    from fapstream.render import Renderer, RenderSettings, save_png
    from fapstream.render.sheet import tile
    from fapstream.speech.phonemes import is_silence
    from fapstream.speech.stream import write_phones_fap

    bank = load_bank(spec)
    with tempfile.TemporaryDirectory() as tmp:
        fap = os.path.join(tmp, "speech.fap")
        write_phones_fap(fap, phones, 25.0, name=TEXT)
        prepared = prepare(fap, PlayOptions(bank=spec, size=SIZE), output=None, render=True)
        stream = prepared.new_stream(tmp)
        prepared.solve_into(stream)
        source = SolvedFrames(stream, bank=prepared.bank)
        speech = [p for p in phones if not is_silence(p.symbol)]
        with Renderer(bank.faces, bank.neutral, bank.face_part, bank.part_names,
                      RenderSettings(width=SIZE[0], height=SIZE[1]), framing_vertices(bank)) as r:
            cx, cy = mouth_pixel(bank, r.camera, SIZE)
            x0 = int(np.clip(cx - CROP[0] // 2, 0, SIZE[0] - CROP[0]))
            y0 = int(np.clip(cy - CROP[1] // 2, 0, SIZE[1] - CROP[1]))
            images, labels = [], []
            per_word = len(speech) // len(WORDS)
            for w, word in enumerate(WORDS):
                for p in speech[w * per_word:(w + 1) * per_word]:
                    i = min(int(round(0.5 * (p.start + p.end) * 25)), len(source) - 1)
                    images.append(r.render(source.positions(i))[y0:y0 + CROP[1], x0:x0 + CROP[0]])
                    labels.append(f"{word}: {p.symbol} (frame {i})")
        source.close()
    save_png(tile(images, labels, columns=per_word), out)
    print(f"wrote {out}: {len(images)} frames")


def main() -> None:
    """Synthesise once, draw both faces."""
    from fapstream.speech.espeak import synthesize

    speech = synthesize(TEXT, voice="en-us", rate_wpm=130)
    sheet("default", ROOT / "docs" / "img" / "speech_sheet_head.png", speech.phones)
    ict = ROOT.parent / "shared" / "facebanks" / "ict-facekit"
    if ict.is_dir():
        sheet(f"ict:{ict}", ROOT / "docs" / "img" / "speech_sheet_ict.png", speech.phones)
    else:
        print(f"{ict} is absent: ICT-FaceKit sheet skipped", file=sys.stderr)


if __name__ == "__main__":
    main()
