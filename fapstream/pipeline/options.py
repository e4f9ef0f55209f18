"""Play options, each declared once.

Every option of ``fapplay FILE -o OUT`` is one field of :class:`PlayOptions`, declared with
:func:`option`: its default, its parser (which turns a YAML value, a command-line text or a Python
value into the typed value, and names the option when it cannot), its help text, its place in the
key table, and what it affects (``pixels``: the rendered frames; ``output``: the output's bytes).
Everything else is derived from these declarations, never listed again:

- the flags of ``fapplay``, ``fapplay check`` and ``fapplay batch`` (:func:`add_flags`, :func:`from_flags`);
- the YAML schema of ``--config`` and batch files (:mod:`fapstream.pipeline.config` reads :data:`OPTIONS`);
- the key table of ``configs/default.yaml`` and the README (:func:`key_table`, :func:`default_yaml`);
- :data:`PIXEL_OPTIONS` (what ``golden.json`` records) and :data:`RESUME_IGNORES` (what ``--resume``
  ignores).

Adding an option is adding one field here; ``tests/test_options.py`` fails if a flag, a YAML key or a
documented key disagrees with the declarations.
"""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass, field, fields, replace
from typing import Any, Callable, Protocol

from ..errors import ConfigError
from ..gltf import ENCODINGS as GLTF_ENCODINGS
from ..mpeg4.fapfile import FPS_RANGE
from ..mpeg4.motion import DEFAULT_MASKED, MASKED_POLICIES
from ..render.ffmpeg import PRESETS as X264_PRESETS
from ..render.gl import CHOICES as GL_CHOICES
from ..render.settings import MSAA_CHOICES, SHADINGS, SIZE_MULTIPLE
from ..util.checks import number
from ..util.text import short_repr

__all__ = [
    "OPTIONS", "PIXEL_OPTIONS", "RESUME_IGNORES", "FlagWhere", "Option", "PlayOptions", "Where", "add_flags",
    "default_yaml", "from_flags", "key_table", "option", "parse_background", "parse_camera", "parse_frames",
    "parse_size",
]

DEFAULT_SOLVER = "ga"
CAMERA_KEYS = {"yaw": "yaw_deg", "pitch": "pitch_deg", "distance": "distance", "fov": "fov_deg"}
# documented limits (README, "Bad input"): what a render, a solve and an encoder can be asked to hold
MAX_SIDE = 8192  # pixels per side of a picture
MIN_FPS, MAX_FPS = FPS_RANGE  # output frames per second: what a .fap header may say too
MAX_WORKERS = 64  # render processes
CAMERA_RANGES = {"yaw_deg": (-360.0, 360.0), "pitch_deg": (-89.0, 89.0), "fov_deg": (1.0, 150.0),
                 "distance": (1e-6, 1e9)}


class Where(Protocol):
    """Where a value came from, for error messages: a YAML key and line, a flag, a field."""

    def error(self, message: str) -> ConfigError:
        """A ConfigError that names this place."""
        ...


class FlagWhere:
    """A command-line flag: ``--size: expected ...``."""

    def __init__(self, flag: str):
        self.flag = flag

    def error(self, message: str) -> ConfigError:
        """A ConfigError that starts with the flag."""
        return ConfigError(f"{self.flag}: {message}")


FieldWhere = FlagWhere  # an option given from Python is named by its field: ``size: expected ...``


# ------------------------------------------------------------------------------------------- parsers
# Each takes (value, where) and returns the typed value; each also accepts its own output, so
# PlayOptions.check() can run them over values set from Python.


def _number(kind, lo=None, hi=None):
    def parse(value, where):
        return number(value, kind, lo, hi, where)
    return parse


def _choice(options):
    def parse(value, where):
        if value not in options:
            raise where.error(f"expected one of {', '.join(map(str, options))}, got {short_repr(value)}")
        return value
    return parse


def _bool(value, where):
    if not isinstance(value, bool):
        raise where.error(f"expected true or false, got {short_repr(value)}")
    return value


def parse_text(value, where):
    """A non-empty text value."""
    if not isinstance(value, str) or not value:
        raise where.error(f"expected a text value, got {short_repr(value)}")
    return value


def _optional(parse):
    def parse_optional(value, where):
        return None if value is None else parse(value, where)
    return parse_optional


def _mapping(value, where):
    if not isinstance(value, dict):
        raise where.error(f"expected a mapping, got {short_repr(value)}")
    return dict(value)


def _workers(value, where):
    if value in ("auto", None, 0):
        return None
    return _number(int, 1, MAX_WORKERS)(value, where)


def _solver(value, where):
    from ..solvers.base import solver_names

    return _choice(solver_names())(value, where)


def _bank(value, where):
    import os

    from ..bank.sources import BankSpec

    if isinstance(value, os.PathLike):
        value = os.fspath(value)
    text = parse_text(value, where)
    try:
        BankSpec.parse(text)
    except ConfigError as e:
        raise where.error(str(e)) from None
    return text


def parse_size(value, where=None) -> tuple[int, int]:
    """``"640x480"`` or ``[640, 480]`` -> (640, 480), multiples of 16."""
    try:
        if isinstance(value, str):
            w, h = (int(x) for x in value.lower().split("x"))
        else:
            w, h = (int(x) for x in value)
    except (TypeError, ValueError, OverflowError):
        raise _err(where, f"expected WxH such as 640x480, got {short_repr(value)}") from None
    if w <= 0 or h <= 0 or w % SIZE_MULTIPLE or h % SIZE_MULTIPLE:
        raise _err(where, f"expected WxH with multiples of {SIZE_MULTIPLE}, got {w}x{h}")
    if w > MAX_SIDE or h > MAX_SIDE:
        raise _err(where, f"expected WxH of at most {MAX_SIDE}x{MAX_SIDE}, got {w}x{h}")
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
    except (TypeError, ValueError, OverflowError):
        raise _err(where, f"expected START:END frame numbers such as 0:100, got {short_repr(value)}") from None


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
        raise _err(where, f"expected \"#rrggbb\" or [r, g, b] in 0..1, got {short_repr(value)}") from None


def parse_camera(value, where=None) -> dict:
    """``{yaw: 30, pitch: 5, distance: 60, fov: 25}`` -> renderer camera settings (``yaw_deg``, ...)."""
    if not isinstance(value, dict):
        raise _err(where, f"expected a mapping with yaw, pitch, distance, fov, got {short_repr(value)}")
    known = {**CAMERA_KEYS, **{v: v for v in CAMERA_KEYS.values()}}  # the settings' own names pass through
    out = {}
    for k, v in value.items():
        if k not in known:
            raise _err(where, f"unknown camera key {short_repr(k)} (expected yaw, pitch, distance, fov)")
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise _err(where, f"camera.{k}: expected a number, got {short_repr(v)}")
        lo, hi = CAMERA_RANGES[known[k]]
        if not lo <= v <= hi:
            raise _err(where, f"camera.{k}: expected {lo:g}..{hi:g}, got {short_repr(v)}")
        out[known[k]] = float(v)
    return out


def _err(where, message):
    return where.error(message) if where is not None else ConfigError(message)


# ---------------------------------------------------------------------------- command-line text forms


def yaml_scalar(text: str):
    """A flag's text read as a YAML scalar (``3`` -> 3, ``on`` stays text, ``0:4`` stays text)."""
    from ..util.yamlio import load_yaml_text

    try:
        value = load_yaml_text(text)
    except ConfigError:
        return text
    return value if isinstance(value, (int, float, bool, str)) else text


def key_values(text: str | list[str], flag: str = "") -> dict:
    """``"yaw=30,pitch=5"`` (or a list of such) -> {"yaw": 30, "pitch": 5}."""
    out = {}
    for item in [text] if isinstance(text, str) else text:
        for part in item.split(","):
            k, sep, v = part.partition("=")
            if not sep or not k.strip():
                raise ConfigError(f"{flag}: expected KEY=VALUE, got {short_repr(part)}")
            out[k.strip()] = yaml_scalar(v.strip())
    return out


# ------------------------------------------------------------------------------------ the declarations


@dataclass(frozen=True)
class Option:
    """One play option: how it is parsed, shown, documented, and what it affects."""

    name: str
    default: Any
    parse: Callable[[Any, Where], Any]
    help: str  # the flag's help text
    doc: str  # the key table's text (what values look like)
    group: str  # the help section of its flag
    pixels: bool  # changes the rendered frames (golden.json records it; fapplay check offers it)
    output: bool = True  # can change the output's bytes (False: --resume ignores it)
    flag: str | None = None  # None: --name with - for _
    metavar: str | None = None
    text: Callable[[str], Any] = yaml_scalar  # how a flag's text becomes a value for ``parse``
    action: str = "value"  # value | true (a switch that sets True) | false (a switch that sets False) | merge
    path: str | None = None  # input | output | bank: resolved relative to a YAML file
    check_flag: str | None = ""  # its flag in fapplay check: "" = the same if pixels, None = none
    batch_flag: bool = False  # fapplay batch offers it for every job (machine settings)
    yaml_default: Any = None  # how the default is written in the key table, if not the default itself

    @property
    def cli(self) -> str:
        """The flag of ``fapplay``."""
        return self.flag or "--" + self.name.replace("_", "-")

    @property
    def check_cli(self) -> str | None:
        """The flag of ``fapplay check`` (None: check does not offer it)."""
        if self.check_flag == "":
            return self.cli if self.pixels else None
        return self.check_flag


def option(default, parse, help: str, doc: str, group: str, pixels: bool, **kw):
    """A :class:`PlayOptions` field declared with everything the front ends need to know about it."""
    mutable = isinstance(default, (dict, list))
    opt = Option("", default, parse, help, doc, group, pixels, **kw)
    if mutable:
        return field(default_factory=lambda: type(default)(default), metadata={"option": opt})
    return field(default=default, metadata={"option": opt})


FACE, TIMING, PICTURE, OUTPUT = "face and solver", "timing", "picture", "output"
KEYFRAME_CHOICES = ("linear", "step")  # glTF animation sampler interpolation, lower case


@dataclass
class PlayOptions:
    """Everything ``fapplay FILE -o OUT`` can be told; the YAML keys have the same names."""

    bank: str = option("default", _bank, group=FACE, pixels=True, path="bank", metavar="BANK", text=str,
                       help="a bank file (.npz) or a rig word: default (built-in head, default recipes), default@rig "
                            "(one entry per action unit), ict[@rig] (ICT-FaceKit, shipped), ict:PATH[@rig], "
                            "dir:PATH[@RECIPES.yaml] [default]",
                       doc="bank file or rig word")
    solver: str = option(DEFAULT_SOLVER, _solver, group=FACE, pixels=True, text=str,
                         help="ga (recommended GA), ga-paper (the paper's GA exactly), nnls (bounded least squares), "
                              "rbf (bank-free baseline) [ga]",
                         doc="ga | ga-paper | nnls | rbf")
    solver_options: dict = option({}, _mapping, group=FACE, pixels=True, flag="--solver-option", metavar="KEY=VALUE",
                                  action="merge", text=key_values,
                                  help="a solver option, e.g. generations=150 or regions=on (repeatable)",
                                  doc="mapping passed to the solver")
    seed: int = option(0, _number(int, 0), group=FACE, pixels=True, metavar="N",
                       help="random seed; fixes every random choice [0]", doc="integer")
    masked: str = option(DEFAULT_MASKED, _choice(MASKED_POLICIES), group=FACE, pixels=True, text=str,
                         help=f"what a FAP masked off in a frame means: {', '.join(MASKED_POLICIES)} [zero]",
                         doc=" | ".join(MASKED_POLICIES))
    fps: float | None = option(None, _optional(_number(float, MIN_FPS, MAX_FPS)), group=TIMING, pixels=True,
                               metavar="FPS",
                               help="output frame rate; the stream is resampled by interpolating FAP values "
                                    "[the stream's]",
                               doc="output frame rate", yaml_default="the stream's")
    frames: tuple | None = option(None, _optional(parse_frames), group=TIMING, pixels=True, metavar="START:END",
                                  text=str, check_flag="--range",
                                  help="render only these output frames (END exclusive)", doc="START:END output frames",
                                  yaml_default="all")
    audio: str | None = option(None, _optional(parse_text), group=TIMING, pixels=False, metavar="FILE", text=str,
                               path="input", help="audio to mux into the video (padded or trimmed to its length)",
                               doc="audio file muxed into the video", yaml_default="none")
    size: tuple = option((640, 480), parse_size, group=PICTURE, pixels=True, metavar="WxH", text=str,
                         help=f"picture size, multiples of {SIZE_MULTIPLE} [640x480]",
                         doc=f"WxH, multiples of {SIZE_MULTIPLE}", yaml_default="640x480")
    camera: dict = option({}, parse_camera, group=PICTURE, pixels=True, metavar="yaw=D,pitch=D,distance=X,fov=D",
                          action="merge", text=key_values,
                          help="camera angles in degrees (yaw>0 shows the face's left), distance in model units, "
                               "field of view",
                          doc="{yaw, pitch, fov} degrees, distance in model units", yaml_default="framed")
    background: tuple | None = option(None, _optional(parse_background), group=PICTURE, pixels=True,
                                      metavar="#RRGGBB", text=str, help="background colour",
                                      doc='"#rrggbb" or [r, g, b] in 0..1', yaml_default="dark grey")
    msaa: int = option(0, _choice(MSAA_CHOICES), group=PICTURE, pixels=True, metavar="N",
                       help=f"antialiasing samples, {' | '.join(map(str, MSAA_CHOICES))} (quality vs speed; keep 0 "
                            "for goldens) [0]",
                       doc=" | ".join(map(str, MSAA_CHOICES)))
    shading: str = option("skin", _choice(SHADINGS), group=PICTURE, pixels=True, text=str,
                          help="the look: skin (wrapped diffuse, soft specular, baked occlusion), fast (the plain "
                               "look of before), pbr (pyrender's own, slower) [skin]",
                          doc=" | ".join(SHADINGS))
    gl: str = option("auto", _choice(GL_CHOICES), group=PICTURE, pixels=True, text=str, batch_flag=True,
                     help=f"OpenGL platform: {', '.join(GL_CHOICES)} [auto]", doc=" | ".join(GL_CHOICES))
    crf: int = option(18, _number(int, 0, 51), group=PICTURE, pixels=False, metavar="N",
                      help="x264 quality, 0 (lossless) .. 51 [18]", doc="0..51")
    preset: str = option("veryfast", _choice(X264_PRESETS), group=PICTURE, pixels=False, text=str,
                         help="x264 preset, ultrafast .. veryslow [veryfast]", doc="x264 preset")
    workers: int | None = option(None, _workers, group=OUTPUT, pixels=False, output=False, metavar="N",
                                 batch_flag=True, help="render processes (0 = auto: what is fastest here)",
                                 doc="render processes, 0 = auto", yaml_default="auto")
    export_meshes: str | None = option(None, _optional(parse_text), group=OUTPUT, pixels=False, text=str, path="output",
                                       metavar="OUT.npz|OUT_%04d.obj", help="also write every frame's mesh",
                                       doc=".npz or out_%04d.obj", yaml_default="none")
    weights_only: bool = option(False, _bool, group=OUTPUT, pixels=False, action="true",
                                help="a .glb/.gltf output holds the animation only (target names, joints, keyframes; "
                                     "no mesh): it plays on the asset of `fapplay bank export` of the same bank",
                                doc="true | false")
    keyframes: str = option("linear", _choice(KEYFRAME_CHOICES), group=OUTPUT, pixels=False, text=str,
                            help="how a .glb/.gltf animation moves between frames: linear (smooth at any display "
                                 "rate) or step (each frame held, as the video shows it) [linear]",
                            doc=" | ".join(KEYFRAME_CHOICES))
    gltf_encoding: str = option(GLTF_ENCODINGS[0], _choice(GLTF_ENCODINGS), group=OUTPUT, pixels=False, text=str,
                                help="how a .glb/.gltf clip stores its mesh: quantized (KHR_mesh_quantization: "
                                     "three.js, Blender, Babylon.js, glTFast; not Godot 4), float (plain glTF "
                                     "2.0, no extension, about 3x larger), meshopt (quantized and compressed by "
                                     "gltfpack, a .glb for three.js with MeshoptDecoder, Babylon.js, glTFast; "
                                     "not Blender 3.4) [quantized]",
                                doc=" | ".join(GLTF_ENCODINGS))
    video: bool = option(True, _bool, group=OUTPUT, pixels=False, flag="--no-video", action="false",
                         help="write no video (with --export-meshes)", doc="true | false")
    strict: bool = option(False, _bool, group=OUTPUT, pixels=False, action="true", check_flag="--strict",
                          help="reject non-standard .fap syntax instead of warning", doc="true | false")

    def check(self) -> "PlayOptions":
        """Validate every option with its own parser, then the rules between options; ConfigError names the option."""
        values = {}
        for name, opt in OPTIONS.items():
            values[name] = opt.parse(getattr(self, name), FieldWhere(name))
        if not values["video"] and not values["export_meshes"]:
            raise ConfigError("nothing to write: the video option is off and no export_meshes target is given")
        from ..solvers.base import check_solver_options

        try:  # each solver declares its own options (Solver.params): checked here, whatever front end set them
            values["solver_options"] = check_solver_options(values["solver"], values["solver_options"])
        except ConfigError as e:
            raise ConfigError(f"solver_options: {e}") from None
        return replace(self, **values)

    def record(self, keep: Callable[[Option], bool] = lambda o: True) -> dict:
        """The options as JSON values (what manifests and golden.json record), those ``keep`` selects."""
        from ..util.jsonio import jsonable

        return {name: jsonable(getattr(self, name)) for name, opt in OPTIONS.items() if keep(opt)}


OPTIONS: dict[str, Option] = {f.name: replace(f.metadata["option"], name=f.name) for f in fields(PlayOptions)}
PIXEL_OPTIONS = tuple(n for n, o in OPTIONS.items() if o.pixels)
RESUME_IGNORES = tuple(n for n, o in OPTIONS.items() if not o.output)


# ---------------------------------------------------------------------------------------- flags


def add_flags(parser: argparse.ArgumentParser, command: str = "play") -> None:
    """Add the play options' flags to ``parser``: every option (``play``), the pixel options (``check``), the
    machine settings (``batch``) or the face, solver and picture options (``serve``, ``say``, ``lipsync``).
    Defaults are None so that a flag not given leaves a config file's value."""
    groups: dict[str, argparse._ArgumentGroup] = {}
    for name, opt in OPTIONS.items():
        flag = _flag_for(opt, command)
        if flag is None:
            continue
        title = opt.group if command == "play" else "play options (as for fapplay FILE -o OUT)"
        g = groups.get(title) or groups.setdefault(title, parser.add_argument_group(title))
        if opt.action in ("true", "false"):
            g.add_argument(flag, dest=f"opt_{name}", action="store_const", const=opt.action == "true", default=None,
                           help=opt.help)
        else:
            g.add_argument(flag, dest=f"opt_{name}", metavar=opt.metavar or name.upper(), default=None, help=opt.help,
                           action="append" if opt.action == "merge" else "store")


def _flag_for(opt: Option, command: str) -> str | None:
    if command == "play":
        return opt.cli
    if command == "check":
        return opt.check_cli
    if command == "batch":
        return opt.cli if opt.batch_flag else None
    if command in ("serve", "say", "lipsync", "track"):  # the face and solver, and the picture of a video they render
        return opt.cli if opt.group in (FACE, PICTURE) or opt.name in ("strict", "workers") else None
    raise ValueError(f"unknown command {command!r}")


def flag_names(command: str = "play") -> dict[str, str]:
    """Option name -> its flag in ``command`` (the options that command offers)."""
    return {n: f for n, o in OPTIONS.items() if (f := _flag_for(o, command)) is not None}


def from_flags(args: argparse.Namespace, base: PlayOptions | None = None, command: str = "play") -> dict:
    """The options the flags of ``args`` set (parsed and checked, named by flag on error), as field changes
    over ``base`` (merge options such as --camera are merged into base's value)."""
    base = base or PlayOptions()
    changes = {}
    for name, flag in flag_names(command).items():
        raw = getattr(args, f"opt_{name}", None)
        if raw is None:
            continue
        opt = OPTIONS[name]
        where = FlagWhere(flag)
        if opt.action == "merge":
            value = opt.parse(opt.text(raw, flag), where)
            value = {**getattr(base, name), **value}
        elif opt.action in ("true", "false"):
            value = raw
        else:
            value = opt.parse(opt.text(raw), where)
        changes[name] = value
    return changes


# ------------------------------------------------------------------------------------------ docs


def _shown(opt: Option) -> str:
    if opt.yaml_default is not None:
        return str(opt.yaml_default)
    if isinstance(opt.default, bool):
        return "true" if opt.default else "false"
    if opt.default == {}:
        return "{}"
    return str(opt.default)


def key_table() -> list[tuple[str, str, str, str]]:
    """(YAML key, flag, what values look like, default) for every option: the documented key table."""
    return [(n, o.cli, o.doc, _shown(o)) for n, o in OPTIONS.items()]


def key_table_markdown() -> str:
    """The key table as Markdown (the README's copy)."""
    rows = ["| key | flag | values | default |", "|---|---|---|---|"]
    rows += [f"| `{k}` | `{f}` | {d.replace('|', '&#124;')} | {v} |" for k, f, d, v in key_table()]
    return "\n".join(rows)


def default_yaml() -> str:
    """``configs/default.yaml``: every key with its default, grouped as the flags are (scripts/make_option_docs.py
    writes it; a test checks the committed file is current)."""
    lines = ["# fapstream play options: every key with its default. Use it, or a copy of it, with",
             "#   fapplay samples/smile.fap -o out/smile.mp4 --config configs/default.yaml",
             "# Flags given on the command line override the file. The same keys go under `defaults:` and into each",
             "# job of a batch file (see configs/batch_samples.yaml and docs/batch.md). Relative paths are relative",
             "# to this file's folder. Keys without a fixed default are shown commented out.",
             "# Generated from fapstream/pipeline/options.py by scripts/make_option_docs.py: edit the declarations."]
    group = None
    for name, opt in OPTIONS.items():
        if opt.group != group:
            group = opt.group
            lines += ["", f"# -- {group} " + "-" * (96 - len(group))]
        value = _yaml_value(opt.default)
        entry = f"{name}: {value}" if value is not None else f"# {name}: ({_shown(opt)})"
        lines.append(f"{entry:<28} # {opt.doc}")
    return "\n".join(lines) + "\n"


def _yaml_value(value):
    if value is None:
        return None
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, tuple) and len(value) == 2 and all(isinstance(x, int) for x in value):
        return f"{value[0]}x{value[1]}"
    if isinstance(value, dict):
        return "{}" if not value else None
    return str(value)
