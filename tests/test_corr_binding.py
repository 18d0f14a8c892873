"""Tests of umr_pin.correspondence.binding: exact closest point, weights, smooth outward normals."""

import numpy as np
import trimesh

from umr_pin.correspondence.binding import (
    WELD_TOLERANCE,
    bind_to_mesh,
    interpolate,
    point_labels,
    vertex_normals,
    weld_groups,
)
from umr_pin.sampling import sample_surface


def test_points_on_the_surface_bind_to_themselves(rng):
    m = trimesh.creation.icosphere(2)
    s = sample_surface(m.vertices, m.faces, 300, rng)
    b = bind_to_mesh(s.points, m.vertices, m.faces)
    np.testing.assert_allclose(b.points, s.points, atol=1e-9)
    assert b.distance.max() < 1e-9
    np.testing.assert_array_equal(b.face_ids, s.face_ids)
    np.testing.assert_allclose(b.barycentric, s.barycentric, atol=1e-7)
    np.testing.assert_allclose(interpolate(m.vertices, m.faces, b.face_ids, b.barycentric), b.points)


def test_normals_are_unit_outward_and_smoother_than_faces(rng):
    m = trimesh.creation.icosphere(1)  # low-poly: flat face normals are far from radial
    q = rng.normal(size=(400, 3))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    b = bind_to_mesh(1.3 * q, m.vertices, m.faces)
    np.testing.assert_allclose(np.linalg.norm(b.normals, axis=1), 1.0)
    radial = b.points / np.linalg.norm(b.points, axis=1, keepdims=True)
    cos_vertex = np.sum(b.normals * radial, axis=1)
    cos_face = np.sum(m.face_normals[b.face_ids] * radial, axis=1)
    assert cos_vertex.min() > 0.95
    assert np.mean(cos_vertex) > np.mean(cos_face)


def test_large_triangle_is_found_where_nearest_vertex_search_fails():
    # A point above the middle of a long thin triangle: its nearest vertex belongs to a small, far triangle.
    v = np.array([[0, 0, 0], [10, 0, 0], [5, 1, 0], [5.0, 0.4, 2.5], [5.1, 0.4, 2.5], [5.0, 0.5, 2.5]], float)
    f = np.array([[0, 1, 2], [3, 4, 5]])
    b = bind_to_mesh(np.array([[5.0, 0.4, 1.2]]), v, f)
    assert b.face_ids[0] == 0
    np.testing.assert_allclose(b.points[0], [5.0, 0.4, 0.0])
    np.testing.assert_allclose(b.distance, [1.2])


def test_weld_shares_normals_of_a_triangle_soup():
    m = trimesh.creation.icosphere(1)
    soup_v = m.vertices[m.faces.reshape(-1)]
    soup_f = np.arange(len(soup_v)).reshape(-1, 3)
    welded = vertex_normals(soup_v, soup_f, weld=True)
    np.testing.assert_allclose(welded, vertex_normals(m.vertices, m.faces)[m.faces.reshape(-1)], atol=1e-12)
    flat = vertex_normals(soup_v, soup_f, weld=False)
    np.testing.assert_allclose(flat, np.repeat(m.face_normals, 3, axis=0), atol=1e-12)


def test_weld_groups_number_the_rounded_points_as_np_unique_does(rng):
    """Exact copies share a label, copies ten tolerances away do not, copies within a tenth of it
    mostly do (unless they round apart); the labels are np.unique's inverse of the rounded rows
    (its lexicographic order), which the lexsort replaces."""
    base = rng.uniform(-1.0, 1.0, size=(300, 3))
    base[:40, 0] = base[40:80, 0]  # rows equal in the first column: the later columns decide
    v = np.concatenate([base, base[:100], base[100:150] + 0.1 * WELD_TOLERANCE * rng.uniform(-1, 1, (50, 3)),
                        base[150:200] + 10 * WELD_TOLERANCE])
    perm = rng.permutation(500)
    labels = np.empty(500, dtype=np.int64)
    labels[perm] = weld_groups(v[perm])
    key = np.round(v / WELD_TOLERANCE).astype(np.int64)
    np.testing.assert_array_equal(labels[perm], np.unique(key[perm], axis=0, return_inverse=True)[1].reshape(-1))
    np.testing.assert_array_equal(labels[300:400], labels[:100])
    assert not np.any(labels[450:] == labels[150:200])
    assert np.mean(labels[400:450] == labels[100:150]) > 0.5
    assert len(np.unique(labels)) == labels.max() + 1  # labels 0 .. groups - 1
    assert len(weld_groups(np.zeros((0, 3)))) == 0


def test_point_labels_take_the_heaviest_corner():
    faces = np.array([[0, 1, 2]])
    labels = point_labels(faces, np.array([0, 0]), np.array([[0.2, 0.7, 0.1], [0.1, 0.1, 0.8]]), np.array([5, 6, 7]))
    np.testing.assert_array_equal(labels, [6, 7])
