"""The layout shows the architecture: each sub-package imports only what its docstring allows, no module
imports another module's underscore names, and the golden-image code imports one way only."""

import ast
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parent.parent / "fapstream"

# what each part may import (besides itself); the sub-packages' docstrings say the same in words
ALLOWED = {
    "errors": set(),
    "util": {"errors"},
    "imagecmp": set(),
    "mpeg4": {"errors", "util"},
    "face": {"errors", "util", "mpeg4"},
    "head": {"errors", "util", "mpeg4", "face"},
    "arkit": {"errors", "util"},
    "importers": {"errors", "util", "mpeg4", "face", "arkit"},
    "bank": {"errors", "util", "mpeg4", "face", "head", "importers", "render", "arkit", "track"},
    "solvers": {"errors", "util", "mpeg4", "face", "bank"},
    "render": {"errors", "util"},
    "gltf": {"errors", "util", "mpeg4", "face", "bank", "render", "arkit", "importers"},  # importers: an avatar's file
    "pipeline": {"errors", "util", "imagecmp", "mpeg4", "face", "head", "importers", "bank", "solvers", "render",
                 "gltf", "speech", "arkit", "track"},  # speech, track: pipeline/speech.py, track.py play what they make
    "speech": {"errors", "util", "mpeg4"},
    "track": {"errors", "util", "mpeg4", "face"},
    "live": {"errors", "util", "mpeg4", "face", "bank", "solvers", "gltf", "pipeline", "arkit"},
    "api": {"errors", "util", "mpeg4", "bank", "solvers", "render", "pipeline"},
    "testing": {"errors", "util", "imagecmp", "pipeline", "render"},
    "pytest_plugin": {"testing"},
    "cli": {"errors", "util", "mpeg4", "bank", "solvers", "render", "gltf", "pipeline", "live", "speech", "arkit",
            "track"},
    "__main__": {"cli"},
    "__init__": {"util"},  # util.lazy: the public names, loaded on first use
}


def _modules():
    for path in sorted(PKG.rglob("*.py")):
        rel = path.relative_to(PKG.parent).with_suffix("")
        parts = list(rel.parts)
        is_pkg = parts[-1] == "__init__"
        name = ".".join(parts[:-1] if is_pkg else parts)
        yield path, name, name if is_pkg else name.rsplit(".", 1)[0]


def _imports(path, package):
    """(imported module, names) of every fapstream import in a file, relative imports resolved."""
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if target == "fapstream" or target.startswith("fapstream."):
                yield target, [a.name for a in node.names]
        elif isinstance(node, ast.Import):
            for a in node.names:
                if a.name.startswith("fapstream"):
                    yield a.name, []


def _part(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "__init__"


def _target_parts(target: str, names: list[str]) -> set[str]:
    if target == "fapstream":  # from fapstream import X, or from .. import __version__
        return {n if (PKG / n).exists() or (PKG / f"{n}.py").exists() else "__init__" for n in names}
    return {_part(target)}


MODULES = list(_modules())


@pytest.mark.parametrize("path, module, package", MODULES, ids=[m for _, m, _ in MODULES])
def test_imports_follow_the_layers(path, module, package):
    own = _part(module)
    bad = []
    for target, names in _imports(path, package):
        for part in _target_parts(target, names) - {own, "__init__"}:
            if part not in ALLOWED[own]:
                bad.append(f"{target} ({part})")
    assert not bad, f"{module} may import {sorted(ALLOWED[own])}, imports {bad}"


@pytest.mark.parametrize("path, module, package", MODULES, ids=[m for _, m, _ in MODULES])
def test_no_module_imports_another_modules_private_names(path, module, package):
    private = [(t, n) for t, names in _imports(path, package) for n in names
               if n.startswith("_") and not n.startswith("__")]
    assert not private, f"{module} imports private names {private}"


def test_every_sub_package_says_what_it_holds_and_may_import():
    for init in sorted(PKG.glob("*/__init__.py")):
        doc = ast.get_docstring(ast.parse(init.read_text(encoding="utf-8"))) or ""
        assert "May import" in doc or "may import" in doc, \
            f"{init.parent.name}/__init__.py: no import rule in its docstring"


def test_image_comparison_imports_nothing_of_fapstream_and_goldens_do_not_import_testing():
    assert not list(_imports(PKG / "imagecmp.py", "fapstream"))
    goldens = {t for t, _ in _imports(PKG / "pipeline" / "goldens.py", "fapstream.pipeline")}
    assert not any(t.startswith("fapstream.testing") for t in goldens)


def test_no_module_shadows_the_standard_library():
    import sys

    names = {p.stem for p in PKG.rglob("*.py")} | {p.name for p in PKG.iterdir() if p.is_dir()}
    assert not (names & set(sys.stdlib_module_names)), names & set(sys.stdlib_module_names)


def _cli_flags() -> set[str]:
    import argparse

    from fapstream.cli import build_parser, play_parser

    flags, parsers = set(), [build_parser(), play_parser()]
    while parsers:
        for action in parsers.pop()._actions:
            flags.update(s for s in action.option_strings if s.startswith("--"))
            if isinstance(action, argparse._SubParsersAction):
                parsers.extend(action.choices.values())
    return flags


# where a flag is the subject: the option declarations (flags derive from them), and pytest's own flag
FLAG_OWNERS = {"fapstream/pipeline/options.py", "fapstream/testing.py", "fapstream/pytest_plugin.py"}


def test_library_strings_never_name_cli_flags():
    """Messages of the library name options by their keys; only the CLI (and the option table) knows the flags."""
    import re

    flags = _cli_flags()
    assert {"--export-meshes", "--weights-only", "--to", "--update"} <= flags
    found = []
    for path in sorted(PKG.rglob("*.py")):
        rel = path.relative_to(PKG.parent).as_posix()
        if rel.startswith("fapstream/cli/") or rel in FLAG_OWNERS:
            continue
        tree = ast.parse(path.read_text(encoding="utf-8"))
        docstrings = {id(n.body[0].value) for n in ast.walk(tree)
                      if isinstance(n, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef))
                      and n.body and isinstance(n.body[0], ast.Expr) and isinstance(n.body[0].value, ast.Constant)}
        for node in ast.walk(tree):
            if isinstance(node, ast.Constant) and isinstance(node.value, str) and id(node) not in docstrings:
                found += [f"{rel}:{node.lineno}: {m}" for m in re.findall(r"--[a-z][a-z0-9-]*", node.value)
                          if m in flags]
    assert not found
