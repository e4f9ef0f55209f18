"""Exporting every frame's mesh: an ``.npz`` (``positions`` F x V x 3 float32 in the bank's vertex
order, ``faces``, ``fps``, ``neutral``) or a numbered OBJ sequence (``out_%04d.obj``), for Blender and evaluation
scripts. Written frame by frame (memory does not grow with the clip) and atomically.

The meshes are the player's, in the bank's coordinates; on a bank built from an avatar file they are taken to
that file's world (``rig_to_file``, :func:`fapstream.gltf.avatar.rig_to_file`: metres, the file's axes), so they
lie where the avatar and its animated glTF do, and the ``.npz`` holds that 4x4 matrix as ``rig_to_file`` (its
inverse gives the bank's coordinates back)."""

from __future__ import annotations

import os
import shutil
import tempfile
import zipfile

import numpy as np

from ..bank.bank import Bank
from ..errors import ConfigError
from ..gltf.avatar import rig_to_file
from ..importers.meshio import write_obj
from ..util.atomic import atomic_path
from ..util.paths import Numbered


def check_mesh_target(target: str) -> str:
    """Return the export kind ("npz" or "obj") of a target path, or raise ConfigError."""
    if target.endswith(".npz"):
        return "npz"
    if target.endswith(".obj"):
        if "%" not in target:
            raise ConfigError(f"{target}: an OBJ export needs a frame-number pattern such as out_%04d.obj")
        try:
            target % 0
        except (TypeError, ValueError):
            raise ConfigError(f"{target}: the pattern must hold one integer field such as %04d") from None
        return "obj"
    raise ConfigError(f"{target}: mesh export writes .npz or an OBJ pattern (out_%04d.obj)")


def mesh_files(target: str, n_frames: int) -> dict:
    """The files an export of ``n_frames`` frames to ``target`` writes, by role: the ``.npz``, or the OBJ pattern's
    names for frames 0..n-1 (a :class:`~fapstream.util.paths.Numbered` set)."""
    if check_mesh_target(target) == "obj":
        return {"export_meshes": Numbered(target, n_frames)}
    return {"export_meshes": target}


def export_meshes(source, bank: Bank, target: str, fps: float) -> int:
    """Write every frame of ``source`` (``positions(i)``) to ``target``; returns the frame count."""
    kind = check_mesh_target(target)
    n = len(source)
    to_file = rig_to_file(bank)

    def placed(p: np.ndarray) -> np.ndarray:
        return p if to_file is None else p @ to_file[:3, :3].T.astype(p.dtype) + to_file[:3, 3].astype(p.dtype)

    if kind == "npz":
        members = [("faces", bank.faces.astype(np.int32)), ("fps", np.array(float(fps))),
                   ("neutral", placed(bank.neutral).astype(np.float32))]
        if to_file is not None:
            members.append(("rig_to_file", to_file))
        with atomic_path(target) as tmp:
            with tempfile.TemporaryDirectory(dir=os.path.dirname(os.path.abspath(target))) as work:
                pos_path = os.path.join(work, "positions.npy")
                mm = np.lib.format.open_memmap(pos_path, mode="w+", dtype=np.float32, shape=(n, bank.V, 3))
                for i in range(n):
                    mm[i] = placed(source.positions(i))
                mm.flush()
                del mm
                with zipfile.ZipFile(tmp, "w", zipfile.ZIP_STORED, allowZip64=True) as z:
                    z.write(pos_path, "positions.npy")
                    for name, arr in members:
                        with z.open(f"{name}.npy", "w") as fh:
                            np.lib.format.write_array(fh, np.asarray(arr))
        return n
    folder = os.path.dirname(os.path.abspath(target))
    staging = tempfile.mkdtemp(prefix=".fapstream-obj-", dir=folder)
    try:
        names = []
        for i in range(n):
            name = os.path.basename(target % i)
            write_obj(os.path.join(staging, name), placed(source.positions(i)), bank.faces)
            names.append(name)
        for name in names:
            os.replace(os.path.join(staging, name), os.path.join(folder, name))
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    return n
