"""Resource limits for tests of runaway input: a child process under an address-space and a CPU-time limit,
so a blow-up fails the test (with the project's error expected instead) rather than swapping or hanging."""

from __future__ import annotations

import resource
import subprocess
import sys
import textwrap

ADDRESS_SPACE = 2 << 30  # 2 GiB, what the "bounded memory" cases must fit in


def limiter(cpu_seconds: int, address_space: int = ADDRESS_SPACE):
    """A ``preexec_fn`` setting the limits in the child (soft CPU below hard: SIGXCPU, a visible signal, first)."""
    def apply():
        resource.setrlimit(resource.RLIMIT_AS, (address_space, address_space))
        resource.setrlimit(resource.RLIMIT_CPU, (cpu_seconds, cpu_seconds + 1))
    return apply


def run_limited(code: str, *args: str, cpu_seconds: int = 20) -> subprocess.CompletedProcess:
    """Run Python ``code`` in a limited child; fail the test if the limits killed it."""
    proc = subprocess.run([sys.executable, "-c", textwrap.dedent(code), *args], preexec_fn=limiter(cpu_seconds),
                          capture_output=True, text=True)
    assert proc.returncode >= 0, f"killed by signal {-proc.returncode}: {proc.stderr[-2000:]}"
    return proc
