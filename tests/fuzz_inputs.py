"""Hypothesis fuzz of the inputs beyond the .fap reader, through ``fapplay``'s main(): option values, YAML
configs, batch files, encoder archives and bank files. Only the project's own errors may come out: exit 0 or
2 with one ``fapplay: error:`` line, never the last-resort handler's exit 70 or a traceback.

Not collected by pytest directly (its name does not start with ``test_``): tests/test_fuzz.py runs it in a
child process under a 2 GiB address-space limit, so a blow-up fails instead of swapping the machine.
"""

import os
import string
import zipfile
from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from fapstream.cli import INTERNAL_ERROR
from fapstream.pipeline.options import OPTIONS

ROOT = Path(__file__).resolve().parent.parent
SMILE = str(ROOT / "samples" / "smile.fap")
EXAMPLES = int(os.environ.get("FAPSTREAM_FUZZ_EXAMPLES", "60"))
FUZZ = settings(max_examples=EXAMPLES, deadline=None, derandomize=True,
                suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])

NUMBERS = ["0", "-1", "1", "25", "inf", "-inf", "nan", ".nan", ".inf", "1e308", "-1e308", "1e-300", "1e999",
           "99999999999999999999999", "0x10", "1_000", "abc", "", " ", "true", "null", "[1, 2]", "{a: 1}",
           "640x480", "641x480", "0:4", "-5:-1", "yaw=30", "yaw=.nan", "generations=abc", "#102030"]
TEXT = st.text(alphabet=string.printable + "éß中\x00\x7f", max_size=40)


@pytest.fixture
def stubbed(monkeypatch, tmp_path):
    """No rendering: plays stop after prepare(), batches after their checks (what is fuzzed is the input)."""
    import fapstream.pipeline.batch as batch
    import fapstream.pipeline.play as play

    monkeypatch.setattr(play, "run_prepared", lambda prepared, output, progress=None, t0=None: _Result(prepared))
    def no_jobs(specs, parallel, on_result, func=None):
        for s in specs:
            on_result(batch.JobResult(s.job.index, s.job.name, "skipped", s.job.input, s.job.output))

    monkeypatch.setattr(batch, "run_local", no_jobs)
    monkeypatch.chdir(tmp_path)
    return tmp_path


class _Result:
    def __init__(self, prepared):
        self.output, self.frames, self.fps = None, prepared.n, prepared.fps
        self.seconds = {"total": 0.0}


def _run(fapplay, argv):
    """``fapplay ARGV`` (the conftest fixture): only the project's own outcomes; the stderr lines."""
    code, _, stderr = fapplay(*argv)
    err = stderr.strip().splitlines()
    assert code != INTERNAL_ERROR, err
    assert code in (0, 1, 2), (code, err)
    if code == 2:
        assert len(err) == 1, err
        assert err[0].startswith("fapplay: error: "), err
    return code, err


@FUZZ
@given(name=st.sampled_from(sorted(OPTIONS)), value=st.one_of(st.sampled_from(NUMBERS), TEXT))
def test_option_values(stubbed, fapplay, name, value):
    opt = OPTIONS[name]
    argv = [SMILE, "-o", "out.mp4", "-q"]
    argv += [opt.cli] if opt.action in ("true", "false") else [f"{opt.cli}={value}"]
    if name == "video":
        argv += ["--export-meshes", "m.npz"]
    _run(fapplay, argv)


VALUES = st.recursive(st.one_of(st.none(), st.booleans(), st.integers(-10**30, 10**30),
                                st.floats(allow_nan=True, allow_infinity=True), TEXT),
                      lambda inner: st.one_of(st.lists(inner, max_size=4),
                                              st.dictionaries(TEXT, inner, max_size=4)), max_leaves=12)
KEYS = st.one_of(st.sampled_from(sorted(OPTIONS)), TEXT)


def _mutate(data: bytes, edits) -> bytes:
    b = bytearray(data)
    for pos, byte in edits:
        if b:
            b[pos % len(b)] = byte
    return bytes(b)


@FUZZ
@given(doc=st.dictionaries(KEYS, VALUES, max_size=6))
def test_yaml_configs(stubbed, fapplay, doc):
    path = stubbed / "c.yaml"
    path.write_text(yaml.safe_dump(doc, allow_unicode=True), encoding="utf-8")
    _run(fapplay, [SMILE, "-o", "out.mp4", "--config", str(path), "-q"])


@FUZZ
@given(edits=st.lists(st.tuples(st.integers(0, 10**6), st.integers(0, 255)), min_size=1, max_size=8))
def test_mutated_config_and_batch_files(stubbed, fapplay, edits):
    for src, argv in (("configs/default.yaml", [SMILE, "-o", "out.mp4", "--config"]),
                      ("configs/batch_samples.yaml", ["batch"])):
        path = stubbed / Path(src).name
        path.write_bytes(_mutate((ROOT / src).read_bytes(), edits))
        # the batch file's relative paths must still point at the samples
        if "batch" in src:
            text = path.read_bytes().replace(b"../samples/", str(ROOT / "samples").encode() + b"/")
            path.write_bytes(text)
        _run(fapplay, argv + [str(path), "-q"] if argv[0] != "batch" else ["batch", str(path), "-q"])


@FUZZ
@given(jobs=st.lists(st.dictionaries(st.one_of(st.sampled_from(["input", "output", "name", "golden",
                                                                 "export_meshes", "bank", "size", "fps"]), KEYS),
                                     VALUES, max_size=5), max_size=4),
       defaults=st.dictionaries(KEYS, VALUES, max_size=3))
def test_generated_batch_files(stubbed, fapplay, jobs, defaults):
    for j in jobs:
        j.setdefault("input", SMILE)
    path = stubbed / "b.yaml"
    path.write_text(yaml.safe_dump({"defaults": defaults, "jobs": jobs}, allow_unicode=True), encoding="utf-8")
    _run(fapplay, ["batch", str(path), "-q"])


@pytest.fixture(scope="module")
def bank_V():
    from fapstream.bank.sources import load_bank

    return load_bank("default").V


ARRAYS = st.builds(
    lambda dtype, shape: np.zeros(shape, dtype=dtype),
    st.sampled_from(["<f4", "<f8", "<i4", "|u1", "?", "<U3", "<c8"]),
    st.lists(st.integers(0, 4), max_size=3).map(tuple))


@FUZZ
@given(extra=st.dictionaries(st.sampled_from(["positions", "fps", "faces", "x"]), ARRAYS, max_size=3),
       fps=st.one_of(st.none(), st.floats(allow_nan=True, allow_infinity=True)),
       edits=st.lists(st.tuples(st.integers(0, 10**6), st.integers(0, 255)), max_size=4))
def test_encoder_archives(stubbed, fapplay, bank_V, extra, fps, edits):
    path = stubbed / "m.npz"
    arrays = {"positions": np.zeros((1, bank_V, 3), np.float32), **extra}
    if fps is not None:
        arrays["fps"] = np.array(fps)
    np.savez(path, **arrays)
    path.write_bytes(_mutate(path.read_bytes(), edits))
    _run(fapplay, ["encode", str(path), "-o", "a.fap", "-q"])


@pytest.fixture(scope="module")
def small_bank(tmp_path_factory):
    from fapstream.bank.bank import build_bank
    from fapstream.bank.sources import load_rig

    path = tmp_path_factory.mktemp("bank") / "tiny.npz"
    build_bank(load_rig(f"dir:{ROOT / 'tests' / 'data' / 'tinyrig'}"), "rig").save(path)
    return path  # a path, not bytes: hypothesis prints the arguments of a failing case


@FUZZ
@given(edits=st.lists(st.tuples(st.integers(0, 10**7), st.integers(0, 255)), min_size=1, max_size=12),
       drop=st.sets(st.sampled_from(["json", "faces", "neutral", "disp", "fp_vertex", "fapu", "regions"]),
                    max_size=2))
def test_bank_files(stubbed, fapplay, small_bank, edits, drop):
    path = stubbed / "bank.npz"
    path.write_bytes(small_bank.read_bytes())
    if drop:
        with zipfile.ZipFile(path) as z:
            members = {n: z.read(n) for n in z.namelist() if n[:-4] not in drop}
        with zipfile.ZipFile(path, "w") as z:
            for n, data in members.items():
                z.writestr(n, data)
    path.write_bytes(_mutate(path.read_bytes(), edits))
    _run(fapplay, ["bank", "info", str(path), "--json"])
    _run(fapplay, ["check", SMILE, "--golden", "missing", "--bank", str(path), "-q"])
