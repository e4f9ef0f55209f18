"""The .fap reader and writer: variants, errors, strict mode, streaming, round trips."""

import io
import re
import tracemalloc
import weakref

import numpy as np
import pytest

from fapstream.errors import FapFormatError
from fapstream.mpeg4 import Expression, FapFrame, FapReader, Viseme, parse_fap, read_fap, write_fap
from fapstream.mpeg4.fapfile import format_frame


def mask(*on, n=68):
    flags = ["0"] * n
    for i in on:
        flags[i - 1] = "1"
    return " ".join(flags)


BASIC = f"""2.1 test.fap 25 2
{mask(3, 31)}
0 100 -20
{mask(3, 31)}
1 200 40
"""


def test_basic_file():
    s = parse_fap(BASIC)
    assert s.header.version == "2.1"
    assert s.header.name == "test.fap"
    assert s.header.fps == 25
    assert s.header.nframes == 2
    assert [f.number for f in s.frames] == [0, 1]
    f = s.frames[1]
    assert f.mask[2]
    assert f.mask[30]
    assert f.mask.sum() == 2
    assert f.values[2] == 200
    assert f.values[30] == 40
    assert f.line == 5
    assert s.warnings == []


def test_every_real_world_variant():
    text = (
        "# a comment before the header\r\n"
        "   \r\n"
        "2.0 C:\\some dir\\my anim.fap 10 3\r\n"
        f"{mask(1, 2, 3)} 0\t \r\n"  # 69 flags, trailing blanks, CRLF
        "0\t3 5 40 1  1 63 6 20 0 0\t-12.5   \r\n"  # FAP 1 as 4 fields, FAP 2 as 6, a float
        "# a comment between frames\n"
        f"{mask(1)}\n"
        "1 7\n"  # FAP 1 as the single-field form
        f"{mask(19, 20)}\n"
        "3 1024 1024\n"  # mask changes, a gap (2 missing)
    )
    s = parse_fap(text)
    assert s.header.version == "2.0"
    assert s.header.name == "C:\\some dir\\my anim.fap"
    assert s.header.fps == 10
    f0, f1, f2 = s.frames
    assert f0.viseme == Viseme(3, 5, 40, 1)
    assert f0.expression == Expression(1, 63, 6, 20, 0, 0)
    assert f0.values[2] == -12.5
    assert f1.viseme == Viseme(7, 0, 63, 0)
    assert f1.expression is None
    assert f2.number == 3
    assert f2.values[18] == 1024
    assert not f2.mask[2]
    kinds = " ".join(s.warnings)
    for word in ("69 mask flags", "one value", "jump", "non-integer"):
        assert word in kinds, word
    # every warning names the source and a line
    assert all(re.match(r"<string>:\d+: ", w) for w in s.warnings)


def test_frames_may_start_at_one_and_versions_vary():
    for version in ("2.0", "2.1", "2.2"):
        s = parse_fap(f"{version} x 2 1\n{mask(3)}\n1 5\n")
        assert s.frames[0].number == 1
        assert s.warnings == []


@pytest.mark.parametrize(
    "text, line, found",
    [
        ("", 0, "empty file"),
        ("# only a comment\n", 1, "empty file"),
        (f"{mask(3)}\n0 1\n", 1, "mask line where the header"),
        ("2.1 x\n", 1, "header field"),
        ("v2.1 x 25 1\n", 1, "version"),
        ("2.1 x fast 1\n", 1, "frame rate"),
        ("2.1 x 0 1\n", 1, "frame rate"),
        ("2.1 x 25 many\n", 1, "frame count"),
        (f"2.1 x 25 1\n{mask(3)}\n", 3, "truncated"),
        (f"2.1 x 25 1\n{mask(3)} 0 0\n0 1\n", 2, "70 tokens"),
        (f"2.1 x 25 1\n{mask(3)}\n0 1 2\n", 3, "3 tokens on the value line"),
        (f"2.1 x 25 1\n{mask(3)}\n0 abc\n", 3, "'abc'"),
        (f"2.1 x 25 1\n{mask(3)}\n0 nan\n", 3, "'nan'"),
        (f"2.1 x 25 1\n{mask(3)}\n0 inf\n", 3, "'inf'"),
        (f"2.1 x 25 2\n{mask(3)}\n5 1\n{mask(3)}\n4 1\n", 5, "frame number 4 after frame 5"),
        (f"2.1 x 25 2\n{mask(3)}\n0 1\n{mask(3)}\n0 1\n", 5, "frame number 0 after frame 0"),
        ("2.1 x 25 1\n" + mask(3).replace("1", "2") + "\n0 1\n", 2, "mask flag '2'"),
        (f"2.1 x 25 1\n{mask(3)}\n-1 1\n", 3, "frame number"),
        (f"2.1 x 25 1\n{mask(1)}\n0 1 2 x 0\n", 3, "FAP 1 viseme"),
    ],
)
def test_errors_name_file_line_found_expected(text, line, found):
    with pytest.raises(FapFormatError) as e:
        parse_fap(text, name="bad.fap")
    err = e.value
    assert err.path == "bad.fap"
    assert err.line == line
    assert found in str(err)
    assert "expected" in str(err)
    assert str(err).startswith(f"bad.fap:{line}:" if line else "bad.fap")


STRICT_REJECTS = [
    f"2.1 x 25 1\n{mask(3)} 0\n0 1\n",  # 69 flags
    f"2.1 x 25 1\n{mask(1)}\n0 3\n",  # one-field FAP 1
    f"2.1 x 25 1\n{mask(3)}\n0 1.5\n",  # float value
    f"2.1 x 25 2\n{mask(3)}\n0 1\n{mask(3)}\n2 1\n",  # gap
    f"2.1 x 25 5\n{mask(3)}\n0 1\n",  # frame count differs from the header
    f"3.0 x 25 1\n{mask(3)}\n0 1\n",  # unknown version
    f"2.1 x 25 1\n{mask(3)}\n0 -5\n",  # negative open_jaw (unidirectional)
    f"2.1 x 25 1\n{mask(1)}\n0 20 0 63 0\n",  # viseme number out of range
    f"2.1 x 25 1\n{mask(2)}\n0 1 99 0 0 0 0\n",  # intensity out of range
]


@pytest.mark.parametrize("text", STRICT_REJECTS)
def test_strict_rejects_what_tolerant_warns_about(text):
    s = parse_fap(text)
    assert len(s.warnings) >= 1
    with pytest.raises(FapFormatError, match="strict"):
        parse_fap(text, strict=True)


def test_out_of_range_high_level_values_are_clamped():
    s = parse_fap(f"2.1 x 25 1\n{mask(1, 2)}\n0 20 0 80 0 1 99 9 0 0 0\n")
    assert s.frames[0].viseme == Viseme(14, 0, 63, 0)
    assert s.frames[0].expression == Expression(1, 63, 6, 0, 0, 0)


def _round_trip(frames, fps=25.0, name="rt", strict=True):
    buf = io.StringIO()
    write_fap(buf, frames, fps, name=name)
    return parse_fap(buf.getvalue(), strict=strict), buf.getvalue()


def test_writer_round_trip_exact(tmp_path):
    rng = np.random.default_rng(1)
    frames = []
    for i in range(20):
        vals = {int(k): float(rng.integers(-900, 900)) for k in rng.choice(np.arange(3, 69), 10, replace=False)}
        for uni in (3, 14, 41, 42, 47):  # unidirectional: a strict reader rejects negatives
            if uni in vals:
                vals[uni] = abs(vals[uni])
        vis = (Viseme(int(rng.integers(0, 15)), int(rng.integers(0, 15)), int(rng.integers(0, 64)), 0)
               if i % 3 == 0 else None)
        exp = Expression(int(rng.integers(0, 7)), int(rng.integers(0, 64)), 0, 0, 0, 0) if i % 4 == 0 else None
        frames.append(FapFrame.from_values(i, vals, vis, exp))
    back, text = _round_trip(frames, name="round trip")
    assert text.splitlines()[0] == "2.1 round trip 25 20"
    assert all(len(line.split()) == 68 for line in text.splitlines()[1::2])
    for a, b in zip(frames, back.frames, strict=True):
        assert a.number == b.number
        assert np.array_equal(a.mask, b.mask)
        assert np.array_equal(a.values, b.values)
        assert a.viseme == b.viseme
        assert a.expression == b.expression
    # also through a file path (atomic write)
    path = tmp_path / "rt.fap"
    write_fap(path, frames, 25)
    assert len(read_fap(path).frames) == 20


def test_writer_keeps_float_values_exact():
    frames = [FapFrame.from_values(0, {3: 0.1 + 0.2, 31: -1e-7, 49: 123456.75})]
    back, _ = _round_trip(frames, strict=False)  # floats are a tolerated extension
    assert back.frames[0].values[2] == 0.1 + 0.2
    assert back.frames[0].values[30] == -1e-7
    assert back.frames[0].values[48] == 123456.75


def test_writer_failure_leaves_no_file(tmp_path):
    bad = [FapFrame.from_values(0, {3: 1.0}), FapFrame.from_values(1, {3: float("nan")})]
    target = tmp_path / "out.fap"
    with pytest.raises(ValueError):
        write_fap(target, bad, 25)
    assert list(tmp_path.iterdir()) == []


class CountingLines(io.TextIOBase):
    """A text stream that generates a long .fap on demand and counts the lines handed out."""

    def __init__(self, frames):
        self.frames = frames
        self.served = 0
        self._mask = mask(3, 4, 5, 31, 32)

    def __iter__(self):
        yield "2.1 long 25 %d\n" % self.frames
        self.served += 1
        for i in range(self.frames):
            yield self._mask + "\n"
            yield f"{i} {i % 500} -3 4 100 -100\n"
            self.served += 2


def test_reader_streams_lazily():
    src = CountingLines(100_000)
    reader = FapReader(src, name="long.fap")
    it = iter(reader)
    first = next(it)
    assert first.number == 0
    assert src.served <= 5  # it has not slurped the file


@pytest.mark.slow
def test_reader_memory_is_bounded_for_100k_frames():
    """Frames are not retained: each is garbage once the caller drops it, and the source is read lazily."""
    src = CountingLines(100_000)
    refs = []
    n = 0
    for fr in FapReader(src, name="long.fap"):
        n += 1
        if n % 10_000 == 1:
            refs.append(weakref.ref(fr))
        assert src.served <= 2 * n + 3  # never more than a line pair ahead
    del fr
    assert n == 100_000
    assert all(r() is None for r in refs)


def test_reader_peak_memory_does_not_grow_with_length():
    def peak(frames):
        tracemalloc.start()
        for _ in FapReader(CountingLines(frames), name="long.fap"):
            pass
        p = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        return p

    short, long = peak(500), peak(5_000)
    assert long < short * 1.5 + 20_000


def test_reader_accepts_a_path_and_reports_missing_files(tmp_path):
    with pytest.raises(FapFormatError, match="cannot be opened"):
        read_fap(tmp_path / "missing.fap")
    p = tmp_path / "a.fap"
    p.write_bytes(BASIC.encode())
    assert len(read_fap(p).frames) == 2


def test_format_frame_sets_high_level_flags_from_records():
    fr = FapFrame.from_values(4, {5: 10}, viseme=Viseme(1, 2, 30, 0))
    mask_line, values = format_frame(fr).splitlines()
    assert mask_line.split()[0] == "1"
    assert mask_line.split()[1] == "0"
    assert values.split() == ["4", "1", "2", "30", "0", "10"]


def test_a_leading_utf8_bom_is_accepted_with_one_warning_and_rejected_when_strict(tmp_path, corpus_dir):
    src = sorted(corpus_dir.glob("*.fap"))[0]
    plain = read_fap(src)
    p = tmp_path / "bom.fap"
    p.write_bytes(b"\xef\xbb\xbf" + src.read_bytes())
    got = read_fap(p)
    assert len(got.frames) == len(plain.frames)
    assert got.header == plain.header
    assert all(np.array_equal(a.values, b.values) for a, b in zip(got.frames, plain.frames, strict=True))
    boms = [w for w in got.warnings if "byte-order mark" in w]
    assert len(boms) == 1
    assert boms[0].startswith(f"{p}:1:")
    with pytest.raises(FapFormatError, match=r"bom\.fap:1: .*byte-order mark"):
        read_fap(p, strict=True)
    # a text stream holding the decoded mark reads the same
    assert len(parse_fap("\ufeff" + src.read_text(encoding="latin-1")).frames) == len(plain.frames)


def test_an_undecodable_byte_later_in_the_file_names_the_file_and_line(tmp_path):
    p = tmp_path / "bad.fap"
    lines = BASIC.encode().split(b"\n")
    lines[2] = b"\xff\xfe" + lines[2]
    p.write_bytes(b"\n".join(lines))
    with pytest.raises(FapFormatError, match=r"bad\.fap:3: "):
        read_fap(p)
