"""A pytest plugin for rig and animation authors: assert that your face still renders the same.

Enable it with ``pytest -p fapstream.pytest_plugin`` (or ``pytest_plugins = ["fapstream.pytest_plugin"]``
in your top-level conftest.py). It adds ``--update-goldens`` and the ``fap_golden`` fixture::

    def test_smile_still_renders_the_same(fap_golden):
        fap_golden("anims/smile.fap", "tests/goldens/smile", bank="my_rig.npz", size="320x240",
                   frames=[0, 20, 40])

Run ``pytest --update-goldens`` once to write the goldens (look at them), then plain ``pytest`` to check.
"""

from __future__ import annotations

import pytest


def pytest_addoption(parser):
    """Add --update-goldens (unless the suite's own conftest already has it)."""
    try:
        parser.addoption("--update-goldens", action="store_true", default=False,
                         help="rewrite golden frames from the current renders instead of comparing")
    except ValueError:  # already defined by the suite (fapstream's own tests do): share it
        pass


@pytest.fixture
def fap_golden(request):
    """A function ``(fap, golden_dir, **check options)`` asserting the .fap's frames match their goldens."""
    from .testing import assert_fap_matches_golden

    update = bool(request.config.getoption("--update-goldens"))

    def check(fap, golden_dir, **kwargs):
        """Assert the .fap's frames match the goldens in golden_dir (see assert_fap_matches_golden)."""
        kwargs.setdefault("update", update)
        return assert_fap_matches_golden(fap, golden_dir, **kwargs)

    return check
