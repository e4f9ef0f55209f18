"""Play options are declared once (fapstream.pipeline.options): the flags of every front end, the YAML schema
and the documented key tables are derived from the declarations and cannot drift apart."""

import argparse
import sys
from pathlib import Path

import pytest

from fapstream.cli import build_parser, play_options, play_parser
from fapstream.errors import ConfigError
from fapstream.pipeline.config import apply_mapping
from fapstream.pipeline.options import (
    OPTIONS,
    PIXEL_OPTIONS,
    RESUME_IGNORES,
    PlayOptions,
    default_yaml,
    flag_names,
    key_table_markdown,
)

ROOT = Path(__file__).resolve().parent.parent

# one value per option, as a flag's text and as a YAML value; a new option fails test_every_option_has_a_sample
SAMPLES = {
    "bank": ("default@rig", "default@rig"),
    "solver": ("nnls", "nnls"),
    "solver_options": ("generations=150", {"generations": 150}),
    "seed": ("7", 7),
    "masked": ("hold", "hold"),
    "fps": ("12.5", 12.5),
    "frames": ("3:9", "3:9"),
    "audio": (str(ROOT / "samples" / "smile.fap"), str(ROOT / "samples" / "smile.fap")),
    "size": ("320x240", "320x240"),
    "camera": ("yaw=30,fov=20", {"yaw": 30, "fov": 20}),
    "background": ("#102030", "#102030"),
    "msaa": ("4", 4),
    "shading": ("fast", "fast"),
    "gl": ("osmesa", "osmesa"),
    "crf": ("23", 23),
    "preset": ("fast", "fast"),
    "workers": ("2", 2),
    "export_meshes": ("/tmp/m.npz", "/tmp/m.npz"),
    "weights_only": (None, True),  # a switch: --weights-only
    "keyframes": ("step", "step"),
    "gltf_encoding": ("float", "float"),
    "video": (None, False),  # a switch: --no-video
    "strict": (None, True),  # a switch: --strict
}
NON_OPTION_FLAGS = {"-h", "--help", "-o", "--output", "--config", "--no-progress", "--version", "-q", "--quiet", "-v",
                    "--verbose"}


def _flags(parser: argparse.ArgumentParser) -> set[str]:
    return {s for a in parser._actions for s in a.option_strings}


def test_every_option_has_a_sample():
    assert set(SAMPLES) == set(OPTIONS)


def test_the_play_flags_are_exactly_the_options():
    assert _flags(play_parser()) - NON_OPTION_FLAGS == {o.cli for o in OPTIONS.values()}


@pytest.mark.parametrize("name", list(SAMPLES))
def test_a_flag_and_its_yaml_key_give_the_same_option(name, tmp_path):
    text, value = SAMPLES[name]
    flag = OPTIONS[name].cli
    argv = ["x.fap", flag] + ([] if text is None else [text])
    if name == "video":
        argv += ["--export-meshes", "/tmp/m.npz"]
    from_flag = play_options(play_parser().parse_args(argv))
    doc = {name: value}
    if name == "video":
        doc["export_meshes"] = "/tmp/m.npz"
    from_yaml, _ = apply_mapping(PlayOptions(), doc, "c.yaml", "", str(tmp_path))
    assert getattr(from_flag, name) == getattr(from_yaml, name) != getattr(PlayOptions(), name)
    assert from_flag.check() == from_yaml.check()


@pytest.mark.parametrize("name", [n for n, (t, _) in SAMPLES.items() if t is not None and n not in (
    "bank", "audio", "export_meshes", "solver_options")])
def test_a_bad_flag_value_names_the_flag(name):
    bad = {"size": "641x480", "camera": "yaw=left", "frames": "x", "background": "blue"}.get(name, "nonsense")
    with pytest.raises(ConfigError, match=f"^{OPTIONS[name].cli}: "):
        play_options(play_parser().parse_args(["x.fap", OPTIONS[name].cli, bad]))


def test_check_offers_the_pixel_options_and_batch_the_machine_settings():
    sub = {a.dest: a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction)}["command"]
    check, batch = sub.choices["check"], sub.choices["batch"]
    assert set(flag_names("check")) == set(PIXEL_OPTIONS) | {"strict"}
    assert set(flag_names("check").values()) <= _flags(check)
    assert "--range" in _flags(check)
    assert "--frames" in _flags(check)  # --frames there picks the frames to check
    assert set(flag_names("batch").values()) == {"--gl", "--workers"} <= _flags(batch)
    serve = sub.choices["serve"]  # the face and solver, and the picture of a --record video
    assert {"bank", "solver", "solver_options", "seed", "masked", "size", "camera", "strict"} <= \
        set(flag_names("serve"))
    assert not {"frames", "fps", "export_meshes", "audio"} & set(flag_names("serve"))
    assert set(flag_names("serve").values()) <= _flags(serve)


def test_derived_sets():
    assert set(PIXEL_OPTIONS) == {"bank", "solver", "solver_options", "seed", "size", "fps", "frames", "camera",
                                  "background", "msaa", "shading", "masked", "gl"}
    assert RESUME_IGNORES == ("workers",)


def test_configs_default_yaml_is_current_and_plays_the_defaults():
    path = ROOT / "configs" / "default.yaml"
    assert path.read_text(encoding="utf-8") == default_yaml(), "run python scripts/make_option_docs.py"
    from fapstream.pipeline.config import load_config

    assert load_config(str(path)).check() == PlayOptions().check()


def test_readme_key_table_is_current():
    sys.path.insert(0, str(ROOT / "scripts"))
    from make_option_docs import readme_with_table

    text = (ROOT / "README.md").read_text(encoding="utf-8")
    assert readme_with_table(text) == text, "run python scripts/make_option_docs.py"
    assert key_table_markdown() in text


def test_options_set_from_python_are_checked_by_the_same_parsers():
    with pytest.raises(ConfigError, match="^size: expected WxH with multiples of 16"):
        PlayOptions(size=(641, 480)).check()
    with pytest.raises(ConfigError, match="^fps: expected a number"):
        PlayOptions(fps=float("inf")).check()
    assert PlayOptions(workers=0).check().workers is None
    assert PlayOptions(camera={"yaw": 30}).check().camera == {"yaw_deg": 30.0}


def test_numbers_are_checked_by_one_rule_everywhere():
    from fapstream.live.server import ServeConfig
    from fapstream.pipeline.config import parse_tolerance
    from fapstream.solvers.ga import GASolver
    from fapstream.util.checks import number

    assert number(3, int, 1, 64) == 3
    assert type(number(2.0, int)) is int
    assert number(" 8", int, 0, 255, text=True) == 8
    assert number(0.5, float, 0.0, 1.0) == 0.5
    assert type(number(1, float)) is float
    for bad in (True, float("nan"), float("inf"), 2 ** 2000, "3", 2.5, 0, 65, None, [1]):
        with pytest.raises(ConfigError, match=r"^workers: expected a whole number in 1\.\.64, got "):
            number(bad, int, 1, 64, "workers")
    with pytest.raises(ConfigError, match=r"^x: expected a number >= 0\.001, got -1$"):
        number(-1, float, 0.001, None, "x")
    # the same words wherever a number is read: play options, solver options, tolerances, server limits
    with pytest.raises(ConfigError, match=r"^workers: expected a whole number in 1\.\.64, got 100$"):
        PlayOptions(workers=100).check()
    with pytest.raises(ConfigError, match=r"^solver ga: generations: expected a whole number in 1\.\.10000, got 0$"):
        GASolver.params["generations"].parse(0, "solver ga: generations")
    with pytest.raises(ConfigError, match=r"^tolerance pixel: expected a whole number in 0\.\.255, got '300'$"):
        parse_tolerance("pixel=300")
    assert parse_tolerance("pixel=8,fraction=0.002,mean=1") == {"pixel": 8, "fraction": 0.002, "mean": 1.0}
    with pytest.raises(ConfigError, match=r"^max_senders: expected a whole number in 1\.\.64, got 65$"):
        ServeConfig(max_senders=65).check()
