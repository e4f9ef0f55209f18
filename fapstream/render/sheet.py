"""Contact sheets: rendered frames tiled into one labelled image."""

from __future__ import annotations

import numpy as np

SHEET_FRAMES = 12  # frames a contact sheet of a clip shows, spread over it


def sheet_frames(n: int, count: int = SHEET_FRAMES) -> list[int]:
    """The frame indices a contact sheet of an n-frame clip shows: ``count`` spread evenly, first and last included."""
    return sorted(set(int(round(x)) for x in np.linspace(0, n - 1, min(n, count))))


def tile(images: list[np.ndarray], labels: list[str], columns: int = 4, label_height: int = 18,
         background=(24, 24, 28)) -> np.ndarray:
    """Tile equally sized (H, W, 3) uint8 images into a grid with a text label under each; (H', W', 3) uint8."""
    from PIL import Image, ImageDraw

    if not images:
        raise ValueError("no images to tile")
    h, w = images[0].shape[:2]
    cols = max(1, min(columns, len(images)))
    rows = -(-len(images) // cols)
    sheet = Image.new("RGB", (cols * w, rows * (h + label_height)), background)
    draw = ImageDraw.Draw(sheet)
    for i, (img, label) in enumerate(zip(images, labels, strict=True)):
        x, y = (i % cols) * w, (i // cols) * (h + label_height)
        sheet.paste(Image.fromarray(np.asarray(img)), (x, y))
        draw.text((x + 6, y + h + 3), label, fill=(235, 235, 235))
    return np.asarray(sheet)
