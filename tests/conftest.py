"""Shared test fixtures: where the reference material is, the golden-image update switch, and ``fapplay`` run
in this process."""

from __future__ import annotations

import io
import logging
import os
import sys
from contextlib import redirect_stderr, redirect_stdout
from pathlib import Path
from typing import NamedTuple

import pytest

# the suite (and the few CLIs it runs in subprocesses) solves with the compiled kernels, compiling them once if the
# cache is cold; tests/test_kernels.py covers the numpy path and the dispatch, which give the same numbers
os.environ.setdefault("FAPSTREAM_KERNELS", "compiled")

ROOT = Path(__file__).resolve().parent.parent
SHARED = Path(os.environ.get("FAPSTREAM_SHARED", ROOT.parent / "shared"))


def pytest_addoption(parser):
    parser.addoption("--update-goldens", action="store_true", default=False,
                     help="rewrite golden images from the current renders instead of comparing")


@pytest.fixture(scope="session")
def update_goldens(request) -> bool:
    """True when the run was asked to rewrite golden images."""
    return bool(request.config.getoption("--update-goldens"))


@pytest.fixture(scope="session")
def shared_dir() -> Path:
    """The ../shared reference folder; tests that need it skip where it is absent."""
    if not SHARED.is_dir():
        pytest.skip(f"reference folder {SHARED} is absent")
    return SHARED


@pytest.fixture(scope="session")
def take(shared_dir) -> Path:
    """The real Live Link Face take (ARKit-52 weights, 4,030 rows at 30 fps)."""
    path = shared_dir / "capture" / "alex_rom_3.csv"
    if not path.is_file():
        pytest.skip(f"{path} is absent")
    return path


@pytest.fixture(scope="session")
def corpus_dir(shared_dir) -> Path:
    """The real-world .fap corpus."""
    d = shared_dir / "fap-corpus"
    if not d.is_dir():
        pytest.skip("fap-corpus is absent")
    return d


@pytest.fixture(scope="session")
def ict_dir(shared_dir) -> Path:
    """The ICT-FaceKit files."""
    d = shared_dir / "facebanks" / "ict-facekit"
    if not (d / "generic_neutral_mesh.obj").is_file():
        pytest.skip("ICT-FaceKit files are absent")
    return d


@pytest.fixture(scope="module", autouse=True)
def _close_the_shared_browser():
    """Close tests/browser.py's Chromium after each module that used it: Playwright's sync API keeps an event
    loop running in this thread, and later tests call asyncio.run."""
    yield
    browser = sys.modules.get("browser")
    if browser is not None:
        browser.close_browser()


class CliRun(NamedTuple):
    """What one ``fapplay`` run gave: ``code, out, err = fapplay(...)``."""

    code: int
    out: str
    err: str


def run_fapplay(*args, cwd: str | os.PathLike | None = None) -> CliRun:
    """``fapplay ARGS`` in this process: ``fapstream.cli.main`` with stdout and stderr captured, run in ``cwd``
    when given. The working folder and the ``fapstream`` logger (which main() points at its stderr) are restored
    afterwards, so one run leaves nothing behind for the next test."""
    from fapstream.cli import main

    logger = logging.getLogger("fapstream")
    handlers, level, propagate = logger.handlers[:], logger.level, logger.propagate
    here = os.getcwd()
    out, err = io.StringIO(), io.StringIO()
    try:
        if cwd is not None:
            os.chdir(cwd)
        with redirect_stdout(out), redirect_stderr(err):
            code = main([os.fspath(a) if isinstance(a, os.PathLike) else str(a) for a in args])
    finally:
        os.chdir(here)
        logger.handlers[:] = handlers
        logger.setLevel(level)
        logger.propagate = propagate
    return CliRun(code, out.getvalue(), err.getvalue())


@pytest.fixture
def fapplay():
    """``fapplay(*args, cwd=None) -> CliRun(code, out, err)``: the command line in this process (arguments may
    be paths). What needs a process of its own (``python -m fapstream``, signals, environment read at import,
    resource limits on hostile input) runs in a subprocess, and says why where it does."""
    return run_fapplay


@pytest.fixture(autouse=True)
def _fapstream_logger_restored():
    """Undo what a direct ``main([...])`` call does to the ``fapstream`` logger (its handler holds the stderr of
    the test that made it)."""
    logger = logging.getLogger("fapstream")
    handlers, level, propagate = logger.handlers[:], logger.level, logger.propagate
    yield
    logger.handlers[:] = handlers
    logger.setLevel(level)
    logger.propagate = propagate


# banks shared by the whole session (building one costs more than most tests): tests must not modify them


@pytest.fixture(scope="session")
def default_bank():
    """The built-in head's key-expression bank (``load_bank("default")``)."""
    from fapstream.bank.sources import load_bank

    return load_bank("default")


@pytest.fixture(scope="session")
def toyrig():
    """The toy face of tests/toyface.py: a small rig with known FP motion."""
    from toyface import toy_rig

    return toy_rig()


@pytest.fixture(scope="session")
def keybank(toyrig):
    """The toy face's key-expression bank."""
    from fapstream.bank.bank import build_bank

    return build_bank(toyrig, "default")


@pytest.fixture(scope="session")
def rigbank(toyrig):
    """The toy face's rig bank (its action units as entries)."""
    from fapstream.bank.bank import build_bank

    return build_bank(toyrig, "rig")
