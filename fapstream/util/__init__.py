"""Small utilities every layer uses: atomic output (:mod:`.atomic`), the disk cache (:mod:`.cache`), YAML
with line tracking (:mod:`.yamlio`), JSON and hashing helpers (:mod:`.jsonio`), terminal progress
(:mod:`.progress`), one-line message text (:mod:`.text`), number and range checks (:mod:`.checks`), optional
dependencies (:mod:`.optional`), SIGTERM and orphaned-worker handling (:mod:`.signals`), point-in-polygon and
vertex normals (:mod:`.geometry`).

May import: :mod:`fapstream.errors` only.
"""
