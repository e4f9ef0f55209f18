"""The YAML configuration schema, shared by ``fapplay --config`` and batch files.

A config file is a mapping of play options: the keys are the option names of
:mod:`fapstream.pipeline.options` (the command-line flags with ``_`` for ``-``; ``configs/default.yaml``
lists every key with its default, generated from the declarations). A batch file has ``defaults:``
(play options) and ``jobs:``, a list of mappings each naming its ``input`` (.fap) and ``output`` plus
any override, and optionally ``name`` and ``golden`` (a folder of reference frames to check). Relative
paths are relative to the YAML file's folder. Every problem (unknown key, wrong type, missing file)
is reported before anything is rendered, with the YAML path and line: ``jobs.yaml:12: jobs[3].size:
expected WxH with multiples of 16, got 641x480``.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass, field, replace

from ..bank.sources import BankSpec
from ..errors import ConfigError
from ..util.yamlio import line_of, load_yaml
from .options import OPTIONS, PlayOptions, parse_text

JOB_ONLY = ("input", "output", "name", "golden", "golden_frames", "tolerance")


class _Where:
    """Names a place in a YAML file for error messages: ``file:line: path``."""

    def __init__(self, path: str, container, key, prefix: str):
        self.path, self.container, self.key, self.prefix = path, container, key, prefix

    def error(self, message: str) -> ConfigError:
        """A ConfigError naming the file, line and YAML path."""
        line = line_of(self.container, self.key)
        loc = f"{self.path}:{line}" if line else self.path
        return ConfigError(f"{loc}: {self.prefix}: {message}")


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


def _resolve(path: str, base: str) -> str:
    path = os.path.expanduser(path)
    return path if os.path.isabs(path) else os.path.normpath(os.path.join(base, path))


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
        opt = OPTIONS.get(key)
        if opt is None:
            known = ", ".join(list(OPTIONS) + list(allowed_extra))
            raise where.error(f"unknown key (expected one of {known})")
        v = opt.parse(value, where)
        if opt.path == "input" and v is not None:
            v = _resolve(v, base)
            if not os.path.isfile(v):
                raise where.error(f"no such file {v}")
        elif opt.path == "output" and v is not None:
            v = _resolve(v, base)
        elif opt.path == "bank":
            spec = BankSpec.parse(v).resolved(base)
            if spec.kind == "file" and not os.path.isfile(spec.path):
                raise where.error(f"no such bank file {spec.path}")
            v = str(spec)
        fname = key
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
        src = _resolve(parse_text(extra["input"], _Where(path, jd, "input", prefix + ".input")), base)
        if not os.path.isfile(src):
            raise _Where(path, jd, "input", prefix + ".input").error(f"no such file {src}")
        out = extra.get("output")
        if out is None and opts.video:
            raise ConfigError(f"{path}:{jd.line}: {prefix}: missing output (or set video: false with export_meshes)")
        out = None if out is None else _resolve(parse_text(out, _Where(path, jd, "output", prefix + ".output")), base)
        stem = os.path.splitext(os.path.basename(out or src))[0]
        name = str(extra.get("name") or re.sub(r"[_.-]?%0?\d*d", "", stem) or stem)
        if name in names:
            raise _Where(path, jd, "name", prefix + ".name").error(f"duplicate job name {name!r}")
        names.add(name)
        golden = extra.get("golden")
        if golden is not None:
            golden = _resolve(parse_text(golden, _Where(path, jd, "golden", prefix + ".golden")), base)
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
    return list(OPTIONS)
