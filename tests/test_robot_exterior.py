"""Exterior-face filter: 26 views, hidden inner shells rejected, faces oriented outward, Embree used."""

from __future__ import annotations

import numpy as np
import trimesh

from umr_pin.robot.exterior import (
    MIN_VIEWS,
    exterior_faces,
    ray_intersector,
    view_directions,
)


def test_view_directions_are_the_26_grid_directions_axis_first():
    d = view_directions()
    assert d.shape == (26, 3)
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0, atol=1e-15)
    grid = np.round(d / np.abs(d).max(axis=1, keepdims=True)).astype(int)
    assert len({tuple(g) for g in grid}) == 26 and not np.any(np.all(grid == 0, axis=1))
    assert np.all(np.abs(grid[:6]).sum(axis=1) == 1)  # the six axis views first


def test_ray_casting_uses_embree():
    from embreex.rtcore_scene import EmbreeScene
    from trimesh.ray.ray_pyembree import RayMeshIntersector

    from umr_pin.robot.exterior import _OcclusionScene

    box = trimesh.creation.box()
    assert isinstance(ray_intersector(box.vertices, box.faces), RayMeshIntersector)
    scene = _OcclusionScene(box.vertices, box.faces)
    assert isinstance(scene.scene, EmbreeScene)
    # occlusion queries: a ray through the box is blocked, one beside it or too short is not
    o = np.array([[-2.0, 0.0, 0.0], [-2.0, 2.0, 0.0], [-2.0, 0.0, 0.0]])
    blocked = np.concatenate([scene.occluded(o[:2], np.array([1.0, 0.0, 0.0]), 10.0),
                              scene.occluded(o[2:], np.array([1.0, 0.0, 0.0]), 1.0)])
    np.testing.assert_array_equal(blocked, [True, False, False])


def _shells():
    outer = trimesh.creation.icosphere(subdivisions=2, radius=1.0)
    inner = trimesh.creation.icosphere(subdivisions=2, radius=0.8)
    V = np.concatenate([outer.vertices, inner.vertices])
    F = np.concatenate([outer.faces, inner.faces + len(outer.vertices)])
    return V, F, len(outer.faces)


def test_hidden_inner_shell_is_rejected_and_outer_shell_kept():
    V, F, n_outer = _shells()
    ext = exterior_faces(V, F)
    assert ext.mask[:n_outer].all()
    assert not ext.mask[n_outer:].any()
    assert np.all(ext.hits[:n_outer] >= MIN_VIEWS) and np.all(ext.hits[n_outer:] == 0)
    # early stop: exterior faces need far fewer than 26 rays, hidden ones all 26
    assert ext.rays < 26 * len(F) and ext.rays >= 26 * (len(F) - n_outer)


def test_inverted_faces_are_reported_and_partial_occlusion_is_per_face():
    V, F, n_outer = _shells()
    F = F[:n_outer].copy()
    flip = np.arange(n_outer) % 3 == 0
    F[flip] = F[flip][:, [0, 2, 1]]
    ext = exterior_faces(V, F)
    assert ext.mask.all()
    np.testing.assert_array_equal(ext.outward, np.where(flip, -1, 1))
    # a box half-buried in a bigger sphere: only the faces outside the sphere survive
    sphere = trimesh.creation.icosphere(subdivisions=3, radius=0.5)
    box = trimesh.creation.box(extents=[0.4, 0.4, 0.4])
    box = box.subdivide().subdivide()
    box.apply_translation([0.5, 0.0, 0.0])
    V = np.concatenate([sphere.vertices, box.vertices])
    F = np.concatenate([sphere.faces, box.faces + len(sphere.vertices)])
    ext = exterior_faces(V, F)
    centres = box.triangles_center
    inside = np.linalg.norm(centres, axis=1) < 0.5 - 1e-3
    box_mask = ext.mask[len(sphere.faces):]
    assert not box_mask[inside].any()
    assert box_mask[~inside].mean() > 0.9
