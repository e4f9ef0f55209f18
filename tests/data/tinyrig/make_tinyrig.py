#!/usr/bin/env python
"""Regenerate the tiny test rig in this folder: a 17 x 17 face-like height field plus two octahedral
eyeballs (301 vertices), three expression meshes (two OBJ, one PLY) and fp.yaml.

The grid's rows and columns sit at the heights and widths of the features the FP map needs, so the
map passes ``check_fp_map`` and the FAPU are face-like (cm): ES0 6.6, IRISD0 1.0, ENS0 5.1, MNS0 1.8, MW0 5.0.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
XS = [-7.0, -6.0, -5.0, -4.5, -3.3, -2.5, -2.0, -1.0, 0.0, 1.0, 2.0, 2.5, 3.3, 4.5, 5.0, 6.0, 7.0]
YS = [-9.0, -7.5, -6.0, -4.4, -3.5, -3.4, -3.3, -2.5, -1.5, 0.4, 2.0, 3.0, 3.6, 4.0, 6.2, 9.0, 12.0]


def grid() -> tuple[np.ndarray, np.ndarray, dict[tuple[float, float], int]]:
    """(V, 3) vertices, (T, 3) triangles of the face grid and a (x, y) -> vertex index lookup."""
    X, Y = np.meshgrid(XS, YS)  # rows: y, columns: x
    z = 9.0 * np.sqrt(np.clip(1 - (X / 8.5) ** 2 - (Y / 13.0) ** 2, 0.05, None))
    z += 2.0 * np.exp(-(X ** 2 + (Y - 0.6) ** 2) / 1.2)  # a nose
    V = np.stack([X, Y, z], -1).reshape(-1, 3)
    nx = len(XS)
    tris = []
    for r in range(len(YS) - 1):
        for c in range(nx - 1):
            a, b, d, e = r * nx + c, r * nx + c + 1, (r + 1) * nx + c, (r + 1) * nx + c + 1
            tris += [(a, b, e), (a, e, d)]  # counter-clockwise seen from +z
    look = {(x, y): i for i, (x, y) in enumerate(zip(X.ravel(), Y.ravel(), strict=True))}
    return V, np.array(tris), look


def octahedron(centre, r) -> tuple[np.ndarray, np.ndarray]:
    """(6, 3) vertices and (8, 3) outward triangles of an octahedron."""
    c = np.asarray(centre, float)
    V = c + r * np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], float)
    F = [(0, 2, 4), (2, 1, 4), (1, 3, 4), (3, 0, 4), (2, 0, 5), (1, 2, 5), (3, 1, 5), (0, 3, 5)]
    return V, np.array(F)


def build():
    V, F, look = grid()
    eyes = {}
    for side, x in (("L", 3.3), ("R", -3.3)):
        i = look[(x, 3.6)]
        ev, ef = octahedron(V[i] - [0, 0, 1.3], 1.2)
        eyes[side] = (len(V), len(V) + 5)
        F = np.vstack([F, ef + len(V)])
        V = np.vstack([V, ev])
    return V, F, look, eyes


def bump(V, centre, radius):
    """(V,) Gaussian weights around an (x, y) point (callers mask out the eyeballs)."""
    d2 = (V[:, 0] - centre[0]) ** 2 + (V[:, 1] - centre[1]) ** 2
    return np.exp(-d2 / radius ** 2)


def write_obj(path, V, F, comment):
    lines = [f"# {comment}"] + [f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in V]
    # "v/vt" corners (with a dummy vt) so the import also exercises the reader's corner parsing
    lines += ["vt 0 0"] + [f"f {a + 1}/1 {b + 1}/1 {c + 1}/1" for a, b, c in F]
    Path(path).write_text("\n".join(lines) + "\n", encoding="ascii")


def write_ply(path, V, F):
    head = ["ply", "format ascii 1.0", "comment tiny test rig", f"element vertex {len(V)}", "property float x",
            "property float y", "property float z", f"element face {len(F)}", "property list uchar int vertex_indices",
            "end_header"]
    body = [f"{x:.6f} {y:.6f} {z:.6f}" for x, y, z in V] + [f"3 {a} {b} {c}" for a, b, c in F]
    Path(path).write_text("\n".join(head + body) + "\n", encoding="ascii")


def main():
    V, F, look, eyes = build()
    face = np.zeros(len(V), bool)
    face[:len(XS) * len(YS)] = True
    write_obj(HERE / "neutral.obj", V, F, "tiny test rig: neutral")
    # AU12_L: the left (+x) lip corner pulled up and out
    w = bump(V, (2.5, -3.4), 1.3) * face
    write_obj(HERE / "AU12_L.obj", V + w[:, None] * [0.3, 0.45, -0.1], F, "tiny test rig: AU12_L")
    w = bump(V, (-2.5, -3.4), 1.3) * face
    write_obj(HERE / "AU12_R.obj", V + w[:, None] * [-0.3, 0.45, -0.1], F, "tiny test rig: AU12_R")
    # AU26: everything below the mouth line drops with the jaw
    w = np.clip((-3.35 - V[:, 1]) / 1.5, 0, 1) * face
    write_ply(HERE / "AU26.ply", V + w[:, None] * [0.0, -1.0, -0.3], F)

    P = lambda x, y: look[(x, y)]  # noqa: E731
    fp = {
        "2.1": P(0.0, -9.0), "2.2": P(0.0, -3.3), "2.3": P(0.0, -3.5), "2.4": P(2.0, -3.4), "2.5": P(-2.0, -3.4),
        "3.1": P(3.3, 4.0), "3.2": P(-3.3, 4.0), "3.3": P(3.3, 3.0), "3.4": P(-3.3, 3.0),
        "3.5": P(3.3, 3.6), "3.6": P(-3.3, 3.6), "3.7": P(4.5, 3.6), "3.8": P(-2.0, 3.6),
        "3.11": P(2.0, 3.6), "3.12": P(-4.5, 3.6),
        "4.1": P(1.0, 6.2), "4.2": P(-1.0, 6.2), "4.3": P(3.3, 6.2), "4.4": P(-3.3, 6.2),
        "4.5": P(5.0, 6.2), "4.6": P(-5.0, 6.2),
        "8.1": P(0.0, -2.5), "8.2": P(0.0, -4.4), "8.3": P(2.5, -3.4), "8.4": P(-2.5, -3.4),
        "9.3": P(0.0, 0.4), "9.15": P(0.0, -1.5), "11.1": P(0.0, 9.0),
    }
    lips = [[P(-2.5, -4.4), P(2.5, -4.4)], [P(-2.5, -3.5), P(2.5, -3.5)], [P(-2.5, -3.4), P(2.5, -3.4)],
            [P(-2.5, -3.3), P(2.5, -3.3)], [P(-2.5, -2.5), P(2.5, -2.5)]]
    centre_r = np.round(V[eyes["R"][0]:eyes["R"][1] + 1].mean(0), 4).tolist()
    lines = [
        "# tiny test rig (tests/data/tinyrig/make_tinyrig.py writes this file): FDP id -> vertex index.",
        "# Ids are quoted: YAML would read 2.10 as the number 2.1.",
        "neutral: neutral",
        "name: tinyrig",
        "units: cm",
        "fp:",
    ] + [f'  "{k}": {v}' for k, v in fp.items()] + [
        "parts:",
        f"  lips: {lips}",
        f"  sclera: [[{eyes['L'][0]}, {eyes['R'][1]}]]",
        "eyes:",
        f"  L: [[{eyes['L'][0]}, {eyes['L'][1]}]]",
        f"  R: {{vertices: [[{eyes['R'][0]}, {eyes['R'][1]}]], centre: {centre_r}}}",
        "pivot: [0.0, -2.0, 0.0]",
        f"skin: [[0, {len(XS) * len(YS) - 1}]]",
    ]
    (HERE / "fp.yaml").write_text("\n".join(lines) + "\n", encoding="ascii")
    print(f"wrote {len(V)} vertices, {len(F)} triangles, {len(fp)} FPs to {HERE}")


if __name__ == "__main__":
    main()
