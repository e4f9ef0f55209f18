"""Contact sheets: every bank entry rendered and labelled on one PNG (``fapplay bank preview``)."""

from __future__ import annotations

import numpy as np

from .bank import Bank


def contact_sheet(bank: Bank, output: str, cell: tuple[int, int] = (256, 320), columns: int = 8, yaw: float = 0.0,
                  gl: str = "auto", labels: list[str] | None = None, label_height: int = 18) -> np.ndarray:
    """Render the neutral face and each entry (or the given labels) into a labelled grid; write and return it."""
    from PIL import Image, ImageDraw

    from ..render import CameraSettings, Renderer, RenderSettings, save_png

    names = ["neutral"] + list(labels if labels is not None else bank.labels)
    cols = max(1, min(columns, len(names)))
    rows = -(-len(names) // cols)
    w, h = cell
    settings = RenderSettings(width=w, height=h, gl=gl, camera=CameraSettings(yaw_deg=yaw)).check()
    sheet = Image.new("RGB", (cols * w, rows * (h + label_height)), (24, 24, 28))
    draw = ImageDraw.Draw(sheet)
    with Renderer(bank.faces, bank.neutral, bank.face_part, bank.part_names, settings, bank.skin_vertices) as r:
        for i, name in enumerate(names):
            pos = bank.neutral if name == "neutral" else bank.neutral + bank.disp[bank.label_index(name)]
            img = Image.fromarray(r.render(pos))
            x, y = (i % cols) * w, (i // cols) * (h + label_height)
            sheet.paste(img, (x, y))
            draw.text((x + 6, y + h + 3), name, fill=(235, 235, 235))
    arr = np.asarray(sheet)
    save_png(arr, output)
    return arr
