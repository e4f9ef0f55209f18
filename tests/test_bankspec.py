"""BankSpec: the --bank value parsed once (fapstream.bank.sources), and load_rig/load_bank built on it."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from fapstream.bank import sources
from fapstream.bank.sources import RIG_SOURCES, BankSpec, default_recipes, load_bank, load_rig
from fapstream.errors import BankError, ConfigError

TINY = Path(__file__).resolve().parent / "data" / "tinyrig"
HOME = os.path.expanduser("~")

# text -> (kind, path, rig, recipes, canonical text)
FORMS = {
    "default": ("rig", None, "default", "default", "default"),
    "default@": ("rig", None, "default", "default", "default"),
    "default@default": ("rig", None, "default", "default", "default"),
    "default@rig": ("rig", None, "default", "rig", "default@rig"),
    "default@my/recipes.yaml": ("rig", None, "default", "my/recipes.yaml", "default@my/recipes.yaml"),
    "default@/r/a@b.yaml": ("rig", None, "default", "/r/a@b.yaml", "default@/r/a@b.yaml"),
    "ict:/data/ict": ("rig", None, "ict:/data/ict", "default", "ict:/data/ict"),
    "ict:faces/ict@rig": ("rig", None, "ict:faces/ict", "rig", "ict:faces/ict@rig"),
    "ict:x@default": ("rig", None, "ict:x", "default", "ict:x"),
    "dir:myface": ("rig", None, "dir:myface", "rig", "dir:myface"),
    "dir:myface@": ("rig", None, "dir:myface", "rig", "dir:myface"),
    "dir:myface@rig": ("rig", None, "dir:myface", "rig", "dir:myface"),
    "dir:myface@default": ("rig", None, "dir:myface", "default", "dir:myface@default"),
    "dir:~/faces/me@recipes.yml": ("rig", None, "dir:~/faces/me", "recipes.yml", "dir:~/faces/me@recipes.yml"),
    "dir:/a@b@rig": ("rig", None, "dir:/a@b", "rig", "dir:/a@b@rig"),
    "bank.npz": ("file", "bank.npz", None, None, "bank.npz"),
    "/abs/banks/x.npz": ("file", "/abs/banks/x.npz", None, None, "/abs/banks/x.npz"),
    "~/x@y.npz": ("file", "~/x@y.npz", None, None, "~/x@y.npz"),
    "dir:looks/like.npz": ("file", "dir:looks/like.npz", None, None, "dir:looks/like.npz"),  # as load_bank always did
    # avatar files: a bare path is the rig, its recipes one entry per morph target
    "avatar.glb": ("rig", None, "avatar.glb", "rig", "avatar.glb"),
    "me/avatar.vrm@rig": ("rig", None, "me/avatar.vrm", "rig", "me/avatar.vrm"),
    "~/x/Face.GLTF@": ("rig", None, "~/x/Face.GLTF", "rig", "~/x/Face.GLTF"),
    "a.glb@default": ("rig", None, "a.glb", "default", "a.glb@default"),
    "a.glb@mine.yaml": ("rig", None, "a.glb", "mine.yaml", "a.glb@mine.yaml"),
    "/u@home/a.vrm": ("rig", None, "/u@home/a.vrm", "rig", "/u@home/a.vrm@rig"),  # '@' in the path
    "/u@home/a.vrm@rig": ("rig", None, "/u@home/a.vrm", "rig", "/u@home/a.vrm@rig"),
    "C:/faces/a.glb": ("rig", None, "C:/faces/a.glb", "rig", "C:/faces/a.glb"),
    "ict:x.glb": ("rig", None, "ict:x.glb", "default", "ict:x.glb"),  # a kind's prefix wins over the suffix
    "a.glb.npz": ("file", "a.glb.npz", None, None, "a.glb.npz"),
}


@pytest.mark.parametrize("text", list(FORMS))
def test_parse_and_str_round_trip(text):
    kind, path, rig, recipes, canonical = FORMS[text]
    spec = BankSpec.parse(text)
    assert (spec.kind, spec.path, spec.rig, spec.recipes) == (kind, path, rig, recipes)
    assert str(spec) == canonical
    assert BankSpec.parse(str(spec)) == spec
    assert BankSpec.parse(canonical) == spec
    assert BankSpec.parse(spec) is spec
    assert hash(BankSpec.parse(text)) == hash(spec)  # frozen: usable as a cache key


def test_a_rig_path_with_at_signs_round_trips_when_default_recipes_are_written_out():
    spec = BankSpec("rig", rig="dir:/faces@2024/me")
    assert spec.recipes == "rig"
    assert str(spec) == "dir:/faces@2024/me@rig"
    assert BankSpec.parse(str(spec)) == spec


def test_parse_takes_paths():
    assert BankSpec.parse(Path("banks") / "x.npz") == BankSpec("file", path=os.path.join("banks", "x.npz"))


def test_the_constructor_fills_default_recipes_and_checks_fields():
    assert BankSpec("rig", rig="dir:x").recipes == "rig"
    assert BankSpec("rig", rig="ict:x").recipes == "default" == BankSpec("rig", rig="default").recipes
    with pytest.raises(ConfigError, match="expected 'file' or 'rig'"):
        BankSpec("yaml", path="x.yaml")
    with pytest.raises(ConfigError, match=r"bank file 'x\.bin': expected a path ending in \.npz"):
        BankSpec("file", path="x.bin")
    with pytest.raises(ConfigError, match=r"bank rig 'ict:': expected default, ict, ict:PATH, dir:PATH or an avatar "
                                          r"file \(\.glb, \.gltf, \.vrm\)$"):
        BankSpec("rig", rig="ict:")
    assert BankSpec("rig", rig="x.vrm").recipes == "rig"


def test_default_recipes():
    assert default_recipes("dir:x") == "rig"
    assert default_recipes("default") == "default" == default_recipes("ict:x")
    assert default_recipes("a.glb") == "rig" == default_recipes("/b/A.VRM") == default_recipes("c.gltf")
    assert default_recipes("ict:a.glb") == "default"


@pytest.mark.parametrize("bad", ["nosuchbank", "", "ict:", "dir:", "default:x", "mesh:foo", "x.npz@rig",
                                 "ICT:/x", " default", "bank.NPZ", 3, None, ".glb", "dir/.vrm", "x.glb2", "x.obj"])
def test_bad_specs_give_one_config_error_line(bad):
    with pytest.raises(ConfigError) as e:
        BankSpec.parse(bad)
    msg = str(e.value)
    assert "\n" not in msg
    assert msg.startswith(f"bank {bad!r}: expected a .npz bank file, default")
    assert "ict:PATH" in msg
    assert "dir:PATH" in msg
    assert msg.endswith("or an avatar file (.glb, .gltf, .vrm)[@rig]")


def test_resolved_against_a_base_folder(tmp_path):
    base = str(tmp_path / "cfg")
    r = lambda text: str(BankSpec.parse(text).resolved(base))  # noqa: E731
    assert r("bank.npz") == os.path.join(base, "bank.npz")
    assert r("../banks/x.npz") == os.path.join(str(tmp_path), "banks", "x.npz")
    assert r("/abs/x.npz") == "/abs/x.npz"
    assert r("~/x.npz") == os.path.join(HOME, "x.npz")
    assert r("default") == "default"
    assert r("default@rig") == "default@rig"
    assert r("default@mine.yaml") == f"default@{os.path.join(base, 'mine.yaml')}"
    assert r("ict:ict") == f"ict:{os.path.join(base, 'ict')}"
    assert r("ict:~/ict@rig") == f"ict:{os.path.join(HOME, 'ict')}@rig"
    assert r("dir:face") == f"dir:{os.path.join(base, 'face')}"
    assert r("dir:face@default") == f"dir:{os.path.join(base, 'face')}@default"
    assert r("dir:face@sub/r.yaml") == f"dir:{os.path.join(base, 'face')}@{os.path.join(base, 'sub', 'r.yaml')}"
    assert r("dir:/abs/face@/abs/r.yaml") == "dir:/abs/face@/abs/r.yaml"
    assert r("me.glb") == os.path.join(base, "me.glb")  # an avatar stays a bare path
    assert r("~/me.vrm@r.yaml") == f"{os.path.join(HOME, 'me.vrm')}@{os.path.join(base, 'r.yaml')}"
    assert r("/abs/me.gltf") == "/abs/me.gltf"
    spec = BankSpec.parse("dir:face@r.yaml").resolved(base)
    assert spec.resolved("/elsewhere") == spec  # already absolute: idempotent
    assert spec.rig == f"dir:{os.path.join(base, 'face')}"
    assert spec.recipes == os.path.join(base, "r.yaml")


def test_resolved_makes_a_relative_base_absolute(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert BankSpec.parse("x.npz").resolved("cfg").path == os.path.join(str(tmp_path), "cfg", "x.npz")


def test_files():
    assert BankSpec.parse("banks/x.npz").files() == ["banks/x.npz"]
    assert BankSpec.parse("default").files() == [] == BankSpec.parse("default@rig").files()
    assert BankSpec.parse("default@r.yaml").files() == ["r.yaml"]
    assert BankSpec.parse("ict:/ict@rig").files() == [] == BankSpec.parse("dir:/face").files()
    assert BankSpec.parse("dir:/face@/r/x.yaml").files() == ["/r/x.yaml"]
    assert BankSpec.parse("dir:face@r.yaml").resolved("/b").files() == ["/b/r.yaml"]
    assert BankSpec.parse("me.glb").files() == []  # a built bank is keyed by the rig's content, like ict: and dir:


# ----- loading ------------------------------------------------------------------------------------------


def test_load_of_default_equals_load_bank_default():
    a = BankSpec.parse("default").load()
    b = load_bank("default")
    assert a is b  # one build, shared by the in-memory cache
    assert a.labels == b.labels
    assert np.array_equal(a.disp, b.disp)


def test_load_bank_takes_a_spec_a_string_or_a_path(tmp_path, monkeypatch):
    monkeypatch.setenv("FAPSTREAM_CACHE", str(tmp_path / "cache"))
    sources._built_bank.cache_clear()
    try:
        bank = load_bank(BankSpec.parse(f"dir:{TINY}"))
        assert load_bank(f"dir:{TINY}") is bank
        assert load_bank(f"dir:{TINY}@rig") is bank
        f = tmp_path / "tiny.npz"
        bank.save(f)
        for spec in (f, str(f), BankSpec.parse(str(f))):
            assert load_bank(spec).labels == bank.labels
    finally:
        sources._built_bank.cache_clear()


def test_load_bank_errors_are_unchanged(tmp_path):
    with pytest.raises(BankError, match=r"nope\.npz: no such bank file"):
        load_bank(tmp_path / "nope.npz")
    with pytest.raises(BankError, match=r"nope\.npz: no such bank file"):
        BankSpec.parse(str(tmp_path / "nope.npz")).load()
    with pytest.raises(ConfigError, match=r"^bank 'nosuchbank': expected a \.npz bank file"):
        load_bank("nosuchbank")
    with pytest.raises(ConfigError, match=r"recipes .*nothere\.yaml.*: no such file"):
        load_bank(f"dir:{TINY}@{tmp_path / 'nothere.yaml'}")


def test_load_rig_uses_rig_sources(monkeypatch):
    assert set(RIG_SOURCES) == {"default", "ict", "dir", "avatar"}
    seen = []
    monkeypatch.setitem(RIG_SOURCES, "ict", lambda path: seen.append(path) or "a rig")
    assert load_rig("ict:/some/where") == "a rig"
    assert seen == ["/some/where"]
    assert load_rig(f"dir:{TINY}").name == "tinyrig"
    for bad in ("ict:", "dir:", "nosuch", "default:x", "", "x.npz", ".glb"):
        with pytest.raises(ConfigError, match=rf"^rig {bad!r}: expected default, ict, ict:PATH, dir:PATH or an avatar "
                                              r"file \(\.glb, \.gltf, \.vrm\)$"):
            load_rig(bad)
    monkeypatch.setitem(RIG_SOURCES, "avatar", lambda path: seen.append(path) or "an avatar")
    assert load_rig("some/where/Me.VRM") == "an avatar"
    assert load_rig("/u@home/a.glb") == "an avatar"
    assert seen[1:] == ["some/where/Me.VRM", "/u@home/a.glb"]


def test_an_avatar_file_is_a_rig_and_its_bank_needs_fps(tmp_path, monkeypatch):
    from avatars import write_cube

    monkeypatch.setenv("FAPSTREAM_CACHE", str(tmp_path / "cache"))
    cube = write_cube(tmp_path / "cube.glb")
    with pytest.raises(BankError, match="nothing face-like to place the MPEG-4 feature points on"):
        load_rig(str(cube))  # its FPs are looked for when it loads
    with pytest.raises(BankError, match="nothing face-like"):
        load_bank(str(cube))
    with pytest.raises(BankError, match=r"nothere\.vrm: no such avatar file"):
        load_rig(str(tmp_path / "nothere.vrm"))
