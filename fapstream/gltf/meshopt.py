"""Meshopt compression (``EXT_meshopt_compression``) of an asset by meshoptimizer's ``gltfpack``.

The writer makes the float asset (the clip's used targets), gltfpack quantises it (``KHR_mesh_quantization``) and
compresses its buffer views, and two things of its output are put back as the float asset had them:

- the morph weights keyframes: gltfpack stores them as 8-bit unsigned normalized numbers, which clips a negative
  weight (the residual step makes them) to 0 and rounds the rest to 1/255, a few hundred-thousandths of the face
  on a large target; they go back to float32 (not compressed: they are a small part of a clip);
- the skinned mesh node: gltfpack moves a mesh on a named node to an unnamed child with its dequantisation
  transform, which the validator flags (a skinned mesh ignores node transforms; gltfpack puts the same transform
  into the inverse bind matrices, which are what count); the mesh goes back onto ``face``.

gltfpack drops custom attributes, so a meshopt asset has no ``_VERTEX`` (frames cannot be laid back out in the
bank's vertex order), and it reorders vertices. Its settings (:data:`SETTINGS`): 16-bit positions and morph
deltas and 16-bit rotations (with its defaults, 14 and 12 bits, blink_turn's frames are 3.5e-4 of the face size
from the player's, against 6.5e-5 with these: tests/test_gltf_size.py), keyframes as written (no resampling),
names, materials and extras kept, the EXT (not KHR) extension, which three.js's MeshoptDecoder knows.

gltfpack is found as ``$FAPSTREAM_GLTFPACK``, else ``gltfpack`` on the PATH, else the one ``npm ci`` puts in a
fapstream checkout's ``node_modules``; :func:`check` fails before any work with how to install it.
"""

from __future__ import annotations

import json
import os
import shutil
import struct
import subprocess
from pathlib import Path

from ..errors import ConfigError, MissingDependency, RenderError
from ..util.atomic import atomic_path, temporary_run_folder

EXTENSION = "EXT_meshopt_compression"
ENV = "FAPSTREAM_GLTFPACK"
INSTALL = "npm install -g gltfpack"
CHECKOUT = Path(__file__).resolve().parents[2] / "node_modules" / ".bin" / "gltfpack"
SETTINGS = ("-cc", "-ce", "ext", "-vp", "16", "-ar", "16", "-af", "0", "-kn", "-km", "-ke")
FLOAT = 5126
_runs: dict[str, str | None] = {}  # gltfpack command -> why it does not run (None: it runs), probed once


def find_gltfpack() -> str | None:
    """The gltfpack command to run, or None when there is none."""
    env = os.environ.get(ENV)
    if env:
        return env
    found = shutil.which("gltfpack")
    if found:
        return found
    return str(CHECKOUT) if CHECKOUT.is_file() else None


def _why_not(exe: str) -> str | None:
    """Why ``exe -v`` does not run as gltfpack (None: it does)."""
    if exe not in _runs:
        try:
            r = subprocess.run([exe, "-v"], capture_output=True, text=True, timeout=120)
            text = (r.stdout + r.stderr).strip()
            _runs[exe] = None if r.returncode == 0 and "gltfpack" in text else (text.splitlines() or ["no output"])[-1]
        except (OSError, subprocess.TimeoutExpired) as e:
            _runs[exe] = str(e)
    return _runs[exe]


def check(path: str, weights_only: bool, avatar: bool) -> str:
    """The gltfpack command for writing ``path`` with the meshopt encoding; ConfigError for what it cannot make,
    MissingDependency (with how to install it) when gltfpack is absent or does not run."""
    if os.path.splitext(path)[1].lower() != ".glb":
        raise ConfigError(f"output {path}: the meshopt encoding writes a .glb (gltfpack's compressed buffer in the "
                          "file); name the output .glb, or choose the quantized or float encoding")
    if weights_only:
        raise ConfigError(f"output {path}: a weights-only clip has no mesh for the meshopt encoding to compress; "
                          "choose the quantized or float encoding")
    if avatar:
        raise ConfigError(f"output {path}: a clip on an avatar bank is the avatar file plus the animation, in the "
                          "avatar's own encoding; choose the quantized or float encoding")
    exe = find_gltfpack()
    if exe is None:
        raise MissingDependency(f"the meshopt encoding needs meshoptimizer's gltfpack, which is not installed: "
                                f"`{INSTALL}` (or `npm ci` in a fapstream checkout), or set {ENV} to its path")
    why = _why_not(exe)
    if why is not None:
        raise MissingDependency(f"the meshopt encoding needs meshoptimizer's gltfpack; {exe} does not run ({why}): "
                                f"`{INSTALL}`, or set {ENV} to a gltfpack that runs")
    return exe


def compress(path: str, exe: str, write_input) -> int:
    """Write ``path`` atomically: ``write_input(tmp)`` writes the float asset as a .glb, gltfpack compresses it,
    its weights keyframes and mesh node are put back (module docstring). Returns the bytes written."""
    with temporary_run_folder("meshopt") as tmp:
        src, out = os.path.join(tmp, "float.glb"), os.path.join(tmp, "meshopt.glb")
        write_input(src)
        try:
            r = subprocess.run([exe, *SETTINGS, "-i", src, "-o", out], capture_output=True, text=True)
        except OSError as e:
            raise RenderError(f"output {path}: cannot run gltfpack ({exe}): {e}") from e
        if r.returncode != 0 or not os.path.isfile(out):
            tail = " | ".join(ln for ln in (r.stdout + r.stderr).strip().splitlines()[-4:] if ln.strip())
            raise RenderError(f"output {path}: gltfpack failed (exit {r.returncode}): {tail or 'no message'}")
        doc, blob = read_glb(out)
        blob = restore_weights(doc, blob, *read_glb(src))
        mesh_on_named_node(doc)
        with atomic_path(path) as final:
            write_glb(final, doc, blob)
    return os.path.getsize(path)


# ------------------------------------------------------------------------------------ the .glb container


def read_glb(path: str) -> tuple[dict, bytes]:
    """(JSON document, BIN chunk) of a binary glTF."""
    with open(path, "rb") as fh:
        data = fh.read()
    magic, _version, _length = struct.unpack_from("<4sII", data, 0)
    if magic != b"glTF":
        raise ConfigError(f"{path}: not a binary glTF (expected the glTF magic)")
    n, kind = struct.unpack_from("<I4s", data, 12)
    doc = json.loads(data[20:20 + n])
    blob = b""
    if len(data) > 20 + n:
        m, kind = struct.unpack_from("<I4s", data, 20 + n)
        blob = data[28 + n:28 + n + m]
    return doc, blob


def write_glb(path: str, doc: dict, blob: bytes) -> None:
    """A binary glTF of ``doc`` with ``blob`` as its BIN chunk (buffer 0's byteLength set to it)."""
    doc["buffers"][0]["byteLength"] = len(blob)
    text = json.dumps(doc, separators=(",", ":")).encode("utf-8")
    text += b" " * ((-len(text)) % 4)
    blob += b"\0" * ((-len(blob)) % 4)
    with open(path, "wb") as fh:
        fh.write(struct.pack("<4sII", b"glTF", 2, 12 + 8 + len(text) + 8 + len(blob)))
        fh.write(struct.pack("<I4s", len(text), b"JSON") + text)
        fh.write(struct.pack("<I4s", len(blob), b"BIN\0") + blob)


# ------------------------------------------------------------------------------------ what is put back


def _weights_output(doc: dict) -> int | None:
    """The accessor of the first animation's morph weights keyframes, or None."""
    for a in doc.get("animations", [])[:1]:
        for ch in a["channels"]:
            if ch["target"]["path"] == "weights":
                return a["samplers"][ch["sampler"]]["output"]
    return None


def restore_weights(doc: dict, blob: bytes, src_doc: dict, src_blob: bytes) -> bytes:
    """``blob`` with the source's float32 weights keyframes appended (4-byte aligned) and ``doc``'s weights
    accessor pointed at them; ConfigError if the two do not hold the same number of values."""
    i, j = _weights_output(doc), _weights_output(src_doc)
    if i is None or j is None:
        return blob
    src = src_doc["accessors"][j]
    view = src_doc["bufferViews"][src["bufferView"]]
    start = view.get("byteOffset", 0) + src.get("byteOffset", 0)
    values = src_blob[start:start + 4 * src["count"]]
    acc = doc["accessors"][i]
    if acc["count"] != src["count"] or src["componentType"] != FLOAT:
        raise ConfigError(f"gltfpack changed the morph weights keyframes ({src['count']} float values in, "
                          f"{acc['count']} out); expected them as written")
    old = acc["bufferView"]
    blob += b"\0" * ((-len(blob)) % 4)
    view = {"buffer": 0, "byteOffset": len(blob), "byteLength": len(values)}
    if sum(a.get("bufferView") == old for a in doc["accessors"]) == 1:  # the 8-bit view was this accessor's alone
        doc["bufferViews"][old] = view  # its bytes stay in the buffer, unreferenced: a few kilobytes
    else:
        doc["bufferViews"].append(view)
        acc["bufferView"] = len(doc["bufferViews"]) - 1
    acc.update(componentType=FLOAT, byteOffset=0)
    acc.pop("normalized", None)
    return blob + values


def mesh_on_named_node(doc: dict) -> None:
    """Move a skinned mesh from gltfpack's unnamed child node back onto its named parent (``face``), dropping the
    child and its dequantisation transform (the inverse bind matrices hold it) and renumbering the nodes."""
    nodes = doc["nodes"]
    parent = {c: p for p, n in enumerate(nodes) for c in n.get("children", [])}
    for k, node in enumerate(nodes):
        p = parent.get(k)
        if "mesh" not in node or "skin" not in node or p is None or "mesh" in nodes[p] or node.get("name"):
            continue
        if nodes[p].get("children") != [k] or node.get("children"):
            continue
        for key in ("mesh", "skin", "weights"):
            if key in node:
                nodes[p][key] = node[key]
        del nodes[p]["children"]
        _drop_node(doc, k, p)
        return


def _drop_node(doc: dict, k: int, instead: int) -> None:
    """Remove node ``k``; references to it become ``instead``, later indices shift down by one."""
    def renum(i: int) -> int:
        i = instead if i == k else i
        return i - 1 if i > k else i

    del doc["nodes"][k]
    for n in doc["nodes"]:
        if "children" in n:
            n["children"] = [renum(c) for c in n["children"]]
    for s in doc.get("scenes", []):
        s["nodes"] = [renum(c) for c in s.get("nodes", [])]
    for s in doc.get("skins", []):
        s["joints"] = [renum(j) for j in s["joints"]]
        if "skeleton" in s:
            s["skeleton"] = renum(s["skeleton"])
    for a in doc.get("animations", []):
        for ch in a["channels"]:
            if "node" in ch["target"]:
                ch["target"]["node"] = renum(ch["target"]["node"])
