"""Smooth vertex normals for a fixed topology, recomputed every frame from the vertex positions.

The renderer's float32 normals are :class:`fapstream.util.geometry.VertexNormals`, written once there so that
the built-in head's muscle model (which may not import the renderer) uses the same code.
"""

from __future__ import annotations

from ..util.geometry import WEIGHTINGS, VertexNormals

__all__ = ["WEIGHTINGS", "VertexNormals"]
