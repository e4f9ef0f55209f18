"""Whether a batch job must run again: its outputs, manifest and inputs against what the job asks for.

A resumed batch skips a job's render when the manifest beside its output records the same input, options (those
that can change the output), library versions and input files (size, mtime, SHA-256), and every output file is
there, complete and holds the recorded frames; otherwise :func:`resume_reason` says why the job runs.
"""

from __future__ import annotations

import contextlib
import json
import os

from ..util.jsonio import file_sha256
from ..util.text import one_line
from .batch_report import show_path
from .config import Job, job_output_kind, output_side_files
from .options import RESUME_IGNORES, PlayOptions
from .provenance import manifest_path_for


def file_fingerprint(path: str) -> dict:
    """Size, mtime and SHA-256 of a file: how a resumed batch tells whether an input changed."""
    st = os.stat(path)
    return {"size": st.st_size, "mtime_ns": st.st_mtime_ns, "sha256": file_sha256(path)}


def job_input_files(job: Job) -> list[str]:
    """The files a job's output depends on: the .fap, the audio, and the bank's files (a bank file, a recipes
    file; the built-in head is covered by versions)."""
    from ..bank.sources import BankSpec

    out = [job.input]
    if job.options.audio:
        out.append(job.options.audio)
    out += BankSpec.parse(job.options.bank).files()
    return [os.path.abspath(p) for p in out]


def _same_file(recorded: dict | None, path: str) -> bool:
    if not isinstance(recorded, dict) or not os.path.isfile(path):
        return False
    st = os.stat(path)
    if st.st_size != recorded.get("size"):
        return False
    if st.st_mtime_ns == recorded.get("mtime_ns"):
        return True
    return file_sha256(path) == recorded.get("sha256")  # touched but unchanged (a fresh checkout, a copy)


def options_record(opts: PlayOptions) -> dict:
    """A job's options as the manifest records them, minus the ones that cannot change the output."""
    return opts.record(lambda o: o.output)


def _mapping(value) -> dict:
    return value if isinstance(value, dict) else {}  # a hand-edited manifest: the job then just runs again


def _recorded_frames(manifest: dict) -> int | None:
    n = manifest.get("frames")
    return n if isinstance(n, int) and not isinstance(n, bool) and n > 0 else None


def _has_sequence(job: Job) -> bool:
    meshes = job.options.export_meshes
    return bool(job.output and job_output_kind(job.output) == "png-sequence") or bool(meshes and "%" in meshes)


def _output_files(job: Job, n: int):
    """(kind, path) of every file the job's outputs consist of, for ``n`` frames (lazily: ``n`` comes from a file)."""
    if job.output:
        kind = job_output_kind(job.output)
        if kind == "png-sequence":
            folder, pattern = os.path.split(job.output)
            yield from (("png-frame", os.path.join(folder, pattern % i)) for i in range(n))
        else:
            yield kind, job.output
            yield from (("side", side) for side in output_side_files(job.output).values())
    target = job.options.export_meshes
    if target:
        if "%" in target:
            yield from (("obj-frame", target % i) for i in range(n))
        else:
            yield "npz", target


def _outputs_exist(job: Job, manifest: dict) -> bool:
    n = _recorded_frames(manifest)
    if n is None and _has_sequence(job):
        return False
    return all(os.path.isfile(path) for _, path in _output_files(job, n or 0))


_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
_PNG_END = b"\x00\x00\x00\x00IEND\xaeB`\x82"  # the empty IEND chunk every complete PNG ends with


def output_problem(job: Job, manifest: dict) -> str | None:
    """None if every output of ``job`` is readable and holds the manifest's frames, else what is wrong with it."""
    # a 0-byte, truncated or unreadable output is rendered again, never skipped
    n = _recorded_frames(manifest)
    if n is None:
        return "manifest records no frame count"
    for kind, path in _output_files(job, n):
        problem = _file_problem(kind, path, n)
        if problem is not None:
            return f"output {show_path(path)} {problem}"
    return None


def _file_problem(kind: str, path: str, frames: int) -> str | None:
    try:
        size = os.path.getsize(path)
    except OSError:
        return "is missing"
    if size == 0:
        return "is empty"
    try:
        if kind in ("video", "gif"):
            from ..render.ffmpeg import count_frames

            got = count_frames(path)
        elif kind == "png":
            from PIL import Image

            with Image.open(path) as im:
                im.load()  # decodes every row: a truncated file fails here
            got = 1
        elif kind == "png-frame":
            with open(path, "rb") as fh:
                head = fh.read(len(_PNG_SIGNATURE))
                fh.seek(max(0, size - len(_PNG_END)))
                tail = fh.read()
            if head != _PNG_SIGNATURE or tail != _PNG_END:
                return "is not a complete PNG"
            return None
        elif kind == "npz":
            got = _npz_frames(path)
        elif kind == "gltf":  # its animation's keyframes (a .gltf's buffer is read too: a missing one fails here)
            from ..gltf.rebuild import GltfFile

            got = GltfFile(path).frames()
        elif kind == "side":  # a side file (a .gltf's buffer): its owner's check reads it
            return None
        else:  # an OBJ frame: text whose every line ends in a newline, so a file cut mid-line shows it
            with open(path, "rb") as fh:
                fh.seek(size - 1)
                return None if fh.read(1) == b"\n" else "is cut off (no newline at its end)"
    except Exception as e:  # whatever a damaged file makes a reader raise, the answer is the same: render again
        return f"is unreadable ({one_line(f'{type(e).__name__}: {e}', 160)})"
    if got != frames:
        return f"holds {got} of the {frames} frames the manifest records"
    return None


def _npz_frames(path: str) -> int:
    """Frames in an exported .npz (the first axis of positions), from the checked headers: no data is read."""
    from ..util.npzio import Npz

    # the headers are checked against the members' real sizes, so a cut-off member shows here too
    with Npz(path, "mesh export", streamed=("positions",)) as z:
        return int(z.member("positions").shape[0])


def resume_reason(job: Job, now_versions: dict) -> str | None:
    """None if the job's complete output and manifest match its config (a resumed batch may skip its render),
    else why it runs."""
    target = job.output or job.options.export_meshes
    mpath = manifest_path_for(target)
    try:
        with open(mpath, encoding="utf-8") as fh:
            manifest = json.load(fh)
    except FileNotFoundError:
        return "no manifest"
    except (OSError, ValueError) as e:
        return f"unreadable manifest ({e})"
    if not isinstance(manifest, dict):
        return "unreadable manifest (not a JSON object)"
    if not _outputs_exist(job, manifest):
        return "output missing"
    if manifest.get("input") != os.path.abspath(job.input):
        return "input changed"
    old = dict(_mapping(manifest.get("options")))
    for k in RESUME_IGNORES:
        old.pop(k, None)
    new = options_record(job.options)
    if old != new:
        changed = sorted(k for k in set(old) | set(new) if old.get(k) != new.get(k))
        return f"options changed ({', '.join(changed)})"
    if manifest.get("versions") != now_versions:
        return "library versions changed"
    recorded = _mapping(_mapping(manifest.get("batch")).get("inputs"))
    for path in job_input_files(job):
        if not _same_file(recorded.get(path), path):
            return f"{os.path.basename(path)} changed"
    # last: it reads the outputs (a video is decoded to count its frames)
    return output_problem(job, manifest)



def manifest_frames(job: Job) -> int | None:
    """The frame count the job's manifest records, or None (no manifest, or an unreadable one)."""
    with contextlib.suppress(OSError, ValueError):
        with open(manifest_path_for(job.output or job.options.export_meshes), encoding="utf-8") as fh:
            return json.load(fh).get("frames")
    return None
