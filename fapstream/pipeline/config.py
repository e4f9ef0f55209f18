"""The YAML configuration schema, shared by ``fapplay --config`` and batch files.

A config file is a mapping of play options (the same names as the command-line flags, with ``_``
for ``-``). A batch file has ``defaults:`` (play options) and ``jobs:``, a list of mappings each
naming its ``input`` (.fap) and ``output`` plus any override, and optionally ``name`` and
``golden`` (a folder of reference frames to check). Relative paths are relative to the YAML
file's folder. Every problem (unknown key, wrong type, missing file) is reported before anything is
rendered, with the YAML path and line: ``jobs.yaml:12: jobs[3].size: expected WxH with multiples of
16, got 641x480``.

Keys (all optional; defaults in brackets):

  bank            bank file or rig word [default]        solver      ga | ga-paper | nnls | rbf [ga]
  solver_options  mapping passed to the solver            seed        integer [0]
  size            WxH, multiples of 16 [640x480]          fps         output frame rate [the stream's]
  frames          START:END output frames [all]           audio       audio file muxed into the video
  gl              auto | egl | osmesa [auto]              msaa        0 | 2 | 4 | 8 [0]
  camera          {yaw, pitch, distance, fov} degrees/model units
  background      [r, g, b] in 0..1 or "#rrggbb"          masked      zero | hold | free [zero]
  workers         processes, 0 = auto [auto]              crf         0..51 [18]
  preset          x264 preset [veryfast]                  video       true | false [true]
  export_meshes   .npz or out_%04d.obj                    strict      reject non-standard .fap syntax [false]
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass, field, fields, replace

from ..errors import ConfigError
from ..mpeg4.motion import MASKED_POLICIES
from .play import PlayOptions
from ..util.yamlio import line_of, load_yaml

GL_CHOICES = ("auto", "egl", "osmesa")
X264_PRESETS = ("ultrafast", "superfast", "veryfast", "faster", "fast", "medium", "slow", "slower", "veryslow")
JOB_ONLY = ("input", "output", "name", "golden", "golden_frames", "tolerance")


class _Where:
    """Names a place in a YAML file for error messages: ``file:line: path``."""

    def __init__(self, path: str, container, key, prefix: str):
        self.path, self.container, self.key, self.prefix = path, container, key, prefix

    def error(self, message: str) -> ConfigError:
        line = line_of(self.container, self.key)
        loc = f"{self.path}:{line}" if line else self.path
        return ConfigError(f"{loc}: {self.prefix}: {message}")


def parse_size(value, where=None) -> tuple[int, int]:
    """``"640x480"`` or ``[640, 480]`` -> (640, 480), multiples of 16."""
    try:
        if isinstance(value, str):
            w, h = (int(x) for x in value.lower().split("x"))
        else:
            w, h = (int(x) for x in value)
    except (TypeError, ValueError):
        raise _err(where, f"expected WxH such as 640x480, got {value!r}") from None
    if w <= 0 or h <= 0 or w % 16 or h % 16:
        raise _err(where, f"expected WxH with multiples of 16, got {w}x{h}")
    return w, h


def parse_frames(value, where=None) -> tuple[int | None, int | None]:
    """``"10:50"``, ``"10:"``, ``":50"`` or ``[10, 50]`` -> (start, end) output frames, end exclusive."""
    try:
        if isinstance(value, str):
            a, sep, b = value.partition(":")
            if not sep:
                raise ValueError
            return (int(a) if a.strip() else None, int(b) if b.strip() else None)
        a, b = value
        return (None if a is None else int(a), None if b is None else int(b))
    except (TypeError, ValueError):
        raise _err(where, f"expected START:END frame numbers such as 0:100, got {value!r}") from None


def parse_background(value, where=None) -> tuple[float, float, float]:
    """``"#334455"`` or ``[0.2, 0.3, 0.4]`` -> RGB floats in 0..1."""
    try:
        if isinstance(value, str):
            v = value.lstrip("#")
            if len(v) != 6:
                raise ValueError
            rgb = tuple(int(v[i:i + 2], 16) / 255.0 for i in (0, 2, 4))
        else:
            rgb = tuple(float(x) for x in value)
        if len(rgb) != 3 or not all(0.0 <= c <= 1.0 for c in rgb):
            raise ValueError
        return rgb
    except (TypeError, ValueError):
        raise _err(where, f"expected \"#rrggbb\" or [r, g, b] in 0..1, got {value!r}") from None


def parse_camera(value, where=None) -> dict:
    """``{yaw: 30, pitch: 5, distance: 60, fov: 25}`` -> renderer camera settings."""
    if not isinstance(value, dict):
        raise _err(where, f"expected a mapping with yaw, pitch, distance, fov, got {value!r}")
    names = {"yaw": "yaw_deg", "pitch": "pitch_deg", "distance": "distance", "fov": "fov_deg"}
    out = {}
    for k, v in value.items():
        if k not in names:
            raise _err(where, f"unknown camera key {k!r} (expected yaw, pitch, distance, fov)")
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise _err(where, f"camera.{k}: expected a number, got {v!r}")
        out[names[k]] = float(v)
    return out


TOLERANCE_KEYS = {"pixel": (int, 0, 255), "fraction": (float, 0.0, 1.0), "mean": (float, 0.0, 255.0)}


def parse_tolerance(value, where=None) -> dict:
    """``{pixel: 8, fraction: 0.002, mean: 1.0}`` or ``"pixel=8,fraction=0.002,mean=1"`` -> golden tolerance keys."""
    if isinstance(value, str):
        items = {}
        for part in value.split(","):
            k, sep, v = part.partition("=")
            if not sep:
                raise _err(where, f"expected KEY=VALUE pairs such as pixel=8,fraction=0.002,mean=1, got {value!r}")
            items[k.strip()] = v.strip()
    elif isinstance(value, dict):
        items = dict(value)
    else:
        raise _err(where, f"expected a mapping with pixel, fraction, mean, got {value!r}")
    out = {}
    for k, v in items.items():
        if k not in TOLERANCE_KEYS:
            raise _err(where, f"unknown tolerance key {k!r} (expected pixel, fraction, mean)")
        kind, lo, hi = TOLERANCE_KEYS[k]
        try:
            if isinstance(v, bool):
                raise ValueError
            x = float(v)
            if kind is int and not x.is_integer():
                raise ValueError
        except (TypeError, ValueError):
            raise _err(where, f"tolerance {k}: expected a number, got {v!r}") from None
        if not lo <= x <= hi:
            raise _err(where, f"tolerance {k}: expected {lo}..{hi}, got {v!r}")
        out[k] = kind(x)
    return out


def _err(where, message):
    return where.error(message) if where is not None else ConfigError(message)


def _number(kind, lo=None, hi=None, allow_none=False):
    def parse(value, where):
        if value is None and allow_none:
            return None
        ok = isinstance(value, (int, float)) and not isinstance(value, bool)
        if kind is int:
            ok = ok and float(value).is_integer()
        if not ok or (lo is not None and value < lo) or (hi is not None and value > hi):
            rng = f" in {lo}..{hi}" if lo is not None and hi is not None else f" >= {lo}" if lo is not None else ""
            raise where.error(f"expected {'a whole number' if kind is int else 'a number'}{rng}, got {value!r}")
        return kind(value)
    return parse


def _choice(options):
    def parse(value, where):
        if value not in options:
            raise where.error(f"expected one of {', '.join(map(str, options))}, got {value!r}")
        return value
    return parse


def _bool(value, where):
    if not isinstance(value, bool):
        raise where.error(f"expected true or false, got {value!r}")
    return value


def _text(value, where):
    if not isinstance(value, str) or not value:
        raise where.error(f"expected a text value, got {value!r}")
    return value


def _mapping(value, where):
    if not isinstance(value, dict):
        raise where.error(f"expected a mapping, got {value!r}")
    return dict(value)


def _workers(value, where):
    if value in ("auto", None, 0):
        return None
    return _number(int, 1)(value, where)


def _solver(value, where):
    from ..solve.base import solver_names

    return _choice(solver_names())(value, where)


# key -> (parser, PlayOptions field, is a path to resolve)
SCHEMA = {
    "bank": (_text, "bank", "bank"),
    "solver": (_solver, "solver", None),
    "solver_options": (_mapping, "solver_options", None),
    "seed": (_number(int, 0), "seed", None),
    "size": (parse_size, "size", None),
    "fps": (_number(float, 0.001), "fps", None),
    "frames": (parse_frames, "frames", None),
    "audio": (_text, "audio", "input"),
    "gl": (_choice(GL_CHOICES), "gl", None),
    "msaa": (_choice((0, 2, 4, 8)), "msaa", None),
    "camera": (parse_camera, "camera", None),
    "background": (parse_background, "background", None),
    "masked": (_choice(MASKED_POLICIES), "masked", None),
    "workers": (_workers, "workers", None),
    "crf": (_number(int, 0, 51), "crf", None),
    "preset": (_choice(X264_PRESETS), "preset", None),
    "video": (_bool, "video", None),
    "export_meshes": (_text, "export_meshes", "output"),
    "strict": (_bool, "strict", None),
}


def _resolve(path: str, base: str) -> str:
    path = os.path.expanduser(path)
    return path if os.path.isabs(path) else os.path.normpath(os.path.join(base, path))


def _resolve_bank(spec: str, base: str) -> str:
    """Bank files and ict:/dir: paths are relative to the YAML file; rig words stay as they are."""
    kind, sep, rest = spec.partition(":")
    if sep and kind in ("ict", "dir"):
        path, at, recipes = rest.partition("@")
        out = f"{kind}:{_resolve(path, base)}"
        if at:
            out += "@" + (_resolve(recipes, base) if recipes.endswith((".yaml", ".yml")) else recipes)
        return out
    if spec.endswith(".npz"):
        return _resolve(spec, base)
    return spec


def apply_mapping(opts: PlayOptions, doc: dict, path: str, prefix: str, base: str,
                  allowed_extra: tuple = ()) -> tuple[PlayOptions, dict]:
    """Apply YAML play options onto ``opts``; returns (new options, the extra keys' raw values)."""
    changes = {}
    extra = {}
    for key, value in doc.items():
        where = _Where(path, doc, key, f"{prefix}{key}" if prefix else str(key))
        if key in allowed_extra:
            extra[key] = value
            continue
        if key not in SCHEMA:
            known = ", ".join(list(SCHEMA) + list(allowed_extra))
            raise where.error(f"unknown key (expected one of {known})")
        parse, fname, kind = SCHEMA[key]
        v = parse(value, where)
        if kind == "input" and v is not None:
            v = _resolve(v, base)
            if not os.path.isfile(v):
                raise where.error(f"no such file {v}")
        elif kind == "output" and v is not None:
            v = _resolve(v, base)
        elif kind == "bank":
            v = _resolve_bank(v, base)
            if v.endswith(".npz") and not os.path.isfile(v):
                raise where.error(f"no such bank file {v}")
        changes[fname] = v
    return replace(opts, **changes), extra


def load_config(path: str, opts: PlayOptions | None = None) -> PlayOptions:
    """Play options from a ``--config`` YAML file (a mapping of the keys above)."""
    doc = load_yaml(path)
    if doc is None:
        doc = {}
    if not isinstance(doc, dict):
        raise ConfigError(f"{path}:1: expected a mapping of play options")
    if "jobs" in doc:
        raise ConfigError(f"{path}:{line_of(doc, 'jobs')}: jobs: this is a batch file; run it with `fapplay batch {path}`")
    base = os.path.dirname(os.path.abspath(path))
    new, _ = apply_mapping(opts or PlayOptions(), doc, path, "", base)
    return new


@dataclass
class Job:
    """One batch job: its input, output, options and optional golden check."""

    index: int
    name: str
    input: str
    output: str | None
    options: PlayOptions
    golden: str | None = None
    golden_frames: list[int] | None = None
    tolerance: dict = field(default_factory=dict)
    line: int = 0


@dataclass
class Batch:
    """A parsed batch file."""

    path: str
    defaults: PlayOptions
    jobs: list[Job]


def load_batch(path: str, base_options: PlayOptions | None = None) -> Batch:
    """Parse and check a batch file completely (files exist, values valid) before anything runs."""
    doc = load_yaml(path)
    if not isinstance(doc, dict):
        raise ConfigError(f"{path}:1: expected a mapping with defaults: and jobs:")
    unknown = set(doc) - {"defaults", "jobs"}
    if unknown:
        k = sorted(unknown, key=str)[0]
        raise ConfigError(f"{path}:{line_of(doc, k)}: {k}: unknown key (expected defaults, jobs)")
    base = os.path.dirname(os.path.abspath(path))
    defaults = base_options or PlayOptions()
    if doc.get("defaults") is not None:
        if not isinstance(doc["defaults"], dict):
            raise ConfigError(f"{path}:{line_of(doc, 'defaults')}: defaults: expected a mapping of play options")
        defaults, _ = apply_mapping(defaults, doc["defaults"], path, "defaults.", base)
    jobs_doc = doc.get("jobs")
    if not isinstance(jobs_doc, list) or not jobs_doc:
        raise ConfigError(f"{path}:{line_of(doc, 'jobs') or 1}: jobs: expected a non-empty list of jobs")
    jobs = []
    names = set()
    for i, jd in enumerate(jobs_doc):
        prefix = f"jobs[{i}]"
        if not isinstance(jd, dict):
            raise ConfigError(f"{path}:{line_of(jobs_doc, i)}: {prefix}: expected a mapping with input and output")
        opts, extra = apply_mapping(defaults, jd, path, prefix + ".", base, allowed_extra=JOB_ONLY)
        if "input" not in extra:
            raise ConfigError(f"{path}:{jd.line}: {prefix}: missing input (a .fap file)")
        src = _resolve(_text(extra["input"], _Where(path, jd, "input", prefix + ".input")), base)
        if not os.path.isfile(src):
            raise _Where(path, jd, "input", prefix + ".input").error(f"no such file {src}")
        out = extra.get("output")
        if out is None and opts.video:
            raise ConfigError(f"{path}:{jd.line}: {prefix}: missing output (or set video: false with export_meshes)")
        out = None if out is None else _resolve(_text(out, _Where(path, jd, "output", prefix + ".output")), base)
        stem = os.path.splitext(os.path.basename(out or src))[0]
        name = str(extra.get("name") or re.sub(r"[_.-]?%0?\d*d", "", stem) or stem)
        if name in names:
            raise _Where(path, jd, "name", prefix + ".name").error(f"duplicate job name {name!r}")
        names.add(name)
        golden = extra.get("golden")
        if golden is not None:
            golden = _resolve(_text(golden, _Where(path, jd, "golden", prefix + ".golden")), base)
        gframes = extra.get("golden_frames")
        if gframes is not None:
            w = _Where(path, jd, "golden_frames", prefix + ".golden_frames")
            if not isinstance(gframes, list) or not all(isinstance(x, int) and x >= 0 for x in gframes):
                raise w.error(f"expected a list of frame numbers, got {gframes!r}")
        tol = extra.get("tolerance")
        tol = {} if tol is None else parse_tolerance(tol, _Where(path, jd, "tolerance", prefix + ".tolerance"))
        try:
            opts.check()
        except ConfigError as e:
            raise ConfigError(f"{path}:{jd.line}: {prefix}: {e}") from None
        jobs.append(Job(i, name, src, out, opts, golden, gframes, dict(tol), jd.line))
    outs = [j.output for j in jobs if j.output]
    dup = {o for o in outs if outs.count(o) > 1}
    if dup:
        raise ConfigError(f"{path}: jobs write the same output {sorted(dup)[0]}")
    return Batch(path, defaults, jobs)


def option_fields() -> list[str]:
    """Names of every play option (the YAML keys)."""
    return [f.name for f in fields(PlayOptions)]
