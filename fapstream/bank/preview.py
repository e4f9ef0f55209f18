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


# FP sources, as the picture colours them: (name, colour), in the legend's order
FP_SOURCES = (("ARKit motion", (255, 150, 40)), ("geometry", (60, 200, 255)), ("FaceMesh", (240, 80, 220)),
              ("fp_map", (90, 230, 90)))
FP_FACE_GROUPS = (2, 3, 4, 5, 8, 9)  # the FPs the views are framed on


def fp_source(how: str) -> str:
    """The source a ``meta["fp_from"]`` entry names: fp_map, FaceMesh, ARKit motion or geometry."""
    from ..face.fpfind import LANDMARK_HOW

    if how == "fp_map":
        return "fp_map"
    if LANDMARK_HOW in how:
        return "FaceMesh"
    return "ARKit motion" if "motion" in how.split(";")[0] else "geometry"


def fp_picture(face, output: str | None = None, yaws: tuple[float, ...] = (0.0, 35.0),
               size: tuple[int, int] = (720, 864), gl: str = "auto") -> np.ndarray:
    """The FPs of a rig or bank (``face``: a :class:`~fapstream.face.rig.Rig` or a :class:`Bank`) drawn labelled on
    its neutral face, a view per yaw (degrees; 0 frontal, 35 three-quarter), coloured by where each came from
    (``meta["fp_from"]``); an FP the surface hides in a view is drawn hollow. Writes ``output`` if given."""
    from PIL import Image, ImageDraw

    from ..face.fpfind import zbuffer
    from ..mpeg4.fdp import feature_point
    from ..render import CameraSettings, Renderer, RenderSettings, save_png
    from .fplandmarks import project

    if isinstance(face, Bank):
        fp = dict(zip(face.fp_ids, (int(v) for v in face.fp_vertex), strict=True))
        source = (face.meta.get("rig_meta") or {}).get("fp_from") or {}
    else:
        fp, source = dict(face.fp), face.meta.get("fp_from") or {}
    if not fp:
        from ..errors import BankError

        raise BankError(f"{face.name}: no feature points to draw")
    frame = np.array([v for p, v in fp.items() if feature_point(p).group in FP_FACE_GROUPS] or list(fp.values()))
    w, h = size
    panels = []
    for yaw in yaws:
        settings = RenderSettings(width=w, height=h, gl=gl, camera=CameraSettings(yaw_deg=yaw, margin=1.25)).check()
        with Renderer(face.faces, face.neutral, face.face_part, face.part_names, settings, frame) as r:
            rgb, camera = r.render(face.neutral), r.camera
        q = project(face.neutral, camera, (w, h))
        solid = ~np.isin(np.asarray(face.part_names)[face.face_part], ("cornea", "lashes"))  # not see-through
        _, depth = zbuffer(np.c_[q[:, 0], h - q[:, 1]], q[:, 2], face.faces[solid], np.zeros(2), 1.0, (h, w))
        img = Image.fromarray(rgb)
        draw = ImageDraw.Draw(img)
        boxes: list[tuple[float, float, float, float]] = []
        for pid, v in sorted(fp.items(), key=lambda kv: -q[kv[1], 2]):
            x, y = q[v, 0], q[v, 1]
            if not (0 <= x < w and 0 <= y < h):
                continue
            row, col = int(np.clip(round(h - y), 0, h - 1)), int(np.clip(round(x), 0, w - 1))
            shown = q[v, 2] >= depth[row, col] - 3e-3 * camera.distance
            colour = dict(FP_SOURCES)[fp_source(source.get(pid, "found"))]
            dot = (x - 3, y - 3, x + 3, y + 3)
            draw.ellipse(dot, fill=colour if shown else None, outline=(0, 0, 0) if shown else colour)
            tw, th = draw.textlength(pid), 10
            for dx, dy in ((5, -12), (5, 2), (-5 - tw, -12), (-5 - tw, 2), (5, -24), (-5 - tw, 14), (5, 14),
                           (-5 - tw, -24)):
                box = (x + dx, y + dy, x + dx + tw, y + dy + th)
                if not any(b[0] < box[2] and box[0] < b[2] and b[1] < box[3] and box[1] < b[3] for b in boxes):
                    break
            boxes.append(box)
            draw.text((box[0], box[1]), pid, fill=colour if shown else (170, 170, 170))
        draw.text((8, 6), f"{face.name}: {len(fp)} FPs, yaw {yaw:g}", fill=(235, 235, 235))
        panels.append(np.asarray(img))
    legend = Image.new("RGB", (w * len(panels), 22), (24, 24, 28))
    d = ImageDraw.Draw(legend)
    x = 8
    for name, colour in FP_SOURCES:
        d.ellipse((x, 7, x + 8, 15), fill=colour)
        d.text((x + 12, 5), name, fill=(235, 235, 235))
        x += 24 + int(d.textlength(name))
    d.text((x + 10, 5), "hollow: hidden in this view", fill=(200, 200, 200))
    sheet = np.concatenate([np.concatenate(panels, axis=1), np.asarray(legend)], axis=0)
    if output is not None:
        save_png(sheet, output)
    return sheet
