#!/usr/bin/env python
"""Regenerate the golden images: runs the golden tests (tests/test_golden*.py) with ``--update-goldens``.

    python scripts/update_goldens.py            # all golden tests
    python scripts/update_goldens.py -k torus   # extra arguments go to pytest

Same as ``pytest --update-goldens tests/test_golden*.py``. Look at the rewritten PNGs (``git diff --stat``
and an image viewer) before committing them: a golden is only as good as the picture it holds.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def main(argv: list[str]) -> int:
    """Run pytest on the golden tests in update mode and return its exit code."""
    files = sorted(str(p.relative_to(ROOT)) for p in (ROOT / "tests").glob("test_golden*.py"))
    if not files:
        print("no tests/test_golden*.py files found", file=sys.stderr)
        return 1
    cmd = [sys.executable, "-m", "pytest", "-q", "--update-goldens", *files, *argv]
    print(" ".join(cmd), flush=True)
    code = subprocess.call(cmd, cwd=ROOT)
    if code == 0:
        print("goldens rewritten; review them with `git status tests/goldens` before committing")
    return code


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
