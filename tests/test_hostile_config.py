"""Hostile YAML in --config and batch files: a "billion laughs" of nested aliases, a non-UTF-8 file, a file too big
(or endless), nesting too deep, integers too long, control characters, and values whose repr() is huge. Each ends
in one ConfigError line naming the file and line, never in a traceback, a MemoryError or a run that has to be
killed. What could run away if a limit failed (alias expansion, nesting a hundred thousand deep, an endless file)
runs in a child process under resource limits (2 GiB of address space, a few CPU seconds), and the test asserts
the project's error, not a kill; the rest runs ``fapplay`` in this process (the ``fapplay`` fixture)."""

from __future__ import annotations

import subprocess
import textwrap
from pathlib import Path

import limits
import pytest

from fapstream.errors import ConfigError
from fapstream.pipeline import config
from fapstream.pipeline.config import load_batch, load_config
from fapstream.util import yamlio
from fapstream.util.text import SHOWN_CHARS, short_repr, shorten
from fapstream.util.yamlio import MAX_BYTES, MAX_DEPTH, MAX_INT_DIGITS, MAX_NODES, load_yaml

ROOT = Path(__file__).resolve().parent.parent
SMILE = ROOT / "samples" / "smile.fap"
CPU_SECONDS = 20


def run_limited(code: str, *args: str) -> subprocess.CompletedProcess:
    """Run Python ``code`` in a child under this module's limits (see tests/limits.py)."""
    return limits.run_limited(code, *args, cpu_seconds=CPU_SECONDS)


def fapplay_limited(*argv) -> tuple[int, str, str]:
    """``fapplay ARGV`` in a limited child: (exit code, stdout, stderr), as the ``fapplay`` fixture gives them."""
    proc = run_limited("import sys\nfrom fapstream.cli import main\nsys.exit(main(sys.argv[1:]))\n",
                       *map(str, argv))
    return proc.returncode, proc.stdout, proc.stderr


def assert_one_line_error(run, path, line: int, found: str) -> str:
    """The CLI failed (exit 2) with exactly one line naming ``path:line`` and containing ``found``."""
    code, _, stderr = run
    err = stderr.strip().splitlines()
    assert code == 2, stderr[-2000:]
    assert len(err) == 1, stderr[-2000:]
    assert err[0].startswith(f"fapplay: error: {path}:{line}: "), err[0]
    assert found in err[0], err[0]
    return err[0]


def both_ways(tmp_path, body: str, indent: str = "  "):
    """The same hostile YAML under ``camera:`` of a --config file and of a batch job: (argv, file, first line)."""
    cfg = tmp_path / "hostile.yaml"
    cfg.write_text("camera:\n" + textwrap.indent(body, indent))
    batch = tmp_path / "hostile_batch.yaml"
    batch.write_text(f"jobs:\n  - input: {SMILE}\n    output: out.mp4\n    camera:\n" + textwrap.indent(body, "      "))
    return [([SMILE, "-o", tmp_path / "x.mp4", "--config", cfg], cfg, 2),
            (["batch", batch], batch, 5)]


def laughs(levels: int = 9, width: int = 9) -> str:
    """The reproducer: each level a list of ``width`` aliases of the level before (9**9 values from 1 KB)."""
    lines = [f"- &l0 [{', '.join(['lol'] * width)}]"]
    for i in range(1, levels):
        lines.append(f"- &l{i} [{', '.join([f'*l{i - 1}'] * width)}]")
    return "\n".join(lines) + "\n"


def first_level_past_the_limit(size: int, grow) -> int:
    """Which level (0-based) of a laughs document takes the expanded count past MAX_NODES."""
    total = level = 0
    while True:
        total += size + 1  # the level's values, and its key or list item
        if total > MAX_NODES:
            return level
        size, level = grow(size), level + 1


# -- 1. alias expansion --------------------------------------------------------------------------------


def test_the_billion_laughs_reproducer_is_an_error_at_its_line(tmp_path):
    body = laughs()
    assert len(body) < 1100
    past = first_level_past_the_limit(10, lambda n: 1 + 9 * n)
    assert 3 <= past <= 7
    for argv, path, first in both_ways(tmp_path, body):
        # a child under limits: 9**9 values if the alias limit failed
        line = assert_one_line_error(fapplay_limited(*argv), path, first + past,
                                     f"expected at most {MAX_NODES:,} YAML values")
        assert len(line) < 300


def test_billion_laughs_through_a_mapping_and_merge_keys(tmp_path):
    lines = ["a0: &a0 {k0: x, k1: x, k2: x, k3: x, k4: x, k5: x, k6: x, k7: x}"]
    for i in range(1, 9):
        refs = ", ".join(f"k{j}: *a{i - 1}" for j in range(8))
        lines.append(f"a{i}: &a{i} {{{refs}}}")
    lines.append("z: {<<: [*a8, *a8]}")
    p = tmp_path / "merge.yaml"
    p.write_text("\n".join(lines) + "\n")
    proc = run_limited("""
        import sys
        from fapstream.util.yamlio import load_yaml
        from fapstream.errors import ConfigError
        try:
            load_yaml(sys.argv[1])
        except ConfigError as e:
            print(e)
        """, str(p))
    assert proc.returncode == 0, proc.stderr
    past = first_level_past_the_limit(17, lambda n: 1 + 8 + 8 * n)
    assert proc.stdout.startswith(f"{p}:{past + 1}: expected at most {MAX_NODES:,} YAML values"), proc.stdout


def test_aliases_count_as_the_values_they_repeat(tmp_path, monkeypatch):
    p = tmp_path / "a.yaml"
    p.write_text("a: &a [1, 2, 3]\nb: *a\nc: *a\n")
    # the mapping, 3 keys, the list and its 3 items, and twice the 4 values the alias repeats
    monkeypatch.setattr(yamlio, "MAX_NODES", 1 + 3 + 4 + 2 * 4)
    assert load_yaml(p) == {"a": [1, 2, 3], "b": [1, 2, 3], "c": [1, 2, 3]}
    monkeypatch.setattr(yamlio, "MAX_NODES", 1 + 3 + 4 + 2 * 4 - 1)
    with pytest.raises(ConfigError, match=rf"^{p}:3: expected at most 15 YAML values"):
        load_yaml(p)


def test_a_recursive_alias_is_an_error_at_its_line(tmp_path):
    p = tmp_path / "r.yaml"
    p.write_text("size: 320x240\ncamera: &c\n  yaw: *c\n")
    with pytest.raises(ConfigError) as e:
        load_config(p)
    assert str(e.value) == f"{p}:3: expected a finite document, found alias *c inside the value it repeats"


def test_the_limits_hold_without_libyaml(tmp_path):
    """The pure-Python parser (PyYAML without libyaml) counts the same way."""
    p = tmp_path / "l.yaml"
    p.write_text("camera:\n" + textwrap.indent(laughs(), "  "))
    proc = run_limited("""
        import sys
        sys.modules["yaml._yaml"] = None  # as if PyYAML were built without libyaml
        from fapstream.util import yamlio
        from fapstream.pipeline.config import load_config
        from fapstream.errors import ConfigError
        assert len(yamlio._PARSING) == 3, yamlio._PARSING
        try:
            load_config(sys.argv[1])
        except ConfigError as e:
            print(e)
        """, str(p))
    assert proc.returncode == 0, proc.stderr
    past = first_level_past_the_limit(10, lambda n: 1 + 9 * n)
    assert proc.stdout.startswith(f"{p}:{past + 2}: expected at most {MAX_NODES:,} YAML values"), proc.stdout


# -- 2. encoding -------------------------------------------------------------------------------------------


@pytest.mark.parametrize("kind", ["config", "batch"])
def test_a_latin1_file_names_the_line_and_byte(tmp_path, kind, fapplay):
    p = tmp_path / f"{kind}.yaml"
    text = ("size: 320x240\n# café au lait\n" if kind == "config" else
            f"jobs:\n  - input: {SMILE}\n    output: out.mp4   # café\n")
    p.write_bytes(text.encode("latin-1"))
    offset = text.encode("latin-1").index(b"\xe9")
    argv = [SMILE, "-o", tmp_path / "x.mp4", "--config", p] if kind == "config" else ["batch", p]
    assert_one_line_error(fapplay(*argv), p, text.count("\n", 0, text.index("é")) + 1,
                          f"expected UTF-8 text, found byte 0xe9 at offset {offset}")


def test_a_utf8_file_with_a_bom_and_accents_is_read(tmp_path):
    p = tmp_path / "c.yaml"
    p.write_bytes("\ufeff# café\nsize: 320x240\n".encode("utf-8"))
    assert load_config(p).size == (320, 240)


def test_a_control_character_names_its_line(tmp_path):
    p = tmp_path / "c.yaml"
    p.write_text("# é\nsize: 320x240\nseed: \x01\n")
    with pytest.raises(ConfigError) as e:
        load_config(p)
    assert str(e.value).startswith(f"{p}:3: expected printable text, found character #x0001")


# -- 3. size, depth, numbers ----------------------------------------------------------------------------------


def test_a_file_past_the_size_limit_is_refused_unread(tmp_path, fapplay):
    p = tmp_path / "big.yaml"
    with open(p, "wb") as f:
        f.truncate(50 << 20)  # sparse: 50 MB of NUL bytes, as long as the 531,916-job reproducer
    assert_one_line_error(fapplay("batch", p), p, 1, "expected a YAML file of at most 16 MiB, found 50 MiB")


def test_a_50_mb_batch_file_of_531916_jobs_is_refused_at_once(tmp_path, fapplay):
    p = tmp_path / "jobs.yaml"
    job = f"  - {{input: {SMILE}, output: out/j.mp4}}\n"
    n = (50 << 20) // len(job)
    head = "jobs:\n"
    p.write_text(head + job * n)
    # the line the limit falls on: the reader reads MAX_BYTES + 1 bytes and counts their newlines (the job
    # line's length depends on where the checkout is)
    line = (MAX_BYTES + 1 - len(head)) // len(job) + 2
    assert_one_line_error(fapplay("batch", p), p, line, "expected a YAML file of at most 16 MiB, found 50")


def test_an_endless_file_is_read_no_further_than_the_limit():
    proc = run_limited("""
        from fapstream.errors import ConfigError
        from fapstream.pipeline.config import load_config
        try:
            load_config("/dev/zero")
        except ConfigError as e:
            print(e)
        """)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "/dev/zero:1: expected a YAML file of at most 16 MiB, found more", proc.stdout


def test_a_file_of_exactly_the_limit_is_read(tmp_path):
    p = tmp_path / "c.yaml"
    head = "size: 320x240\n"
    p.write_text(head + "#" * (MAX_BYTES - len(head) - 1) + "\n")
    assert p.stat().st_size == MAX_BYTES
    assert load_config(p).size == (320, 240)


@pytest.mark.parametrize("depth", [MAX_DEPTH, 100_000])  # with the mapping around it: one level too many
def test_nesting_too_deep_is_an_error_not_a_recursion_error(tmp_path, depth, fapplay):
    p = tmp_path / "deep.yaml"
    p.write_text("seed: 1\ncamera: " + "[" * depth + "]" * depth + "\n")
    # a hundred thousand levels in a child under limits: a stack overflow there if the depth limit failed
    run = fapplay_limited if depth > 1000 else fapplay
    result = run(SMILE, "-o", tmp_path / "x.mp4", "--config", p)
    assert_one_line_error(result, p, 2, "nest" if depth > 1000 else f"expected YAML nested at most {MAX_DEPTH}")


def test_nesting_up_to_the_limit_is_read(tmp_path):
    p = tmp_path / "deep.yaml"
    p.write_text("x: " + "[" * (MAX_DEPTH - 1) + "]" * (MAX_DEPTH - 1) + "\n")
    doc = load_yaml(p)
    for _ in range(MAX_DEPTH - 1):
        doc = doc["x"] if isinstance(doc, dict) else doc[0]
    assert doc == []


@pytest.mark.parametrize("digits", [MAX_INT_DIGITS + 1, 5000])
def test_an_integer_too_long_is_an_error_at_its_line(tmp_path, digits, fapplay):
    p = tmp_path / "c.yaml"
    p.write_text("size: 320x240\nseed: " + "9" * digits + "\n")
    assert_one_line_error(fapplay(SMILE, "-o", tmp_path / "x.mp4", "--config", p), p, 2,
                          f"expected an integer of at most {MAX_INT_DIGITS} digits, found one of {digits:,}")


def test_integers_up_to_the_limit_still_read(tmp_path):
    p = tmp_path / "c.yaml"
    p.write_text(f"a: {'9' * MAX_INT_DIGITS}\nb: 0x_ff\nc: -1_000\n")
    assert load_yaml(p) == {"a": int("9" * MAX_INT_DIGITS), "b": 255, "c": -1000}


# -- 4. bounded messages ------------------------------------------------------------------------------------


def test_short_repr_is_repr_for_short_values():
    import datetime

    from fapstream.util.yamlio import LineDict, LineList

    values = [1, -5, 10 ** 50, 1.5, float("inf"), True, None, "many", "it's", "x" * (SHOWN_CHARS - 2), b"x",
              [1, 2], [[]], (1,), (), {}, {"a": [1, {"b": 2}]}, {1, 2}, set(), frozenset({3}), frozenset(),
              datetime.date(2020, 1, 2)]
    for v in values:
        assert short_repr(v) == repr(v)
    d = LineDict(a=LineList([1, 2]))
    assert short_repr(d) == "{'a': [1, 2]}"
    loop = [1]
    loop.append(loop)
    assert short_repr(loop) == repr(loop)
    same = {}
    same["me"] = same
    assert short_repr(same) == repr(same)


def test_short_repr_of_huge_values_costs_only_its_length():
    x = ["x"] * 9
    for _ in range(9):
        x = [x] * 9  # 9**10 items shared by reference: repr() would not finish
    shown = short_repr(x)
    assert len(shown) == SHOWN_CHARS
    assert shown.startswith("[[[[")
    assert shown.endswith("...")
    assert len(short_repr("y" * 10 ** 7)) == SHOWN_CHARS
    assert short_repr(10 ** 5000) == "<int of 16610 bits>"
    assert short_repr({"k" * 1000: 1}, 20) == "{'kkkkkkkkkkkkkkk..."
    assert shorten("p" * 500) == "p" * (SHOWN_CHARS - 3) + "..."
    assert shorten("short") == "short"


def test_messages_show_a_huge_value_in_one_short_line(tmp_path):
    p = tmp_path / "c.yaml"
    p.write_text("camera: [" + ", ".join(["0"] * 100_000) + "]\n")
    with pytest.raises(ConfigError) as e:
        load_config(p)
    msg = str(e.value)
    assert msg.startswith(f"{p}:1: camera: expected a mapping")
    assert "\n" not in msg
    assert len(msg) <= len(str(p)) + config.MESSAGE_CHARS + 20


def test_huge_keys_and_names_are_cut_in_messages(tmp_path):
    p = tmp_path / "c.yaml"
    key = "k" * 1000
    p.write_text(f'"{key}": 1\n')
    with pytest.raises(ConfigError) as e:
        load_config(p)
    assert str(e.value).startswith(f"{p}:1: {'k' * (SHOWN_CHARS - 3)}...: unknown key")
    assert len(str(e.value)) < 700
    b = tmp_path / "b.yaml"
    b.write_text(f"jobs:\n  - {{input: {SMILE}, output: a.mp4, name: [{', '.join(['0'] * 10_000)}]}}\n")
    with pytest.raises(ConfigError) as e:
        load_batch(b)
    assert str(e.value) == f"{b}:2: jobs[0].name: expected a text name, got {short_repr([0] * 10_000)}"
    d = tmp_path / "d.yaml"
    d.write_text(f"{key}x: 1\n{key}x: 2\n".replace(key, "d" * 100))
    with pytest.raises(ConfigError) as e:
        load_config(d)
    assert str(e.value).startswith(f"{d}:2: invalid YAML (duplicate key 'ddd")
    assert len(str(e.value)) < 200


@pytest.mark.parametrize("value", ["!!float abc", "!!bool abc", "!!timestamp abc", "!!timestamp 2020-99-99",
                                   "!!map [1]", "!!seq {a: 1}", "!!int abc", "!!python/object:os.system x"])
def test_an_explicit_tag_its_value_cannot_take_is_an_error_at_its_line(tmp_path, value):
    p = tmp_path / "c.yaml"
    p.write_text(f"size: 320x240\nseed: {value}\n")
    with pytest.raises(ConfigError) as e:
        load_config(p)
    assert str(e.value).startswith(f"{p}:2: invalid YAML ("), str(e.value)
    assert "\n" not in str(e.value), str(e.value)
