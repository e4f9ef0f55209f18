"""Runs the input fuzz (tests/fuzz_inputs.py) in a child process under a 2 GiB address-space limit: only the
project's own errors come out, and nothing a small input asks for can exhaust memory."""

import os
import resource
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
LIMIT = 2 << 30


def _limit():
    resource.setrlimit(resource.RLIMIT_AS, (LIMIT, LIMIT))


@pytest.mark.slow
def test_fuzzed_inputs_only_raise_the_projects_errors_under_a_memory_limit():
    env = {**os.environ, "FAPSTREAM_FUZZ_EXAMPLES": os.environ.get("FAPSTREAM_FUZZ_EXAMPLES", "60")}
    r = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-x",
                        str(ROOT / "tests" / "fuzz_inputs.py")], cwd=ROOT, env=env, capture_output=True, text=True,
                       preexec_fn=_limit, timeout=1800)
    tail = "\n".join((r.stdout + r.stderr).strip().splitlines()[-40:])
    assert r.returncode == 0, tail
    assert " passed" in tail, tail
    assert "failed" not in tail, tail
