"""Tests of umr_pin.sampling: area weighting, barycentric placement, FPS."""

import numpy as np
import pytest
import trimesh

from umr_pin.sampling import (
    face_areas,
    farthest_point_sampling,
    sample_even,
    sample_surface,
)
from umr_pin.errors import InputError


def _two_triangles():
    # Triangle 0 has area 0.5, triangle 1 (scaled by 3 in x) area 1.5, plus a degenerate triangle.
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [10, 0, 0], [13, 0, 0], [10, 1, 0], [5, 5, 5]], float)
    f = np.array([[0, 1, 2], [3, 4, 5], [6, 6, 6]])
    return v, f


def test_area_weighting_and_degenerate_faces(rng):
    v, f = _two_triangles()
    np.testing.assert_allclose(face_areas(v, f), [0.5, 1.5, 0.0])
    s = sample_surface(v, f, 20000, rng)
    assert 2 not in s.face_ids
    share = np.mean(s.face_ids == 1)
    assert abs(share - 0.75) < 0.015


def test_points_lie_in_their_triangle_and_match_weights(rng):
    v, f = _two_triangles()
    s = sample_surface(v, f, 2000, rng)
    assert (s.barycentric >= 0).all()
    np.testing.assert_allclose(s.barycentric.sum(1), 1.0)
    np.testing.assert_allclose(s.points, np.einsum("nk,nkd->nd", s.barycentric, v[f[s.face_ids]]))


def test_uniform_inside_triangle(rng):
    # Uniform density on the unit right triangle: E[x] = E[y] = 1/3, and the share with x + y < 1/2 is 1/4.
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], float)
    s = sample_surface(v, np.array([[0, 1, 2]]), 40000, rng)
    np.testing.assert_allclose(s.points[:, :2].mean(0), [1 / 3, 1 / 3], atol=0.01)
    assert abs(np.mean(s.points[:, 0] + s.points[:, 1] < 0.5) - 0.25) < 0.01


def _fps_bruteforce(p, n, first):
    chosen = [first]
    for _ in range(n - 1):
        d = np.min(((p[:, None] - p[chosen][None]) ** 2).sum(-1), axis=1)
        chosen.append(int(d.argmax()))
    return np.array(chosen)


def test_fps_matches_bruteforce_and_spreads(rng):
    p = rng.normal(size=(600, 3))
    idx = farthest_point_sampling(p, 50, np.random.default_rng(3))
    assert len(np.unique(idx)) == 50
    np.testing.assert_array_equal(idx, _fps_bruteforce(p.astype(np.float32), 50, idx[0]))
    # Spread: the closest pair of FPS points is farther apart than that of a random subset.
    def min_gap(q):
        d = np.linalg.norm(q[:, None] - q[None], axis=-1)
        return d[np.triu_indices(len(q), 1)].min()
    assert min_gap(p[idx]) > min_gap(p[rng.choice(600, 50, replace=False)])


def test_fps_on_a_line_takes_the_farther_end_second():
    p = np.zeros((101, 3))
    p[:, 0] = np.linspace(0, 1, 101)
    for seed in range(5):
        idx = farthest_point_sampling(p, 2, np.random.default_rng(seed))
        assert idx[1] == (0 if idx[0] >= 50 else 100)


def test_sample_even_is_seeded_and_rejects_bad_input():
    m = trimesh.creation.icosphere(2)
    a, b = sample_even(m.vertices, m.faces, 64, 7), sample_even(m.vertices, m.faces, 64, 7)
    np.testing.assert_array_equal(a.points, b.points)
    assert not np.array_equal(a.points, sample_even(m.vertices, m.faces, 64, 8).points)
    with pytest.raises(InputError):
        farthest_point_sampling(m.vertices, len(m.vertices) + 1, np.random.default_rng(0))
    with pytest.raises(InputError):
        sample_surface(m.vertices, m.faces + len(m.vertices), 10, np.random.default_rng(0))
