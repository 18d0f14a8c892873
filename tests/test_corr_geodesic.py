"""Tests of umr_pin.correspondence.geodesic: graph, adaptive radius, geodesic vs Euclidean."""

import numpy as np
import trimesh
from scipy.spatial import cKDTree

from umr_pin.correspondence.geodesic import edge_pairs, geodesic_knn, sample_graph
from umr_pin.sampling import sample_even, sample_surface


def _folded_sheet():
    """Two parallel 1 x 1 plates 2 cm apart, joined along one edge x = 1 (a U-fold)."""
    g = trimesh.creation.box([1, 1, 0.02]).subdivide().subdivide().subdivide().subdivide()
    return g


def test_limited_search_equals_full_search():
    m = trimesh.creation.icosphere(3)
    s = sample_even(m.vertices, m.faces, 300, 0)
    a = geodesic_knn(m.vertices, m.faces, s.points, s.face_ids, k=16, radius_factor=0.5)
    b = geodesic_knn(m.vertices, m.faces, s.points, s.face_ids, k=16, radius_factor=np.inf)
    np.testing.assert_array_equal(a, b)
    assert a.shape == (300, 16) and a.dtype == np.int64
    assert not (a == np.arange(300)[:, None]).any()


def test_neighbours_do_not_jump_across_a_thin_gap():
    # On a thin box (2 cm thick), the opposite face is Euclidean-near but geodesically far.
    m = _folded_sheet()
    s = sample_even(m.vertices, m.faces, 800, 1)
    nb = geodesic_knn(m.vertices, m.faces, s.points, s.face_ids, k=8)
    top = s.points[:, 2] > 0.0099
    bottom = s.points[:, 2] < -0.0099
    interior = (np.abs(s.points[:, 0]) < 0.35) & (np.abs(s.points[:, 1]) < 0.35)
    rows = np.flatnonzero(top & interior)
    assert rows.size > 20
    assert not bottom[nb[rows]].any()
    # The Euclidean neighbours of the same points do cross the gap (so the test can fail).
    _, eu = cKDTree(s.points).query(s.points[rows], k=9)
    assert bottom[eu[:, 1:]].any()


def test_same_face_samples_get_exact_euclidean_neighbours(rng):
    # One big triangle: inside a flat triangle geodesic = Euclidean, which the same-face edges give exactly.
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], float)
    f = np.array([[0, 1, 2]])
    s = sample_surface(v, f, 200, rng)
    nb = geodesic_knn(v, f, s.points, s.face_ids, k=6)
    d = np.linalg.norm(s.points[:, None] - s.points[None], axis=-1)
    np.fill_diagonal(d, np.inf)
    np.testing.assert_allclose(np.sort(np.take_along_axis(d, nb, 1), 1), np.sort(d, 1)[:, :6], rtol=1e-9)


def test_graph_weights_are_euclidean_lengths():
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 2, 0]], float)
    f = np.array([[0, 1, 2]])
    s = np.array([[0.25, 0.5, 0.0]])
    g = sample_graph(v, f, s, np.array([0]), same_face_radius=0).toarray()
    np.testing.assert_allclose(g, g.T)
    assert g[0, 1] == 1.0 and g[1, 2] == np.sqrt(5) and g[0, 2] == 2.0
    np.testing.assert_allclose(g[3, :3], np.linalg.norm(v - s, axis=1))


def test_components_with_too_few_samples_fall_back_to_euclidean():
    a = trimesh.creation.icosphere(2)
    b = trimesh.creation.icosphere(1, radius=0.1).apply_translation([3, 0, 0])
    m = trimesh.util.concatenate([a, b])
    s = sample_even(m.vertices, m.faces, 200, 0)
    nb = geodesic_knn(m.vertices, m.faces, s.points, s.face_ids, k=8)
    assert (nb >= 0).all() and not (nb == np.arange(200)[:, None]).any()
    assert np.array_equal(edge_pairs(nb)[:8, 1], nb[0])
