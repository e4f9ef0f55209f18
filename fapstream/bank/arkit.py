"""ARKit-52 weights on a bank: which entries are ARKit shapes, the meshes a capture makes through them, and a
capture made of solved weights.

- **Which entries** (:func:`arkit_entries`): an entry is an ARKit shape when its rig says so (an avatar's
  ``meta["arkit"]``, canonical name -> target; ICT-FaceKit's ``meta["ict_shapes"]``, ICT shape -> target; both kept
  in the bank's ``meta["rig_meta"]``) or when its label spells one (:func:`fapstream.arkit.canonical`). ICT-FaceKit's
  split shapes (``browInnerUp_L``/``_R``, ``cheekPuff_L``/``_R``) are two entries of one name: weights going in set
  each side to the shape's value, weights coming out are the mean of the sides (:mod:`fapstream.arkit.names`).
  A key-expression bank's entries are expressions, not shapes: it has none.
- **ARKit-named** (:func:`is_arkit`): at least :data:`MIN_SHAPES` (half) of the 52 shapes have an entry; a
  capture's other shapes are left out with a warning.
- **Gaze**: where the bank turns eyeballs (it has eye vertices) and has no ``eyeLook*`` entry, gaze is the eye
  rotation of FAPs 23-26 (as the rigs leave their gaze shapes out of a rig bank); the ``eyeLook*`` weights then
  follow the eye angles by the rule fitted on the real take (:data:`GAZE_RAD`, :data:`GAZE_REST`). Otherwise gaze
  is the ``eyeLook*`` entries.
- **Angles**: Live Link's columns against the player's FAP angles (:mod:`fapstream.face.pose`, MPEG-4 axes), the
  one place the signs are: eye yaw is the FAP's negated and eye pitch the FAP's own (checked on the real take:
  LeftEyeYaw grows with eyeLookInLeft, RightEyeYaw with eyeLookOutRight, both pitches with eyeLookDown*, so
  Live Link's yaw turns the gaze toward the face's right, -x, and its pitch down). The head follows the eyes'
  convention (a mirror in x: yaw and roll negated, pitch kept); the real take's head columns are all zero, so the
  head's signs are the eyes' rule, not a measurement. Eye roll has no FAP: 0 going out, ignored coming in.

:func:`capture_positions` makes the meshes as the player makes a frame
(:func:`~fapstream.bank.posed.frame_positions`: the blend, the eye rotations about their centres, then the head
about the pivot with the neck easing), so :class:`~fapstream.bank.encode.FapEncoder` reads the rotations back;
:func:`encode_capture` writes the stream. :func:`solved_capture` goes the other way: per-entry weights and FAP
angles to a :class:`~fapstream.arkit.Capture`.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Iterator

import numpy as np

from ..arkit import ARKIT_NAMES, N_ARKIT, Capture, canonical, format_timecode, read_capture
from ..arkit.names import SPLIT
from ..errors import ConfigError
from ..util.text import shorten
from .bank import Bank
from .posed import frame_positions

MIN_SHAPES = N_ARKIT // 2  # entries naming at least this many of the 52 shapes make a bank ARKit-named
CAPTURE_SUFFIXES = (".csv", ".json")  # captures read_capture reads, by suffix
FITTED_BANK = "ict@rig"  # the ARKit-named bank a stream is solved on when its own bank names no ARKit shapes
# Live Link (yaw, pitch, roll) = sign * the FAP angle of the same axis (the module's text)
HEAD_SIGNS = {"yaw": -1.0, "pitch": 1.0, "roll": -1.0}
EYE_SIGNS = {"yaw": -1.0, "pitch": 1.0}
# Live Link's eye angles from the eyeLook* weights, fitted on the real take (both eyes; residual 0.004 rad yaw,
# 0.009 rad pitch): yaw = GAZE_RAD * (In - Out - GAZE_REST in) toward the nose, pitch = GAZE_RAD * (Down - Up -
# GAZE_REST down). Live Link's zero angles are not the weights' zero: they come with eyeLookIn 0.106, eyeLookUp 0.039
GAZE_RAD = {"yaw": 0.605, "pitch": 0.555}
GAZE_REST = {"in": 0.106, "down": -0.039}
LOST_WEIGHT = 0.01  # a shape without an entry is reported when the capture moves it this far
_INDEX = {n: i for i, n in enumerate(ARKIT_NAMES)}
_GAZE = tuple(n for n in ARKIT_NAMES if n.startswith("eyeLook"))
ACCEPTS = ("ict, ict@rig, an avatar file (.glb, .gltf, .vrm) or a bank whose entries are named by ARKit shapes "
           f"(at least {MIN_SHAPES} of the 52)")


# -- which entries --------------------------------------------------------------------------------------------


def arkit_entries(bank: Bank) -> dict[str, tuple[int, ...]]:
    """``{canonical ARKit name: entries}`` of the bank's entries that are ARKit shapes, in ARKIT_NAMES order (two
    entries: the sides of a split shape); empty when there are none."""
    cached = bank.__dict__.get("_arkit_entries")
    if cached is not None:
        return cached
    index = {label: k for k, label in enumerate(bank.labels)}
    rig_meta = bank.meta.get("rig_meta") if isinstance(bank.meta.get("rig_meta"), dict) else {}
    named: list[tuple[str, str]] = []  # (canonical name, label)
    avatar = rig_meta.get("arkit")
    if isinstance(avatar, dict):  # an avatar: canonical -> the file's target name (the label is one of the two)
        named += [(c, c if c in index else t) for c, t in avatar.items() if isinstance(t, str)]
    ict = rig_meta.get("ict_shapes")
    if isinstance(ict, dict):  # ICT-FaceKit: its shape -> the target holding it
        named += [(canonical(s), t) for s, t in ict.items() if isinstance(s, str)]
    named += [(canonical(label), label) for label in bank.labels]
    found: dict[str, list[int]] = {}
    for name, label in named:
        if name not in _INDEX or label not in index:
            continue
        entries = found.setdefault(name, [])
        # one entry a shape; a split shape's two sides, one entry each
        if index[label] not in entries and (not entries or (name in SPLIT and len(entries) < 2)):
            entries.append(index[label])
    out = {n: tuple(sorted(found[n])) for n in ARKIT_NAMES if n in found}
    bank.__dict__["_arkit_entries"] = out
    return out


def is_arkit(bank: Bank) -> bool:
    """Whether the bank is ARKit-named: at least :data:`MIN_SHAPES` of the 52 shapes have entries."""
    return len(arkit_entries(bank)) >= MIN_SHAPES


def gaze_by_rotation(bank: Bank) -> bool:
    """Whether gaze on this bank is the eyeballs' rotation (it has eye vertices and no eyeLook* entry)."""
    return bool(bank.eye_vertices) and not any(n in arkit_entries(bank) for n in _GAZE)


def _rig_names_arkit(bank: Bank) -> bool:
    """Whether the bank's rig names at least :data:`MIN_SHAPES` ARKit shapes among its targets (its meta says)."""
    rig_meta = bank.meta.get("rig_meta") if isinstance(bank.meta.get("rig_meta"), dict) else {}
    names = set()
    for key in ("arkit", "ict_shapes"):
        if isinstance(rig_meta.get(key), dict):
            names.update(canonical(n) for n in rig_meta[key])
    return len(names - {None}) >= MIN_SHAPES


def refusal(bank: Bank) -> ConfigError:
    """The one line for a bank that cannot take ARKit weights."""
    return ConfigError(f"bank {shorten(bank.name)!r} cannot take ARKit weights: its entries name "
                       f"{len(arkit_entries(bank))} of the 52 ARKit shapes; ARKit weights play on {ACCEPTS}")


def source_bank(bank: Bank, spec=None) -> Bank:
    """The ARKit-named bank whose entries make a capture's meshes for ``bank``: the bank itself, or, for a
    key-expression bank of a rig that names ARKit shapes (``ict``), the rig bank of the same rig (``spec``, the
    bank's :class:`~fapstream.bank.sources.BankSpec`, says which); ConfigError (:func:`refusal`) otherwise."""
    if is_arkit(bank):
        return bank
    from .recipes import RIG
    from .sources import BankSpec, load_bank

    if spec is not None and spec.kind == "rig" and spec.recipes != RIG and _rig_names_arkit(bank):
        rig_bank = load_bank(BankSpec("rig", rig=spec.rig, recipes=RIG))
        if is_arkit(rig_bank) and rig_bank.V == bank.V and np.array_equal(rig_bank.neutral, bank.neutral):
            return rig_bank
    raise refusal(bank)


# -- angles -----------------------------------------------------------------------------------------------------


def fap_angles(capture: Capture) -> tuple[np.ndarray, np.ndarray]:
    """(head (F, 3) pitch, yaw, roll; eyes (F, 2, 2) [left, right] x [yaw, pitch]) in the FAPs' radians from the
    capture's Live Link angles (zero without head angles; from its eyeLook* weights without eye angles)."""
    F = capture.frames
    head = np.zeros((F, 3))
    if capture.head is not None:
        head[:] = capture.head[:, [1, 0, 2]] * [HEAD_SIGNS["pitch"], HEAD_SIGNS["yaw"], HEAD_SIGNS["roll"]]
    eyes = np.zeros((F, 2, 2))
    live = capture.eyes[:, :, :2] if capture.eyes is not None else gaze_angles(capture.weights)
    eyes[:] = live * [EYE_SIGNS["yaw"], EYE_SIGNS["pitch"]]
    return head, eyes


def livelink_angles(head: np.ndarray, eyes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(head (F, 3) yaw, pitch, roll; eyes (F, 2, 3) yaw, pitch, roll) in Live Link's radians from FAP angles
    (head (F, 3) pitch, yaw, roll; eyes (F, 2, 2) yaw, pitch): the inverse of :func:`fap_angles`."""
    head = np.asarray(head, np.float64).reshape(-1, 3)
    eyes = np.asarray(eyes, np.float64).reshape(-1, 2, 2)
    out_head = head[:, [1, 0, 2]] * [HEAD_SIGNS["yaw"], HEAD_SIGNS["pitch"], HEAD_SIGNS["roll"]]
    out_eyes = np.zeros((len(eyes), 2, 3))
    out_eyes[:, :, :2] = eyes * [EYE_SIGNS["yaw"], EYE_SIGNS["pitch"]]
    return out_head, out_eyes


def gaze_angles(weights: np.ndarray) -> np.ndarray:
    """(F, 2, 2) Live Link eye [yaw, pitch] of (F, 52) weights' eyeLook* shapes (:data:`GAZE_RAD`)."""
    w = np.asarray(weights, np.float64)

    def g(name):
        return w[:, _INDEX[name]]

    out = np.zeros((len(w), 2, 2))
    for row, side in enumerate(("Left", "Right")):
        inward = g(f"eyeLookIn{side}") - g(f"eyeLookOut{side}") - GAZE_REST["in"]
        out[:, row, 0] = GAZE_RAD["yaw"] * (inward if side == "Left" else -inward)  # yaw turns toward -x
        out[:, row, 1] = GAZE_RAD["pitch"] * (g(f"eyeLookDown{side}") - g(f"eyeLookUp{side}") - GAZE_REST["down"])
    return out


def gaze_weights(eyes_livelink: np.ndarray) -> dict[str, np.ndarray]:
    """``{eyeLook* name: (F,) weight}`` of Live Link eye angles (F, 2, >=2): the inverse of :func:`gaze_angles`,
    one shape of each pair, clipped to [0, 1]."""
    e = np.asarray(eyes_livelink, np.float64)
    out = {}
    for row, side in enumerate(("Left", "Right")):
        yaw = e[:, row, 0] if side == "Left" else -e[:, row, 0]
        inward = yaw / GAZE_RAD["yaw"] + GAZE_REST["in"]
        down = e[:, row, 1] / GAZE_RAD["pitch"] + GAZE_REST["down"]
        for name, value in ((f"eyeLookIn{side}", inward), (f"eyeLookOut{side}", -inward),
                            (f"eyeLookDown{side}", down), (f"eyeLookUp{side}", -down)):
            out[name] = np.clip(value, 0.0, 1.0)
    return out


# -- a capture's meshes -----------------------------------------------------------------------------------------


def entry_weights(bank: Bank, weights: np.ndarray) -> np.ndarray:
    """(F, K) entry weights of (F, 52) ARKit weights: each shape's entries get its weight (both sides of a split
    shape), other entries 0."""
    w = np.asarray(weights, np.float64).reshape(-1, N_ARKIT)
    out = np.zeros((len(w), bank.K))
    for name, entries in arkit_entries(bank).items():
        out[:, list(entries)] = w[:, [_INDEX[name]]]
    return out


def capture_meshes(bank: Bank, capture: Capture, frames: range | None = None, dtype=np.float32
                   ) -> Iterator[np.ndarray]:
    """(V, 3) meshes of the capture's frames (all, or ``frames``) through the ARKit-named bank's entries, posed as
    the player poses a frame (the module's text)."""
    if not is_arkit(bank):
        raise refusal(bank)
    frames = range(capture.frames) if frames is None else frames
    head, eyes = fap_angles(capture)
    rotate = gaze_by_rotation(bank)
    for i in frames:
        yield frame_positions(bank, entry_weights(bank, capture.weights[i]), head[i],
                              eyes[i] if rotate else None, dtype=dtype)


def capture_positions(bank: Bank, capture: Capture, frames: range | None = None, dtype=np.float32) -> np.ndarray:
    """(F, V, 3) meshes of the capture's frames (all, or ``frames``): :func:`capture_meshes` stacked (a whole
    long take is large: iterate :func:`capture_meshes` instead)."""
    n = capture.frames if frames is None else len(frames)
    out = np.empty((n, bank.V, 3), dtype)
    for j, pos in enumerate(capture_meshes(bank, capture, frames, dtype)):
        out[j] = pos
    return out


def capture_warnings(bank: Bank, capture: Capture) -> list[str]:
    """The capture's own warnings, shapes it moves that the bank has no entry for, and rows that are not one frame
    apart (a stream numbers frames one after another)."""
    out = list(capture.warnings)
    entries = arkit_entries(bank)
    gaze = gaze_by_rotation(bank)
    peak = capture.weights.max(axis=0)
    lost = [f"{n} (up to {peak[_INDEX[n]]:.2f})" for n in ARKIT_NAMES
            if n not in entries and peak[_INDEX[n]] >= LOST_WEIGHT and not (gaze and n in _GAZE)]
    if lost:
        out.append(f"bank {shorten(bank.name)!r} has no entry for {', '.join(lost)}: left out")
    if capture.frames > 1:
        steps = np.diff(capture.times) * capture.fps
        gaps = int(np.sum(np.round(steps) > 1))
        if gaps:
            out.append(f"{capture.source or 'capture'}: {gaps} row(s) come more than one frame after the last (frames "
                       f"the capture dropped); the stream numbers its {capture.frames} frames one after another at "
                       f"{capture.fps:g} fps")
    return out


# -- in: a capture as a FAP stream ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class Encoded:
    """What :func:`encode_capture` wrote: frames, their rate, the ARKit-named bank that made the meshes, warnings."""

    frames: int
    fps: float
    source_bank: str
    warnings: tuple[str, ...]


def encode_capture(capture: str | os.PathLike, bank: Bank | str, output: str | os.PathLike, fps: float | None = None,
                   rotations: bool = True) -> Encoded:
    """Encode a capture (any file :func:`fapstream.arkit.read_capture` reads) as a FAP 2.1 stream on ``bank`` (a
    Bank or a bank spec): meshes through the ARKit-named bank (:func:`source_bank`), encoded by
    :class:`~fapstream.bank.encode.FapEncoder` with head and eye rotations, at the capture's rate, one FAP frame a
    capture frame. ``fps`` is the rate of a file that carries none. Atomic: nothing is written on failure."""
    from ..mpeg4.fapfile import write_fap
    from ..util.atomic import check_writable_folder
    from ..util.paths import check_distinct
    from .encode import FapEncoder
    from .sources import BankSpec, load_bank

    capture, output = os.fspath(capture), os.fspath(output)
    spec = None if isinstance(bank, Bank) else BankSpec.parse(bank)
    check_distinct({"capture": capture, "bank": (spec.files() or [None])[0] if spec is not None else None},
                   {"output": output})
    check_writable_folder(output)
    cap = read_capture(capture, fps=fps)
    bank = bank if spec is None else load_bank(spec)
    meshes = source_bank(bank, spec)
    enc = FapEncoder(bank, rotations=rotations)
    frames = (enc.frame(i, np.asarray(p, np.float64)) for i, p in enumerate(capture_meshes(meshes, cap)))
    try:
        n = write_fap(output, frames, cap.fps, name=os.path.basename(output), nframes=cap.frames)
    except ValueError as e:  # a value the .fap format cannot hold (beyond its documented range)
        raise ConfigError(f"{capture}: {e}") from None
    return Encoded(n, cap.fps, meshes.name, tuple(capture_warnings(meshes, cap)))


# -- out: solved weights as a capture -----------------------------------------------------------------------------


def arkit_weights(bank: Bank, weights: np.ndarray, eyes: np.ndarray | None = None) -> np.ndarray:
    """(F, 52) ARKit weights of (F, K) entry weights on an ARKit-named bank: a shape's entry weight (the mean of a
    split shape's sides), clipped to [0, 1]; eyeLook* from the FAP eye angles ``eyes`` (F, 2, 2) where gaze is
    the eyes' rotation; shapes without an entry 0."""
    w = np.asarray(weights, np.float64).reshape(-1, bank.K)
    out = np.zeros((len(w), N_ARKIT))
    for name, entries in arkit_entries(bank).items():
        out[:, _INDEX[name]] = w[:, list(entries)].mean(axis=1)
    if eyes is not None and gaze_by_rotation(bank):
        _, live = livelink_angles(np.zeros((len(w), 3)), eyes)
        for name, values in gaze_weights(live).items():
            out[:, _INDEX[name]] = values
    return np.clip(out, 0.0, 1.0)


def solved_capture(bank: Bank, weights: np.ndarray, head: np.ndarray, eyes: np.ndarray, fps: float,
                   start: int = 0, source: str | None = None, warnings: tuple[str, ...] = ()) -> Capture:
    """A :class:`~fapstream.arkit.Capture` of solved frames on an ARKit-named bank: (F, K) entry weights, FAP angles
    (head (F, 3) pitch, yaw, roll; eyes (F, 2, 2)); frame i at (start + i) / fps, its timecode in Live Link's
    style from that time."""
    if not is_arkit(bank):
        raise refusal(bank)
    w = arkit_weights(bank, weights, eyes)
    live_head, live_eyes = livelink_angles(head, eyes)
    times = np.arange(len(w)) / fps
    codes = tuple(format_timecode((start + i) / fps) for i in range(len(w)))
    return Capture(w.astype(np.float32), times, fps, live_head, live_eyes, codes, source, warnings)


def missing_shapes(bank: Bank) -> list[str]:
    """The ARKit shapes a solve on this bank cannot give (no entry; eyeLook* count as given where gaze is the eyes'
    rotation): written as 0."""
    entries, gaze = arkit_entries(bank), gaze_by_rotation(bank)
    return [n for n in ARKIT_NAMES if n not in entries and not (gaze and n in _GAZE)]


# -- a round trip's error -----------------------------------------------------------------------------------------


@dataclass(frozen=True)
class MeshError:
    """Meshes of one capture against another's through a bank's entries, on the face skin (the bank's skin
    vertices): ``ratio`` = ``error`` / ``motion`` (mean vertex distance between them / mean vertex distance of the
    reference from the neutral, model units); per shape (ARKIT_NAMES order), ``weight_error`` the mean absolute
    weight difference and ``share`` the mesh error that difference alone makes (times the shape's mean skin
    motion at weight 1), over ``motion``."""

    ratio: float
    error: float
    motion: float
    weight_error: np.ndarray
    share: np.ndarray


def mesh_error(bank: Bank, reference: Capture, other: Capture, chunk: int = 64) -> MeshError:
    """:class:`MeshError` of ``other``'s meshes against ``reference``'s (the same frame count) on ``bank``, made by
    :func:`capture_meshes` ``chunk`` frames at a time."""
    if reference.frames != other.frames:
        raise ConfigError(f"captures of {reference.frames} and {other.frames} frames: expected the same frame count")
    skin = np.arange(bank.V) if bank.skin_vertices is None else np.asarray(bank.skin_vertices)
    neutral = bank.neutral[skin]
    err = motion = 0.0
    for lo in range(0, reference.frames, chunk):
        frames = range(lo, min(lo + chunk, reference.frames))
        for a, b in zip(capture_meshes(bank, reference, frames), capture_meshes(bank, other, frames), strict=True):
            err += float(np.linalg.norm(a[skin] - b[skin], axis=1).mean())
            motion += float(np.linalg.norm(a[skin] - neutral, axis=1).mean())
    err, motion = err / reference.frames, motion / reference.frames
    diff = np.abs(reference.weights.astype(np.float64) - other.weights).mean(axis=0)
    unit = np.zeros(N_ARKIT)
    for name, entries in arkit_entries(bank).items():
        unit[_INDEX[name]] = np.linalg.norm(bank.disp[list(entries)][:, skin].sum(axis=0), axis=1).mean()
    scale = motion if motion > 0 else 1.0
    return MeshError(err / scale, err, motion, diff, diff * unit / scale)
