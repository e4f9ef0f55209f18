"""Small utilities every layer uses: atomic output (:mod:`.atomic`), the disk cache (:mod:`.cache`), YAML
with line tracking (:mod:`.yamlio`), JSON and hashing helpers (:mod:`.jsonio`), terminal progress
(:mod:`.progress`).

May import: :mod:`fapstream.errors` only.
"""
