#!/usr/bin/env python
"""Regenerate the pictures in docs/img (bank contact sheets, region layouts, the six expressions on both faces,
stills of played samples on both faces), as small palette PNGs. Usage: python scripts/make_docs_images.py"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

from PIL import Image

ROOT = Path(__file__).resolve().parent.parent
OUT = ROOT / "docs" / "img"
SIX = ["joy_high", "sadness_high", "anger_high", "fear_high", "disgust_high", "surprise_high"]


def shrink(src: str, dst: Path) -> None:
    """Save an RGB PNG as a 256-colour PNG (faces quantise well; a third of the bytes)."""
    Image.open(src).convert("RGB").quantize(colors=256, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE).save(
        dst, optimize=True)
    print(f"{dst.relative_to(ROOT)}: {dst.stat().st_size // 1024} KB")


def main() -> None:
    """Render and write every picture."""
    from fapstream.bank.preview import contact_sheet, regions_picture
    from fapstream.bank.sources import load_bank
    from fapstream.pipeline.play import PlayOptions, play

    OUT.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        t = os.path.join(tmp, "x.png")
        bank = load_bank("default")
        contact_sheet(bank, t, cell=(128, 160), columns=8)
        shrink(t, OUT / "bank_default.png")
        pick = ["joy_high", "sadness_high", "anger_high", "fear_high", "disgust_high", "surprise_high", "viseme_aa",
                "viseme_ou", "smirk_left", "wink_left", "sneer_right"]
        contact_sheet(bank, t, cell=(128, 160), columns=6, yaw=35, labels=pick)
        shrink(t, OUT / "bank_default_34.png")
        regions_picture(bank, t)  # what `fapplay bank preview default --regions` draws
        shrink(t, OUT / "regions_default.png")
        ict = load_bank("ict")  # shipped in the package
        contact_sheet(ict, t, cell=(128, 160), columns=8)
        shrink(t, OUT / "bank_ict.png")
        regions_picture(ict, t)
        shrink(t, OUT / "regions_ict.png")
        for word, b in (("default", bank), ("ict", ict)):  # the six basic expressions, front and 3/4
            contact_sheet(b, t, cell=(160, 192), columns=7, labels=SIX)
            shrink(t, OUT / f"six_{word}.png")
            contact_sheet(b, t, cell=(160, 192), columns=7, yaw=35, labels=SIX)
            shrink(t, OUT / f"six_{word}_34.png")
        for name, frame in (("smile", 40), ("blink_turn", 50), ("surprise", 30)):
            for word, suffix in (("default", ""), ("ict", "_ict")):
                p = os.path.join(tmp, f"{name}{suffix}.png")
                play(ROOT / "samples" / f"{name}.fap", p, PlayOptions(size=(320, 240), frames=(frame, frame + 1),
                                                                      bank=word))
                shrink(p, OUT / f"still_{name}{suffix}.png")


if __name__ == "__main__":
    main()
