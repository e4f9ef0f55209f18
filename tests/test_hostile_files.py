"""Hostile files other than .fap and YAML: encoder mesh archives and golden folders give one line naming the
file and member; archives are checked before anything is decompressed."""

import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from fapstream.cli import main
from fapstream.errors import FapstreamError
from fapstream.util.npzio import Npz

ROOT = Path(__file__).resolve().parent.parent
SMILE = str(ROOT / "samples" / "smile.fap")


@pytest.fixture(scope="module")
def V(default_bank):
    return default_bank.V


def _encode(tmp_path, capsys, **arrays):
    src = tmp_path / "m.npz"
    np.savez(src, **arrays)
    code = main(["encode", str(src), "-o", str(tmp_path / "a.fap"), "-q"])
    return code, capsys.readouterr().err.strip().splitlines()


@pytest.mark.parametrize("case, expect", [
    ("fps0", "member 'fps': expected a frame rate"),
    ("fpsnan", "member 'fps': expected a frame rate"),
    ("fpsinf", "member 'fps': expected a frame rate"),
    ("fpstext", "member 'fps': is <U3; expected float"),
    ("fpsarray", "member 'fps': has shape (2,); expected ()"),
    ("nan", "member 'positions': frame 0 holds NaN"),
    ("text", "member 'positions': is <U1; expected float"),
])
def test_bad_encoder_archives_give_one_line(tmp_path, capsys, V, case, expect):
    pos = np.zeros((2, V, 3), np.float32)
    arrays = {"positions": pos}
    if case.startswith("fps"):
        arrays["fps"] = {"fps0": 0.0, "fpsnan": np.nan, "fpsinf": np.inf, "fpstext": np.array("abc"),
                         "fpsarray": np.array([25.0, 30.0])}[case]
    elif case == "nan":
        arrays["positions"] = np.full((2, V, 3), np.nan, np.float32)
    elif case == "text":
        arrays["positions"] = np.full((2, V, 3), "x")
    code, err = _encode(tmp_path, capsys, **arrays)
    assert code == 2, err
    assert len(err) == 1, err
    assert "m.npz" in err[0], err
    assert expect in err[0], err
    assert not (tmp_path / "a.fap").exists()


def test_object_arrays_and_text_files_named_npz(tmp_path, capsys, V):
    np.savez(tmp_path / "o.npz", positions=np.array([object()] * 3, dtype=object))
    assert main(["encode", str(tmp_path / "o.npz"), "-o", str(tmp_path / "a.fap"), "-q"]) == 2
    assert "holds Python objects" in capsys.readouterr().err
    (tmp_path / "t.npz").write_text("just some text\n")
    assert main(["encode", str(tmp_path / "t.npz"), "-o", str(tmp_path / "a.fap"), "-q"]) == 2
    err = capsys.readouterr().err
    assert "t.npz: not a readable .npz" in err
    assert "pickled" not in err


def _bomb(path: Path, name: str, shape: tuple, dtype="<f4") -> None:
    """A small archive whose member declares (and deflates to) a huge array of zeros."""
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as z:
        with z.open(f"{name}.npy", "w", force_zip64=True) as fh:
            np.lib.format.write_array_header_2_0(fh, {"descr": dtype, "fortran_order": False, "shape": shape})
            block = bytes(1 << 20)
            left = int(np.prod(shape)) * np.dtype(dtype).itemsize
            while left > 0:
                fh.write(block[: min(left, len(block))])
                left -= len(block)


@pytest.mark.slow
def test_a_zip_bomb_and_a_huge_declared_shape_are_refused_before_decompressing(tmp_path):
    bomb = tmp_path / "bomb.npz"
    _bomb(bomb, "disp", (180, 1_000_000, 3))  # 2 GiB of zeros in a few MB
    assert bomb.stat().st_size < 20 << 20
    code = ("import resource, sys\n"
            "resource.setrlimit(resource.RLIMIT_AS, (2 << 30, 2 << 30))\n"
            "from fapstream.util.npzio import Npz\n"
            "try:\n"
            f"    Npz({str(bomb)!r}, 'bank')\n"
            "except Exception as e:\n"
            "    print(type(e).__name__, e)\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
    assert r.stdout.startswith("FapstreamError"), r.stdout + r.stderr
    assert "member 'disp': declares 2060 MiB" in r.stdout, r.stdout + r.stderr
    liar = tmp_path / "liar.npz"
    with zipfile.ZipFile(liar, "w") as z:
        with z.open("disp.npy", "w") as fh:
            np.lib.format.write_array_header_1_0(fh, {"descr": "<f4", "fortran_order": False,
                                                      "shape": (10**7, 10**7, 3)})
    with pytest.raises(FapstreamError, match=r"liar\.npz: member 'disp': declares"):
        Npz(liar, "bank")


def test_fapplay_check_with_a_corrupt_golden_or_a_golden_path_that_is_a_file(tmp_path, capsys):
    gdir = tmp_path / "g"
    args = ["check", SMILE, "--golden", str(gdir), "--size", "160x128", "--frames", "0", "-q"]
    assert main(args + ["--update"]) == 0
    (gdir / "frame_0000.png").write_bytes(b"not a png at all")
    capsys.readouterr()
    assert main(args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert "frame_0000.png: not a readable golden PNG" in err[0], err
    f = tmp_path / "file"
    f.write_text("x")
    assert main(["check", SMILE, "--golden", str(f), "--update", "-q"]) == 2
    assert "file: is a file; expected a folder of golden frames" in capsys.readouterr().err


@pytest.fixture(scope="module")
def tiny_bank_arrays(tmp_path_factory):
    from fapstream.bank.bank import build_bank
    from fapstream.bank.sources import load_rig

    path = tmp_path_factory.mktemp("bank") / "tiny.npz"
    build_bank(load_rig(f"dir:{ROOT / 'tests' / 'data' / 'tinyrig'}"), "rig").save(path)
    with np.load(path) as z:
        return {k: z[k] for k in z.files}


@pytest.mark.parametrize("case, expect", [
    ("object", "member 'disp': holds Python objects"),
    ("no-json", "no member 'json'; not a bank file"),
    ("no-faces", "no member 'faces'; not a bank file"),
    ("version-abc", "member 'format_version': is <U3; expected integer"),
    ("json-bad", "member 'json': is not valid JSON"),
    ("json-list", "member 'json': expected a JSON object"),
    ("fapu-3", "member 'fapu': has shape (3,); expected (5)"),
    ("fp-float", "member 'fp_vertex': is float64; expected integer"),
    ("fapu-nan", "member 'fapu': holds NaN or infinite values"),
    ("fapu-zero", "FAPU distances must be finite and positive"),
])
def test_bad_bank_files_give_one_line_naming_the_member(tmp_path, capsys, tiny_bank_arrays, case, expect):
    arrays = dict(tiny_bank_arrays)
    if case == "object":
        arrays["disp"] = np.array([object()], dtype=object)
    elif case.startswith("no-"):
        del arrays[case[3:]]
    elif case == "version-abc":
        arrays["format_version"] = np.array("abc")
    elif case == "json-bad":
        arrays["json"] = np.array("{not json")
    elif case == "json-list":
        arrays["json"] = np.array("[1, 2]")
    elif case == "fapu-3":
        arrays["fapu"] = arrays["fapu"][:3]
    elif case == "fp-float":
        arrays["fp_vertex"] = arrays["fp_vertex"].astype(float)
    elif case == "fapu-nan":
        arrays["fapu"] = np.array([np.nan] * 5)
    elif case == "fapu-zero":
        arrays["fapu"] = np.zeros(5)
    path = tmp_path / "bank.npz"
    np.savez(path, **arrays)
    for argv in (["bank", "info", str(path)], [SMILE, "-o", str(tmp_path / "c.mp4"), "--bank", str(path), "-q"]):
        assert main(argv) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1, err
        assert "bank.npz" in err[0], err
        assert expect in err[0], err
    assert not (tmp_path / "c.mp4").exists()
