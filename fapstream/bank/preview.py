"""Contact sheets: every bank entry rendered and labelled on one PNG (``fapplay bank preview``), and the region
layouts drawn on the face (:func:`regions_picture`)."""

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


REGION_COLOURS = ((0.89, 0.33, 0.27), (0.20, 0.50, 0.85), (0.30, 0.72, 0.35), (0.95, 0.72, 0.20),
                  (0.62, 0.38, 0.80), (0.15, 0.75, 0.78), (0.93, 0.48, 0.70), (0.55, 0.55, 0.30),
                  (0.45, 0.30, 0.20), (0.60, 0.80, 0.95), (0.80, 0.90, 0.45), (0.35, 0.35, 0.60))
PAINTED_PARTS = ("skin", "lips", "brows")  # parts coloured by region; the rest is drawn in grey


def regions_picture(bank: Bank, output: str | None = None, layouts: list[str] | None = None,
                    cell: tuple[int, int] = (300, 380), label_height: int = 64) -> np.ndarray:
    """Draw each region layout on the neutral face, front view (colour = region weights blended, so seams show
    as gradients; black dots are the FPs); write the tiled PNG to ``output`` if given and return it (H, W, 3)."""
    from .layouts import layout_names

    names = list(layouts) if layouts is not None else layout_names()
    panels = [_layout_panel(bank, name, cell, label_height) for name in names]
    sheet = np.concatenate(panels, axis=1)
    if output is not None:
        from ..render import save_png

        save_png(sheet, output)
    return sheet


def _layout_panel(bank: Bank, name: str, cell: tuple[int, int], label_height: int) -> np.ndarray:
    """One layout drawn on the face (painter's algorithm, flat Lambert shading, 2x supersampled), labelled."""
    from PIL import Image, ImageDraw

    view = bank.with_layout(name)
    w, h = cell
    s = 2  # supersampling
    colours = np.asarray(REGION_COLOURS * (view.regions.shape[1] // len(REGION_COLOURS) + 1))[:view.regions.shape[1]]
    vcol = view.regions.astype(np.float64) @ colours  # (V, 3)
    X = bank.neutral
    keep = np.arange(len(bank.faces))
    if bank.face_part is not None and len(bank.part_names) > 1:
        painted = np.isin(np.asarray(bank.part_names)[bank.face_part], PAINTED_PARTS)
        inside = np.isin(np.asarray(bank.part_names)[bank.face_part], ("mouth", "tongue", "teeth", "gums"))
        keep = np.flatnonzero(~inside)
    else:
        painted = np.ones(len(bank.faces), bool)
    f = bank.faces[keep]
    tri = X[f]  # (T, 3, 3)
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)
    front = n[:, 2] > 0.0
    shade = 0.35 + 0.65 * np.clip(n @ np.array([0.25, 0.35, 0.90]) / np.linalg.norm([0.25, 0.35, 0.90]), 0, 1)
    col = np.where(painted[keep][:, None], vcol[f].mean(axis=1), 0.72) * shade[:, None]
    skin = bank.skin_vertices if bank.skin_vertices is not None else np.arange(bank.V)
    lo, hi = X[skin, :2].min(axis=0), X[skin, :2].max(axis=0)
    scale = 0.92 * min(w / (hi[0] - lo[0]), h / (hi[1] - lo[1])) * s
    centre = (lo + hi) / 2

    def to_px(p):
        return np.stack([(p[..., 0] - centre[0]) * scale + w * s / 2, (centre[1] - p[..., 1]) * scale + h * s / 2], -1)

    px = to_px(tri)
    img = Image.new("RGB", (w * s, h * s), (24, 24, 28))
    draw = ImageDraw.Draw(img)
    order = np.argsort(tri[:, :, 2].mean(axis=1))  # back to front
    rgb = np.clip(col * 255, 0, 255).astype(np.uint8)
    for t in order:
        if front[t]:
            draw.polygon([tuple(q) for q in px[t]], fill=tuple(int(c) for c in rgb[t]))
    for q in to_px(bank.fp_neutral):
        draw.ellipse([q[0] - 2.5, q[1] - 2.5, q[0] + 2.5, q[1] + 2.5], fill=(0, 0, 0))
    img = img.resize((w, h), Image.LANCZOS)
    panel = Image.new("RGB", (w, h + label_height), (24, 24, 28))
    panel.paste(img, (0, 0))
    d = ImageDraw.Draw(panel)
    d.text((6, h + 2), f"regions={name}: {view.regions.shape[1]} regions (left = the face's own)", fill=(235, 235, 235))
    for i, rname in enumerate(view.region_names):
        x, y = 6 + (i % 2) * (w // 2), h + 16 + (i // 2) * 12
        c = tuple(int(v * 255) for v in colours[i])
        d.rectangle([x, y + 2, x + 8, y + 10], fill=c)
        d.text((x + 12, y), rname, fill=(220, 220, 220))
    return np.asarray(panel)
