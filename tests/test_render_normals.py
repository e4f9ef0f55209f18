"""Vertex normals (smooth, unit length, oriented by the winding, area or angle weighted, float32 for the renderer and
float64 for the head) and the even-odd point-in-polygon test: both in fapstream.util.geometry."""

import numpy as np
import pytest

from fapstream.errors import ConfigError
from fapstream.render.normals import VertexNormals
from fapstream.testing import sphere_mesh, torus_mesh
from fapstream.util.geometry import points_in_polygon, vertex_normals


@pytest.mark.parametrize("weighting", ["area", "angle"])
def test_sphere_normals_match_the_analytic_ones(weighting):
    faces, verts = sphere_mesh(3)
    n = VertexNormals(faces, len(verts), weighting)(verts)
    assert n.shape == verts.shape
    assert n.dtype == np.float32
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-5)
    radial = verts / np.linalg.norm(verts, axis=1, keepdims=True)
    cos = np.einsum("ij,ij->i", n, radial)
    assert cos.min() > 0.999  # outward for counter-clockwise winding, and smooth (no faceting)


def test_torus_normals_point_away_from_the_tube_centre():
    faces, verts = torus_mesh(1.0, 0.4)
    n = VertexNormals(faces, len(verts))(verts)
    ring = verts.copy()
    ring[:, 2] = 0
    ring *= (1.0 / np.linalg.norm(ring, axis=1))[:, None]  # nearest point on the tube's centre circle
    out = verts - ring
    out /= np.linalg.norm(out, axis=1, keepdims=True)
    assert np.einsum("ij,ij->i", n, out).min() > 0.99


def test_reversed_winding_flips_the_normals():
    faces, verts = sphere_mesh(2)
    a = VertexNormals(faces, len(verts))(verts)
    b = VertexNormals(faces[:, ::-1], len(verts))(verts)
    np.testing.assert_allclose(a, -b, atol=1e-6)


def test_normals_follow_deformation():
    faces, verts = sphere_mesh(3)
    vn = VertexNormals(faces, len(verts))
    squashed = verts * np.array([1.0, 0.3, 1.0])
    n = vn(squashed)
    # on an oblate spheroid the normal at (x, y, z) is along (x, y / 0.09, z)
    expect = squashed * np.array([1.0, 1.0 / 0.09, 1.0])
    expect /= np.linalg.norm(expect, axis=1, keepdims=True)
    assert np.einsum("ij,ij->i", n, expect).min() > 0.99


def test_area_weighting_favours_the_big_triangle():
    # vertex 0 is shared by a big triangle facing +z and a small one facing +x
    verts = np.array([[0, 0, 0], [4, 0, 0], [0, 4, 0], [0, 0.1, 0], [0, 0, 0.1]], float)
    faces = np.array([[0, 1, 2], [0, 3, 4]])
    area = VertexNormals(faces, 5, "area")(verts)[0]
    angle = VertexNormals(faces, 5, "angle")(verts)[0]
    assert area[2] > 0.99  # area: the big one wins
    np.testing.assert_allclose(angle, [np.sqrt(0.5), 0, np.sqrt(0.5)], atol=1e-5)  # angle: equal 90° corners


def test_rows_select_and_repeat_vertices():
    faces, verts = sphere_mesh(1)
    full = VertexNormals(faces, len(verts))(verts)
    rows = np.array([5, 0, 5, 3])
    np.testing.assert_array_equal(VertexNormals(faces, len(verts), rows=rows)(verts), full[rows])


def test_unused_and_degenerate_vertices_get_a_finite_normal():
    verts = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [5, 5, 5], [2, 2, 2]], float)
    faces = np.array([[0, 1, 2], [4, 4, 4]])  # vertex 3 unused, vertex 4 only in a degenerate triangle
    n = VertexNormals(faces, 5)(verts)
    assert np.isfinite(n).all()
    np.testing.assert_allclose(n[[0, 3, 4]], [[0, 0, 1]] * 3, atol=1e-6)


def test_out_parameter_is_filled_in_place():
    faces, verts = sphere_mesh(1)
    vn = VertexNormals(faces, len(verts))
    buf = np.zeros((len(verts), 6), np.float32)
    vn(verts, out=buf[:, 3:])
    np.testing.assert_array_equal(buf[:, 3:], vn(verts))


def test_bad_input_is_a_clear_error():
    faces, verts = sphere_mesh(1)
    with pytest.raises(ConfigError, match="weighting"):
        VertexNormals(faces, len(verts), "volume")
    with pytest.raises(ConfigError, match="0..3"):
        VertexNormals(np.array([[0, 1, 4]]), 4)
    with pytest.raises(ConfigError, match=r"positions must be \(42, 3\)"):
        VertexNormals(faces, len(verts))(verts[:10])


def test_float64_normals_for_geometry_match_the_renderers_to_float32_precision():
    faces, verts = sphere_mesh(3)
    n64 = vertex_normals(verts.astype(np.float64), faces)
    assert n64.dtype == np.float64
    assert vertex_normals(verts.astype(np.float32), faces).dtype == np.float32
    np.testing.assert_allclose(n64, VertexNormals(faces, len(verts))(verts), atol=1e-6)
    np.testing.assert_allclose(np.linalg.norm(n64, axis=1), 1.0, atol=1e-12)
    with pytest.raises(ConfigError, match="float32 or float64"):
        VertexNormals(faces, len(verts), dtype=np.int32)


def test_points_in_polygon_by_the_even_odd_rule():
    # a "U": concave, with horizontal edges level with some of the points
    poly = np.array([[0, 0], [3, 0], [3, 3], [2, 3], [2, 1], [1, 1], [1, 3], [0, 3]], float)
    pts = np.array([[0.5, 2], [1.5, 2], [2.5, 2], [1.5, 0.5], [-1, 0.5], [4, 0.5], [-1, 3], [2.5, 1], [0.5, -1]])
    inside = [True, False, True, True, False, False, False, True, False]
    assert points_in_polygon(pts, poly).tolist() == inside
    assert points_in_polygon(pts, poly[::-1]).tolist() == inside  # either orientation
    rng = np.random.default_rng(0)
    q = rng.uniform(-1, 4, (500, 2))
    in_u = ((q > 0) & (q < 3)).all(axis=1) & ~((q[:, 0] > 1) & (q[:, 0] < 2) & (q[:, 1] > 1))
    assert np.array_equal(points_in_polygon(q, poly), in_u)
