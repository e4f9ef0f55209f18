#!/usr/bin/env python
"""Write the documents derived from the play-option declarations (fapstream/pipeline/options.py):
configs/default.yaml and the key table in README.md (between its ``options:begin``/``options:end`` markers).
tests/test_options.py fails when either is out of date."""

from __future__ import annotations

import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from fapstream.pipeline.options import default_yaml, key_table_markdown  # noqa: E402

BEGIN, END = "<!-- options:begin (scripts/make_option_docs.py) -->", "<!-- options:end -->"


def readme_with_table(text: str) -> str:
    """README text with the key table between the markers replaced by the current one."""
    block = f"{BEGIN}\n{key_table_markdown()}\n{END}"
    pattern = re.compile(re.escape(BEGIN) + ".*?" + re.escape(END), re.S)
    if not pattern.search(text):
        raise SystemExit(f"README.md has no {BEGIN} ... {END} block")
    return pattern.sub(lambda m: block, text)


def main() -> None:
    """Rewrite both files."""
    (ROOT / "configs" / "default.yaml").write_text(default_yaml(), encoding="utf-8")
    readme = ROOT / "README.md"
    readme.write_text(readme_with_table(readme.read_text(encoding="utf-8")), encoding="utf-8")
    print("wrote configs/default.yaml and the README key table")


if __name__ == "__main__":
    main()
