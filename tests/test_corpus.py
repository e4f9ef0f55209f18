"""Conformance: every real .fap file in ../shared/fap-corpus parses with the frame count and FAP set its
SOURCES.md states; random and mutated inputs only ever raise the reader's own error type."""

import re

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from fapstream.errors import FapFormatError
from fapstream.mpeg4 import parse_fap, read_fap, stream_fap_set


def _expand(ranges: str) -> set[int]:
    out = set()
    for part in re.findall(r"\d+(?:-\d+)?", ranges):
        a, _, b = part.partition("-")
        out.update(range(int(a), int(b or a) + 1))
    return out


def _stated(corpus_dir):
    """Rows of the 'What each file exercises' table: file -> (frames, first, last, fps, FAP set)."""
    text = (corpus_dir / "SOURCES.md").read_text(encoding="utf-8")
    table = text.split("## What each file exercises", 1)[1]
    rows = {}
    for line in table.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) < 7 or not cells[0].endswith(".fap"):
            continue
        name, _, frames, numbers, fps, faps = cells[:6]
        actual, declared = (int(x) for x in re.findall(r"\d+", frames)[:2])
        nums = [int(x) for x in re.findall(r"\d+", numbers)]
        first, last = nums[0], nums[-1]
        rows[name] = (actual, declared, first, last, float(re.findall(r"[\d.]+", fps)[0]), _expand(faps))
    return rows


def test_sources_table_lists_every_file(corpus_dir):
    stated = _stated(corpus_dir)
    files = {p.name for p in corpus_dir.glob("*.fap")}
    assert files
    assert files == set(stated)


def test_corpus_files_parse_as_stated(corpus_dir):
    for name, (actual, declared, first, last, fps, faps) in _stated(corpus_dir).items():
        s = read_fap(corpus_dir / name)
        assert len(s.frames) == actual, name
        assert s.header.nframes == declared, name
        assert (s.frames[0].number, s.frames[-1].number) == (first, last), name
        assert s.header.fps == fps, name
        assert stream_fap_set(s.frames) == faps, name


def _corpus_texts():
    import os
    from pathlib import Path

    shared = Path(os.environ.get("FAPSTREAM_SHARED", Path(__file__).resolve().parent.parent.parent / "shared"))
    d = shared / "fap-corpus"
    return [p.read_text(encoding="latin-1") for p in sorted(d.glob("*.fap"))] if d.is_dir() else []


SEEDS = _corpus_texts() or ["2.1 x 25 1\n" + " ".join(["1"] * 3 + ["0"] * 65) + "\n0 3 4 5 6 7 8 9\n"]
TOKENS = ["0", "1", "2", "-1", "1.5", "nan", "inf", "#", "x", "2.1", "25", "\t", " ", "\r\n", "\n", "1e309", "-0", "63"]


@st.composite
def mutated(draw):
    text = draw(st.sampled_from(SEEDS))
    lines = text.splitlines(keepends=True)[:40]
    for _ in range(draw(st.integers(1, 6))):
        op = draw(st.sampled_from(["drop", "dup", "swap", "token", "cut", "insert"]))
        if not lines:
            break
        i = draw(st.integers(0, len(lines) - 1))
        if op == "drop":
            del lines[i]
        elif op == "dup":
            lines.insert(i, lines[i])
        elif op == "swap" and len(lines) > 1:
            j = draw(st.integers(0, len(lines) - 1))
            lines[i], lines[j] = lines[j], lines[i]
        elif op == "token":
            tok = lines[i].split()
            if tok:
                k = draw(st.integers(0, len(tok) - 1))
                tok[k] = draw(st.sampled_from(TOKENS))
                lines[i] = " ".join(tok) + "\n"
        elif op == "cut":
            lines[i] = lines[i][: draw(st.integers(0, len(lines[i])))]
        else:
            lines.insert(i, " ".join(draw(st.lists(st.sampled_from(TOKENS), max_size=70))) + "\n")
    return "".join(lines)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(mutated(), st.booleans())
def test_mutated_inputs_only_raise_fapformaterror(text, strict):
    try:
        s = parse_fap(text, strict=strict)
    except FapFormatError as e:
        assert e.line is None or e.line >= 0
        assert "expected" in str(e)
    else:
        for fr in s.frames:
            assert fr.values.shape == (68,)


@settings(max_examples=300, deadline=None)
@given(st.text(alphabet=st.sampled_from(list("0123456789 .-#\n\r\tabcnife")), max_size=400), st.booleans())
def test_random_text_only_raises_fapformaterror(text, strict):
    try:
        parse_fap(text, strict=strict)
    except FapFormatError:
        pass


@settings(max_examples=100, deadline=None)
@given(st.binary(max_size=300))
def test_random_bytes_only_raise_fapformaterror(data):
    import io

    from fapstream.mpeg4 import FapReader

    try:
        with FapReader(io.StringIO(data.decode("latin-1")), name="bytes.fap") as r:
            list(r)
    except FapFormatError:
        pass
