"""The public Python API: the README's examples run as they are, play and solve behave as the command line does."""

import re
from pathlib import Path

import numpy as np
import pytest

import fapstream
from fapstream.errors import ConfigError, FapFormatError

ROOT = Path(__file__).resolve().parent.parent
SMILE = str(ROOT / "samples" / "smile.fap")


def _readme_examples() -> list[str]:
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    section = text.split("## Python API", 1)[1].split("\n## ", 1)[0]
    return re.findall(r"```python\n(.*?)```", section, re.S)


EXAMPLES = _readme_examples()


def test_the_readme_has_python_examples():
    assert len(EXAMPLES) >= 3


@pytest.mark.slow
@pytest.mark.parametrize("index", range(len(EXAMPLES)))
def test_readme_example_runs(index, tmp_path, monkeypatch, capsys):
    (tmp_path / "samples").symlink_to(ROOT / "samples")
    monkeypatch.chdir(tmp_path)
    exec(compile(EXAMPLES[index], f"README.md Python example {index + 1}", "exec"), {"__name__": "readme"})
    out = capsys.readouterr().out
    assert out.strip(), "an example prints what it did"
    written = {p.name for p in tmp_path.iterdir()} - {"samples"}
    if index == 0:
        assert "smile_frame.png" in written
    if index == 2:
        assert {"half_turn.fap", "half_turn.gif"} <= written


def test_import_is_lazy_and_names_resolve():
    assert fapstream.__version__
    assert fapstream.__version__ != "0+unknown"
    for name in fapstream.__all__:
        assert getattr(fapstream, name) is not None
    with pytest.raises(AttributeError):
        fapstream.no_such_name  # noqa: B018


def test_no_submodule_shadows_an_exported_name():
    """Importing a sub-package sets it as an attribute of fapstream: none may be named like an API name."""
    import importlib
    import pkgutil

    packages = {m.name for m in pkgutil.iter_modules(fapstream.__path__)}
    assert not packages & set(fapstream.__all__)
    for name in ("solvers", "pipeline", "render"):
        importlib.import_module(f"fapstream.{name}")
    assert fapstream.solve is fapstream.api.solve
    assert fapstream.play is fapstream.api.play


def test_version_comes_from_the_package_metadata():
    from importlib import metadata

    assert fapstream.__version__ == metadata.version("fapstream")


def test_play_writes_one_frame(tmp_path):
    out = tmp_path / "x.png"
    res = fapstream.play(SMILE, out, size="320x240", frames="10:11")
    from PIL import Image

    assert Image.open(out).size == (320, 240)
    assert res.frames == 1
    assert res.manifest["frame_range"] == [10, 11]


def test_play_errors_are_exceptions_with_the_cli_message(tmp_path):
    with pytest.raises(ConfigError, match=r"size: expected WxH with multiples of 16, got 321x240"):
        fapstream.play(SMILE, tmp_path / "x.png", size="321x240")
    with pytest.raises(ConfigError, match=r"unknown option 'sizee'"):
        fapstream.play(SMILE, tmp_path / "x.png", sizee="320x240")
    bad = tmp_path / "bad.fap"
    bad.write_text("2.1 bad 25 1\n1 0\n")
    with pytest.raises(FapFormatError, match=r"bad.fap:2"):
        fapstream.play(bad, tmp_path / "y.png")
    assert not (tmp_path / "x.png").exists()
    assert not (tmp_path / "y.png").exists()


def test_play_without_output_needs_meshes(tmp_path):
    with pytest.raises(ConfigError, match="nothing to write"):
        fapstream.play(SMILE)
    res = fapstream.play(SMILE, export_meshes=str(tmp_path / "m.npz"), frames="0:5")
    assert res.output is None
    assert np.load(tmp_path / "m.npz")["positions"].shape[0] == 5


@pytest.mark.slow
def test_solve_matches_exported_meshes(tmp_path, fapplay):
    """75 frames whose positions are the --export-meshes numbers (head and eye pose included)."""
    frames = list(fapstream.solve(SMILE))
    assert len(frames) == 75
    assert [f.number for f in frames] == list(range(75))
    assert frames[25].time == pytest.approx(1.0)
    meshes = tmp_path / "smile.npz"
    code, _, err = fapplay(SMILE, "--no-video", "--export-meshes", str(meshes))
    assert code == 0, err
    exported = np.load(meshes)["positions"]
    ours = np.stack([f.positions for f in frames])
    size = float(np.ptp(exported[0], axis=0).max())
    assert ours.shape == exported.shape
    assert np.abs(ours - exported).max() <= 1e-4 * size


def test_solve_streams_and_follows_the_options():
    bank = fapstream.load_bank("default")
    it = fapstream.solve(SMILE, bank=bank, frames="10:14", solver="nnls")
    first = next(it)
    assert first.number == 10
    assert first.weights.shape[1] == bank.K
    assert first.labels == tuple(bank.labels)
    assert first.positions.shape == (bank.V, 3)
    assert len(list(it)) == 3
    with pytest.raises(ConfigError, match="solver"):
        fapstream.solve(SMILE, solver="nope")


def test_solver_positions_include_the_pose():
    """Solver.positions and the player's frame mesh are one function: a head turn turns the solver's mesh too."""
    from fapstream.bank.posed import frame_positions
    from fapstream.mpeg4.fapfile import FapFrame
    from fapstream.mpeg4.motion import FapToMotion
    from fapstream.solvers.base import make_solver

    bank = fapstream.load_bank("default")
    solver = make_solver("nnls", bank)
    frame = FapFrame.from_values(0, {49: 20000.0, 4: 100.0})  # head yaw 0.2 rad, lower lip down
    t = FapToMotion(bank.fp_ids, bank.fapu)(frame)
    sol = solver.solve(t)
    pos = solver.positions(sol)
    unposed = frame_positions(solver.bank, sol.weights)
    assert not np.allclose(pos, unposed)
    assert np.allclose(pos, frame_positions(solver.bank, sol.weights, t.head, t.eyes, t.thrust, dtype=np.float64))
