"""The YAML configuration schema, shared by ``fapplay --config`` and batch files.

A config file is a mapping of play options: the keys are the option names of
:mod:`fapstream.pipeline.options` (the command-line flags with ``_`` for ``-``; ``configs/default.yaml``
lists every key with its default, generated from the declarations). A batch file has ``defaults:``
(play options) and ``jobs:``, a list of mappings each naming its ``input`` (.fap) and ``output`` plus
any override, and optionally ``name`` and ``golden`` (a folder of reference frames to check). Relative
paths are relative to the YAML file's folder. Every problem (unknown key, wrong type, missing file)
is reported before anything is rendered, with the YAML path and line: ``jobs.yaml:12: jobs[3].size:
expected WxH with multiples of 16, got 641x480``.

Limits (besides the YAML reader's own, :mod:`fapstream.util.yamlio`): at most :data:`MAX_JOBS` jobs in
a batch file, and values in messages are cut to about 80 characters (:mod:`fapstream.util.text`).
Before anything runs, :func:`check_paths` refuses a batch in which a job would write over a file that
a job reads (its input, audio, bank or recipes file, or a file inside its rig folder) or that another
job writes, comparing real paths (symlinks resolved); an output's side files (a ``.gltf``'s ``.bin``) count.
A job's output is any kind ``fapplay -o`` writes (the output table, :data:`fapstream.pipeline.outputs.OUTPUTS`:
videos, GIF, PNG, PNG sequences, ``.glb``/``.gltf``), and the options that contradict it (``weights_only``
with a rendered output) are found at load time, with the line.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass, field, replace

from ..bank.sources import BankSpec
from ..errors import ConfigError
from ..render.writers import output_kind
from ..util.checks import failure, number
from ..util.text import short_repr, shorten
from ..util.yamlio import line_of, load_yaml
from .options import OPTIONS, PlayOptions, parse_text
from .provenance import manifest_path_for

JOB_ONLY = ("input", "output", "name", "golden", "golden_frames", "tolerance")
MAX_JOBS = 10_000  # per batch file: the checks are linear, but a batch this long is better split
PATH_CHARS = 240  # how much of a path a message shows
MESSAGE_CHARS = 400  # a message from a parser is cut there: it must stay one readable line


class _Where:
    """Names a place in a YAML file for error messages: ``file:line: path``."""

    def __init__(self, path: str, container, key, prefix: str):
        self.path, self.container, self.key, self.prefix = path, container, key, prefix

    def error(self, message: str) -> ConfigError:
        """A ConfigError naming the file, line and YAML path."""
        line = line_of(self.container, self.key)
        loc = f"{self.path}:{line}" if line else self.path
        # parsers put the value they got in the message: a huge one must not make a huge line
        return ConfigError(f"{loc}: {self.prefix}: {shorten(message, MESSAGE_CHARS)}")


TOLERANCE_KEYS = {"pixel": (int, 0, 255), "fraction": (float, 0.0, 1.0), "mean": (float, 0.0, 255.0)}


def parse_tolerance(value, where=None) -> dict:
    """``{pixel: 8, fraction: 0.002, mean: 1.0}`` or ``"pixel=8,fraction=0.002,mean=1"`` -> golden tolerance keys."""
    if isinstance(value, str):
        items = {}
        for part in value.split(","):
            k, sep, v = part.partition("=")
            if not sep:
                raise failure(where, "expected KEY=VALUE pairs such as pixel=8,fraction=0.002,mean=1, "
                                  f"got {short_repr(value)}")
            items[k.strip()] = v.strip()
    elif isinstance(value, dict):
        items = dict(value)
    else:
        raise failure(where, f"expected a mapping with pixel, fraction, mean, got {short_repr(value)}")
    out = {}
    for k, v in items.items():
        if k not in TOLERANCE_KEYS:
            raise failure(where, f"unknown tolerance key {short_repr(k)} (expected pixel, fraction, mean)")
        kind, lo, hi = TOLERANCE_KEYS[k]
        out[k] = number(v, kind, lo, hi, _Prefixed(where, f"tolerance {k}"), text=True)
    return out


class _Prefixed:
    """A place in a message under a further name (``tolerance pixel``), for :func:`~fapstream.util.checks.number`."""

    def __init__(self, where, name: str):
        self.where, self.name = where, name

    def error(self, message: str) -> ConfigError:
        """The error of ``where`` (a YAML place, a prefix or None) for ``name: message``."""
        return failure(self.where, f"{self.name}: {message}")


def _resolve(path: str, base: str) -> str:
    path = os.path.expanduser(path)
    return path if os.path.isabs(path) else os.path.normpath(os.path.join(base, path))


def apply_mapping(opts: PlayOptions, doc: dict, path: str, prefix: str, base: str,
                  allowed_extra: tuple = ()) -> tuple[PlayOptions, dict]:
    """Apply YAML play options onto ``opts``; returns (new options, the extra keys' raw values)."""
    changes = {}
    extra = {}
    for key, value in doc.items():
        where = _Where(path, doc, key, f"{prefix}{shorten(key)}")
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
                raise where.error(f"no such file {shorten(v, PATH_CHARS)}")
        elif opt.path == "output" and v is not None:
            v = _resolve(v, base)
        elif opt.path == "bank":
            spec = BankSpec.parse(v).resolved(base)
            if spec.kind == "file" and not os.path.isfile(spec.path):
                raise where.error(f"no such bank file {shorten(spec.path, PATH_CHARS)}")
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
        raise ConfigError(f"{path}:{line_of(doc, 'jobs')}: jobs: this is a batch file; "
                          f"run it with `fapplay batch {path}`")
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
    key_lines: dict = field(default_factory=dict)  # key -> line where the job's value was written (or its default)

    def line_of(self, key: str) -> int:
        """The line of the job's ``key`` (in the job, else in ``defaults:``), or the job's own line."""
        return self.key_lines.get(key) or self.line


@dataclass
class Batch:
    """A parsed batch file."""

    path: str
    defaults: PlayOptions
    jobs: list[Job]


def load_batch(path: str, base_options: PlayOptions | None = None) -> Batch:
    """Parse and check a whole batch file (files exist, values valid, no job overwriting files) before anything runs."""
    doc = load_yaml(path)
    if not isinstance(doc, dict):
        raise ConfigError(f"{path}:1: expected a mapping with defaults: and jobs:")
    unknown = set(doc) - {"defaults", "jobs"}
    if unknown:
        k = sorted(unknown, key=str)[0]
        raise ConfigError(f"{path}:{line_of(doc, k)}: {shorten(k)}: unknown key (expected defaults, jobs)")
    base = os.path.dirname(os.path.abspath(path))
    defaults = base_options or PlayOptions()
    defaults_doc = doc.get("defaults")
    if defaults_doc is not None:
        if not isinstance(defaults_doc, dict):
            raise ConfigError(f"{path}:{line_of(doc, 'defaults')}: defaults: expected a mapping of play options")
        defaults, _ = apply_mapping(defaults, defaults_doc, path, "defaults.", base)
    else:
        defaults_doc = {}
    jobs_doc = doc.get("jobs")
    if not isinstance(jobs_doc, list) or not jobs_doc:
        raise ConfigError(f"{path}:{line_of(doc, 'jobs') or 1}: jobs: expected a non-empty list of jobs")
    if len(jobs_doc) > MAX_JOBS:
        raise ConfigError(f"{path}:{line_of(jobs_doc, MAX_JOBS)}: jobs[{MAX_JOBS}]: expected at most {MAX_JOBS:,} "
                          f"jobs in one batch file, got {len(jobs_doc):,} (split it into several files)")
    jobs = []
    names: dict[str, int] = {}
    for i, jd in enumerate(jobs_doc):
        prefix = f"jobs[{i}]"
        if not isinstance(jd, dict):
            raise ConfigError(f"{path}:{line_of(jobs_doc, i)}: {prefix}: expected a mapping with input and output")
        opts, extra = apply_mapping(defaults, jd, path, prefix + ".", base, allowed_extra=JOB_ONLY)
        if "input" not in extra:
            raise ConfigError(f"{path}:{jd.line}: {prefix}: missing input (a .fap file)")
        src = _resolve(parse_text(extra["input"], _Where(path, jd, "input", prefix + ".input")), base)
        if not os.path.isfile(src):
            raise _Where(path, jd, "input", prefix + ".input").error(f"no such file {shorten(src, PATH_CHARS)}")
        out = extra.get("output")
        if out is None and opts.video:
            raise ConfigError(f"{path}:{jd.line}: {prefix}: missing output (or set video: false with export_meshes)")
        out = None if out is None else _resolve(parse_text(out, _Where(path, jd, "output", prefix + ".output")), base)
        _check_kinds(out, opts, path, jd, defaults_doc, prefix)
        name = _job_name(extra.get("name"), out or src, _Where(path, jd, "name", prefix + ".name"))
        if name in names:
            raise _Where(path, jd, "name", prefix + ".name").error(
                f"duplicate job name {short_repr(name)} (jobs[{names[name]}] has it)")
        names[name] = i
        golden = extra.get("golden")
        if golden is not None:
            golden = _resolve(parse_text(golden, _Where(path, jd, "golden", prefix + ".golden")), base)
        gframes = extra.get("golden_frames")
        if gframes is not None:
            w = _Where(path, jd, "golden_frames", prefix + ".golden_frames")
            if not isinstance(gframes, list) or not all(isinstance(x, int) and not isinstance(x, bool) and x >= 0
                                                        for x in gframes):
                raise w.error(f"expected a list of frame numbers, got {short_repr(gframes)}")
        tol = extra.get("tolerance")
        tol = {} if tol is None else parse_tolerance(tol, _Where(path, jd, "tolerance", prefix + ".tolerance"))
        try:
            opts.check()
        except ConfigError as e:
            raise ConfigError(f"{path}:{jd.line}: {prefix}: {shorten(str(e), MESSAGE_CHARS)}") from None
        lines = {k: jd.line_of(k) if k in jd else line_of(defaults_doc, k) if k in defaults_doc else None
                 for k in _PATH_KEYS}
        jobs.append(Job(i, name, src, out, opts, golden, gframes, dict(tol), jd.line,
                        {k: v for k, v in lines.items() if v}))
    batch = Batch(path, defaults, jobs)
    check_paths(batch)
    return batch


def job_output_kind(path: str) -> str:
    """What a job's output is, by the output table play uses (:func:`fapstream.pipeline.outputs.output_for`): a
    rendered kind (``video``, ``gif``, ``png``, ``png-sequence``) or an exporter's name (``gltf``); ConfigError
    listing the kinds for any other name."""
    from .outputs import RenderedOutput, output_for

    handler = output_for(path)
    return output_kind(path) if isinstance(handler, RenderedOutput) else handler.name


def _check_kinds(output: str | None, opts: PlayOptions, path: str, jd, defaults_doc, prefix: str) -> None:
    """The output's and the mesh export's kinds (from their names) and the options that contradict the output's
    kind, checked now rather than when the job runs."""
    from .export import check_mesh_target

    def where(key: str) -> _Where:
        doc = jd if key in jd or key not in defaults_doc else defaults_doc
        return _Where(path, doc, key, (prefix if doc is jd else "defaults") + "." + key)

    for key, value, check in (("output", output, job_output_kind), ("export_meshes", opts.export_meshes,
                                                                    check_mesh_target)):
        if value is None:
            continue
        try:
            check(value)
        except ConfigError as e:
            raise where(key).error(str(e)) from None
    if output is not None and opts.weights_only and job_output_kind(output) != "gltf":
        raise where("weights_only").error(f"output {shorten(output, PATH_CHARS)}: the weights_only option makes a "
                                          ".glb or .gltf animation; a rendered output needs the mesh")


def _job_name(value, target: str, where: _Where) -> str:
    if value is None or value == "":
        stem = os.path.splitext(os.path.basename(target))[0]
        return re.sub(r"[_.-]?%0?\d*d", "", stem) or stem
    if isinstance(value, bool) or not isinstance(value, (str, int, float)):
        raise where.error(f"expected a text name, got {short_repr(value)}")
    return str(value)


# ------------------------------------------------------------------------------------- path safety

_PATH_KEYS = ("input", "output", "audio", "bank", "export_meshes")
_FIELD = re.compile(r"%0?\d*d")  # a frame-number field, as the PNG and OBJ writers take it
_DIGITS = re.compile(r"\d+")
_MAX_FIELD_DIGITS = 19  # a frame number has no more digits than an int64


@dataclass(frozen=True)
class _Use:
    """One file a job reads or writes: which job, through which key, in which role, and its real path."""

    job: Job
    key: str  # the job's YAML key (input, audio, bank, output, export_meshes)
    role: str  # what the file is to that job: "input", "bank file", "output", "manifest", ...
    path: str  # as the job names it
    real: str = ""
    pattern: bool = False  # a frame pattern (f_%04d.png, m_%04d.obj): the files it names are written, not it

    def name(self) -> str:
        """``jobs[3] (name)``."""
        return f"jobs[{self.job.index}] ({shorten(self.job.name)})"


class _RealPaths:
    """os.path.realpath with the folders cached (jobs share folders; a realpath costs a system call per component)."""

    def __init__(self):
        self.folders: dict[str, str] = {}

    def __call__(self, path: str) -> str:
        """The real path of ``path`` (symlinks resolved, made absolute, case-folded where the system folds case)."""
        folder, name = os.path.split(os.path.abspath(path))
        real = self.folders.get(folder)
        if real is None:
            real = self.folders[folder] = os.path.normcase(os.path.realpath(folder))
        full = os.path.join(real, name)
        return os.path.normcase(os.path.realpath(full)) if os.path.islink(full) else full


def _split_field(real: str) -> tuple[tuple[str, str, str], str] | None:
    """((folder, prefix, suffix), field) of a frame pattern such as ``/out/f_%04d.png``; None for a plain path."""
    folder, name = os.path.split(real)
    if name.count("%") != 1:
        return None
    m = _FIELD.search(name)
    if m is None:
        return None
    return (folder, name[:m.start()], name[m.end():]), m.group(0)


def _field_splits(real: str):
    """Every ((folder, prefix, suffix), number) under which a plain path could be a frame of some pattern."""
    folder, name = os.path.split(real)
    for run in _DIGITS.finditer(name):
        a, b = run.span()
        for s in range(a, b):
            for e in range(s + 1, min(b, s + _MAX_FIELD_DIGITS) + 1):
                yield (folder, name[:s], name[e:]), name[s:e]


def _job_files(job: Job, real: _RealPaths) -> tuple[list[_Use], list[_Use], list[_Use]]:
    """What a job reads (files), reads as whole trees (rig folders) and writes (outputs and the manifest)."""
    opts = job.options
    reads = [_Use(job, "input", "input", job.input)]
    trees = []
    if opts.audio:
        reads.append(_Use(job, "audio", "audio file", opts.audio))
    spec = BankSpec.parse(opts.bank)
    if spec.kind == "file":
        reads.append(_Use(job, "bank", "bank file", spec.path))
    else:
        reads += [_Use(job, "bank", "recipes file", f) for f in spec.files()]
        kind, _, rig_path = spec.rig.partition(":")
        if rig_path:
            trees.append(_Use(job, "bank", f"{kind}: rig", rig_path))
    writes = []
    if job.output:
        writes.append(_Use(job, "output", "output", job.output, pattern=job_output_kind(job.output) == "png-sequence"))
        writes += [_Use(job, "output", role, side) for role, side in output_side_files(job.output).items()]
    if opts.export_meshes:
        target = opts.export_meshes
        writes.append(_Use(job, "export_meshes", "exported meshes", target,
                           pattern=target.endswith(".obj") and "%" in target))
    target = job.output or opts.export_meshes
    if target:
        writes.append(_Use(job, "output" if job.output else "export_meshes", "manifest", manifest_path_for(target)))
    return tuple([replace(u, real=real(u.path)) for u in uses] for uses in (reads, trees, writes))


def output_side_files(output: str) -> dict[str, str]:
    """The plain files writing ``output`` makes besides it, by role (a ``.gltf``'s ``output buffer``), as the output
    table names them."""
    from .outputs import output_for

    files = output_for(output).files(output, 0)
    return {role: p for role, p in files.items() if role != "output" and isinstance(p, str)}


def check_paths(batch: Batch) -> None:
    """Refuse a job writing what any job reads or another job writes (real paths compared); linear in the jobs."""
    real = _RealPaths()
    files = [_job_files(job, real) for job in batch.jobs]
    reads: dict[str, _Use] = {}  # real path -> the first job reading it
    trees: dict[str, _Use] = {}  # real rig folder (or file) -> the first job reading it
    patterns: dict[tuple, tuple[str, _Use]] = {}  # (folder, prefix, suffix) -> (field, the job writing the frames)
    for job_reads, job_trees, job_writes in files:
        for use in job_reads:
            reads.setdefault(use.real, use)
        for use in job_trees:
            trees.setdefault(use.real, use)
        for use in job_writes:
            split = _split_field(use.real) if use.pattern else None
            if split is None:
                continue
            found = patterns.get(split[0])
            if found is not None:  # the same name around the frame number: frames would coincide
                raise _clash(batch, use, found[1], use.real, reading=False)
            patterns[split[0]] = (split[1], use)
    folders = {key[0] for key in patterns}  # only paths in these folders can be frames of a pattern
    for use in reads.values():
        frame_of = _pattern_of(use.real, patterns, folders)
        if frame_of is not None:
            raise _clash(batch, frame_of, use, use.real, reading=True)
    writes: dict[str, _Use] = {}
    for _, _, job_writes in files:
        for use in job_writes:
            _inside_tree(batch, use, trees)
            if use.pattern and _split_field(use.real) is not None:
                continue  # a pattern: checked against the other patterns and the reads above, the writes below
            other = reads.get(use.real)
            if other is not None:
                raise _clash(batch, use, other, use.real, reading=True)
            other = writes.get(use.real) or _pattern_of(use.real, patterns, folders)
            if other is not None:
                raise _clash(batch, use, other, use.real, reading=False)
            writes[use.real] = use


def _pattern_of(real: str, patterns: dict, folders: set) -> _Use | None:
    """The job whose frame pattern writes the plain path ``real``, if any."""
    if os.path.dirname(real) not in folders:
        return None
    name = os.path.basename(real)
    for key, digits in _field_splits(real):
        found = patterns.get(key)
        if found is not None and key[1] + found[0] % int(digits) + key[2] == name:
            return found[1]
    return None


def _inside_tree(batch: Batch, use: _Use, trees: dict) -> None:
    if not trees:
        return
    at = use.real
    while True:
        other = trees.get(at)
        if other is not None:
            raise _clash(batch, use, other, use.real, reading=True)
        up = os.path.dirname(at)
        if up == at:
            return
        at = up


def _clash(batch: Batch, use: _Use, other: _Use, real: str, reading: bool) -> ConfigError:
    """The error for ``use`` writing ``real``, which ``other`` reads (``reading``) or writes too."""
    tree = other.role.endswith(" rig") and other.real != real
    shown = shorten(use.path if tree else real, PATH_CHARS)
    if not tree and os.path.normcase(os.path.abspath(use.path)) != real:  # a symlink, or a frame of a pattern
        shown += f" (written as {shorten(use.path, PATH_CHARS)})"
    owner = "its own" if other.job is use.job else "the"
    whose = "" if other.job is use.job else f" of {other.name()}"
    there = "" if other.path == use.path else f", named {shorten(other.path, PATH_CHARS)}"
    if tree:
        what = f"writes {shown} inside {owner} {other.role} folder{whose}"
    elif use.role in ("manifest", "output buffer"):  # a side file of the output
        what = f"its {use.role} {shown} would overwrite {owner} {other.role}{whose}"
    else:
        what = f"would overwrite {shown}, {owner} {other.role}{whose}"
    expected = ("expected outputs apart from every file a job reads" if reading
                else "expected every output to be written by one job")
    return ConfigError(f"{batch.path}:{use.job.line_of(use.key)}: {use.name()}.{use.key}: {what} "
                       f"({other.key} at line {other.job.line_of(other.key)}{there}); {expected}")

