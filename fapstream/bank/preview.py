"""Contact sheets: every bank entry rendered and labelled on one PNG (``fapplay bank preview``)."""

from __future__ import annotations

import numpy as np

from .bank import Bank


def contact_sheet(bank: Bank, output: str, cell: tuple[int, int] = (256, 320), columns: int = 8, yaw: float = 0.0,
                  gl: str = "auto", labels: list[str] | None = None, label_height: int = 18) -> np.ndarray:
    """Render the neutral face and each entry (or the given labels) into a labelled grid; write and return it."""
    from ..render import CameraSettings, Renderer, RenderSettings, save_png
    from ..render.sheet import tile

    names = ["neutral"] + list(labels if labels is not None else bank.labels)
    w, h = cell
    settings = RenderSettings(width=w, height=h, gl=gl, camera=CameraSettings(yaw_deg=yaw)).check()
    with Renderer(bank.faces, bank.neutral, bank.face_part, bank.part_names, settings, bank.skin_vertices) as r:
        images = [r.render(bank.neutral if name == "neutral" else bank.neutral + bank.disp[bank.label_index(name)])
                  for name in names]
    arr = tile(images, names, columns, label_height)
    save_png(arr, output)
    return arr
