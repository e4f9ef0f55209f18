"""Hostile .fap input: endless lines, absurd frame-number jumps, absurd frame rates and FAP values each end in
one FapFormatError naming the file and line, never in a MemoryError, an OverflowError, a run that solves
for hours, or non-finite positions. What could run away if a limit failed (an 8 GB line, a jump of 10**12
frames, /dev/zero, resampling past the length limit) runs in a child process under resource limits (2 GiB of
address space, a few CPU seconds), and the test asserts the project's error, not a kill; the rest runs
``fapplay`` in this process (the ``fapplay`` fixture), after the reader has refused the same input in-process."""

from __future__ import annotations

import io
import math
import subprocess
import warnings

import limits
import numpy as np
import pytest

from fapstream.errors import ConfigError, FapFormatError
from fapstream.mpeg4 import FapReader, parse_fap, read_fap
from fapstream.mpeg4.fapfile import FPS_RANGE, MAX_FAP_VALUE, MAX_FRAME_GAP, MAX_LINE_CHARS, MAX_STREAM_SECONDS
from fapstream.mpeg4.timeline import MAX_OUTPUT_SECONDS, output_frame_count

CPU_SECONDS = 8


def mask(*on, n=68):
    flags = ["0"] * n
    for i in on:
        flags[i - 1] = "1"
    return " ".join(flags)


M3 = mask(3)


def run_limited(code: str, *args: str) -> subprocess.CompletedProcess:
    """Run Python ``code`` in a child under this module's limits (see tests/limits.py)."""
    return limits.run_limited(code, *args, cpu_seconds=CPU_SECONDS)


def fapplay_limited(*argv: str) -> tuple[int, str, str]:
    """``fapplay ARGV`` in a limited child: (exit code, stdout, stderr), as the ``fapplay`` fixture gives them."""
    proc = run_limited("import sys\nfrom fapstream.cli import main\nsys.exit(main(sys.argv[1:]))\n", *argv)
    return proc.returncode, proc.stdout, proc.stderr


def fapplay_strict(fapplay, *argv):
    """``fapplay ARGV`` in this process with RuntimeWarnings (overflow, invalid values) fatal."""
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        return fapplay(*argv)


def assert_one_line_error(run, path, line: int, found: str) -> None:
    """The CLI failed with exactly one line naming ``path:line`` and containing ``found``."""
    code, _, stderr = run
    err = stderr.strip().splitlines()
    assert code == 2, stderr
    assert len(err) == 1, stderr
    assert err[0].startswith(f"fapplay: error: {path}:{line}: expected "), err[0]
    assert found in err[0], err[0]


def play_args(fap, tmp_path, *extra):
    return [str(fap), "--no-video", "--export-meshes", str(tmp_path / "out.npz"), "--no-progress", *extra]


def write(path, text: str):
    path.write_text(text, encoding="ascii")
    return path


# -- 1. line length ---------------------------------------------------------------------------------


def test_a_sparse_8_gb_file_of_one_line_is_rejected_at_line_1(tmp_path):
    p = tmp_path / "sparse.fap"
    with open(p, "wb") as f:
        f.truncate(8 << 30)  # sparse: no disk used, reads as 8 GB of NUL bytes without a newline
    for argv in (["info", str(p)], play_args(p, tmp_path)):
        # a child under limits: 8 GB read into memory if the line limit failed
        assert_one_line_error(fapplay_limited(*argv), p, 1, f"a line longer than {MAX_LINE_CHARS} characters")


def test_dev_zero_is_rejected_at_line_1():
    proc = run_limited("""
        from fapstream.errors import FapFormatError
        from fapstream.mpeg4 import read_fap
        try:
            read_fap("/dev/zero")
        except FapFormatError as e:
            print(e.line, e)
        """)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.startswith("1 /dev/zero:1: expected lines of at most 65536 characters"), proc.stdout


class EndlessLine(io.TextIOBase):
    """A readable text stream that is one endless line; counts the characters handed out."""

    def __init__(self, prefix: str = ""):
        self.prefix = prefix
        self.served = 0

    def readable(self) -> bool:
        return True

    def readline(self, size=-1) -> str:
        if self.prefix:
            line, _, rest = self.prefix.partition("\n")
            self.prefix = rest
            self.served += len(line) + 1
            return line + "\n"
        if size is None or size < 0:
            raise AssertionError("the reader asked for an unbounded line")
        self.served += size
        return "1" * size


def test_the_reader_never_reads_more_than_one_bounded_chunk_of_a_long_line():
    header = "# a comment\n2.1 x 25 1\n"
    src = EndlessLine(header)
    with pytest.raises(FapFormatError) as e:
        list(FapReader(src, name="endless.fap"))
    assert e.value.line == 3
    assert str(e.value).startswith("endless.fap:3: ")
    assert src.served == len(header) + MAX_LINE_CHARS + 1


@pytest.mark.parametrize("where", ["comment", "header", "mask", "values"])
def test_an_overlong_line_anywhere_names_its_line(tmp_path, where):
    long = "#" + "x" * MAX_LINE_CHARS if where == "comment" else "1" * (MAX_LINE_CHARS + 1)
    lines = ["2.1 x 25 2", M3, "0 1", M3, "1 2"]
    at = {"comment": 3, "header": 0, "mask": 3, "values": 4}[where]
    if where == "comment":
        lines.insert(at, long)
    else:
        lines[at] = long
    text = "\n".join(lines) + "\n"
    p = write(tmp_path / "long.fap", text)
    for read in (lambda: read_fap(p), lambda: parse_fap(text, name=str(p))):
        with pytest.raises(FapFormatError, match=f"line longer than {MAX_LINE_CHARS}") as e:
            read()
        assert e.value.line == at + 1
        assert e.value.path == str(p)


def test_a_line_of_exactly_the_maximum_length_is_read(tmp_path):
    comment = "#" + "c" * (MAX_LINE_CHARS - 1)
    header = "2.1 " + "n" * (MAX_LINE_CHARS - len("2.1  25 1")) + " 25 1"
    assert len(comment) == len(header) == MAX_LINE_CHARS
    text = f"{comment}\n{header}\r\n{M3}\n0 7"  # CRLF and a last line without a newline, too
    p = tmp_path / "edge.fap"
    p.write_bytes(text.encode("ascii"))
    for s in (read_fap(p), parse_fap(text.replace("\r\n", "\n"))):
        assert s.header.name == header.split()[1]
        assert s.frames[0].values[2] == 7


# -- 2. frame-number jumps and stream length --------------------------------------------------------


@pytest.mark.parametrize("jump", [10**8, 10**12])
def test_a_huge_jump_in_frame_numbers_is_an_error_at_its_line(tmp_path, jump):
    p = write(tmp_path / "jump.fap", f"2.1 x 25 2\n{M3}\n0 5\n{M3}\n{jump} 5\n")
    # a child under limits: 10**12 frames to solve if the jump limit failed
    assert_one_line_error(fapplay_limited(*play_args(p, tmp_path)), p, 5, f"jumping from 0 to {jump}")
    for strict in (False, True):
        with pytest.raises(FapFormatError, match=f"a jump of at most {MAX_FRAME_GAP} frames") as e:
            read_fap(p, strict=strict)
        assert e.value.line == 5


def test_the_largest_allowed_jump_is_read_with_a_warning():
    s = parse_fap(f"2.1 x 25 2\n{M3}\n0 5\n{M3}\n{MAX_FRAME_GAP} 5\n")
    assert s.frames[-1].number == MAX_FRAME_GAP
    assert any("jump" in w for w in s.warnings)
    with pytest.raises(FapFormatError) as e:
        parse_fap(f"2.1 x 25 2\n{M3}\n0 5\n{M3}\n{MAX_FRAME_GAP + 1} 5\n")
    assert e.value.line == 5


def test_many_allowed_jumps_still_stop_at_the_stream_length_limit(tmp_path, fapplay):
    fps = 25
    n = MAX_STREAM_SECONDS * fps // MAX_FRAME_GAP + 2
    body = "".join(f"{M3}\n{i * MAX_FRAME_GAP} 5\n" for i in range(n))
    p = write(tmp_path / "stairs.fap", f"2.1 x {fps} {n}\n{body}")
    first_bad = next(i for i in range(n) if i * MAX_FRAME_GAP + 1 > MAX_STREAM_SECONDS * fps)
    line = 1 + 2 * (first_bad + 1)
    with pytest.raises(FapFormatError, match="a stream of at most 86400 s") as e:
        read_fap(p)
    assert e.value.line == line
    assert_one_line_error(fapplay(*play_args(p, tmp_path)), p, line, "a stream of at most 86400 s")


def test_a_first_frame_number_far_from_zero_is_fine():
    s = parse_fap(f"2.1 x 25 2\n{M3}\n{10**30} 5\n{M3}\n{10**30 + 1} 6\n")
    assert [f.number for f in s.frames] == [10**30, 10**30 + 1]
    assert output_frame_count(10**30, 10**30 + 1, 25, 50) == 4


def test_output_frame_count_checks_rates_and_length():
    assert output_frame_count(0, 24, 25, 50) == 50
    assert output_frame_count(0, 24, 25, FPS_RANGE[1]) == 1000
    for bad in (1000.5, 0.0, -1, math.inf, math.nan, 1e308):
        with pytest.raises(ConfigError, match="fps"):
            output_frame_count(0, 24, 25, bad)
    with pytest.raises(ConfigError, match="stream fps"):
        output_frame_count(0, 24, 1e-300, 25)
    limit = MAX_OUTPUT_SECONDS * 25
    assert output_frame_count(0, limit - 1, 25, 25) == limit
    with pytest.raises(FapFormatError, match="a stream of at most 86400 s") as e:
        output_frame_count(0, limit, 25, 25, source="long.fap")
    assert str(e.value).startswith("long.fap: ")


def test_resample_refuses_frames_beyond_the_length_limit_without_generating_them():
    proc = run_limited("""
        from fapstream.errors import FapFormatError
        from fapstream.mpeg4 import FapFrame
        from fapstream.mpeg4.timeline import resample
        frames = [FapFrame.from_values(0, {3: 1.0}), FapFrame.from_values(10**12, {3: 2.0})]
        try:
            for _ in resample(frames, 25.0, 25.0):
                pass
        except FapFormatError as e:
            print("FapFormatError", e)
        """)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.startswith("FapFormatError")
    assert "a stream of at most 86400 s" in proc.stdout


# -- 3. header frame rate ---------------------------------------------------------------------------


@pytest.mark.parametrize("fps, extra", [("1e308", []), ("1e-300", ["--fps", "25"]), ("1001", []), ("0.0009", []),
                                        ("inf", []), ("nan", []), ("-25", [])])
def test_a_header_frame_rate_outside_the_range_is_an_error_at_the_header(tmp_path, fps, extra, fapplay):
    p = write(tmp_path / "rate.fap", f"2.1 x {fps} 75\n{M3}\n0 5\n")
    with pytest.raises(FapFormatError, match="a frame rate from 0.001 to 1000") as e:
        read_fap(p)  # first: the player reads the stream with this reader
    assert e.value.line == 1
    assert_one_line_error(fapplay(*play_args(p, tmp_path, *extra)), p, 1, f"found frame rate {fps!r}")
    # after a comment the header is line 2
    with pytest.raises(FapFormatError) as e:
        parse_fap(f"# made by hand\n2.1 x {fps} 1\n{M3}\n0 5\n")
    assert e.value.line == 2


@pytest.mark.parametrize("fps", [FPS_RANGE[0], FPS_RANGE[1], 29.97])
def test_frame_rates_at_the_ends_of_the_range_are_read(fps):
    assert parse_fap(f"2.1 x {fps!r} 1\n{M3}\n0 5\n").fps == fps


# -- 4. FAP value magnitude -------------------------------------------------------------------------


@pytest.mark.parametrize("solver", ["rbf", "ga"])
def test_huge_fap_values_are_an_error_at_their_line_not_nan_positions(tmp_path, solver, fapplay):
    p = write(tmp_path / "huge.fap", f"2.1 x 25 2\n{mask(3, 31)}\n0 5 7\n{mask(3, 31)}\n1 6 -1e308\n")
    run = fapplay_strict(fapplay, *play_args(p, tmp_path, "--fps", "50", "--solver", solver))
    assert_one_line_error(run, p, 5, "'-1e308' as the value of FAP 31 (raise_l_i_eyebrow, token 3)")
    assert not (tmp_path / "out.npz").exists()


def test_the_value_limit_is_inclusive():
    lim = int(MAX_FAP_VALUE)
    s = parse_fap(f"2.1 x 25 1\n{mask(3, 48)}\n0 {lim} {-lim}\n")
    assert s.frames[0].values[2] == lim
    assert s.frames[0].values[47] == -lim
    for v in (lim + 1, -lim - 1, "1e7", "-2.5e6"):
        with pytest.raises(FapFormatError, match=r"within \+-1e\+06 FAPU") as e:
            parse_fap(f"2.1 x 25 1\n{mask(3, 48)}\n0 5 {v}\n", name="v.fap")
        assert e.value.line == 3
        assert "FAP 48" in str(e.value)


@pytest.mark.parametrize("solver", ["rbf", "ga"])
def test_values_at_the_limit_solve_to_finite_positions_without_warnings(tmp_path, solver, fapplay):
    """The limit is low enough: every low-level FAP at +-MAX_FAP_VALUE, resampled to 50 fps, solves cleanly."""
    lim = int(MAX_FAP_VALUE)
    m = mask(*range(3, 69))
    body = "".join(f"{m}\n{i} " + " ".join(str(lim if (i + k) % 2 else -lim) for k in range(66)) + "\n"
                   for i in range(3))
    p = write(tmp_path / "edge.fap", f"2.1 x 25 3\n{body}")
    code, _, err = fapplay_strict(fapplay, *play_args(p, tmp_path, "--fps", "50", "--solver", solver, "-q"))
    assert code == 0, err
    with np.load(tmp_path / "out.npz") as z:
        assert z["positions"].shape[0] == 6
        assert np.isfinite(z["positions"]).all()


# -- the writer never writes what the reader rejects ------------------------------------------------


def test_the_writer_refuses_rates_and_values_the_reader_would_reject(tmp_path):
    from fapstream.mpeg4 import FapFrame, write_fap

    target = tmp_path / "out.fap"
    ok = [FapFrame.from_values(0, {3: MAX_FAP_VALUE})]
    for fps in (FPS_RANGE[1] * 2, FPS_RANGE[0] / 2):
        with pytest.raises(ValueError, match="fps must be a number from 0.001 to 1000"):
            write_fap(target, ok, fps)
    with pytest.raises(ValueError, match=r"FAP 31 value 2e\+06 is beyond"):
        write_fap(target, ok + [FapFrame.from_values(1, {31: 2 * MAX_FAP_VALUE})], 25)
    assert not target.exists()
    write_fap(target, ok, FPS_RANGE[0])
    assert read_fap(target).frames[0].values[2] == MAX_FAP_VALUE
