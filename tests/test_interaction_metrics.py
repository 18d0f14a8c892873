"""Interaction metrics: known answers for penetration depth, distances, contact preservation and held-object pose error."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from umr_pin.evaluate.interaction import contact_preservation, held_pose_error, object_distances, scene_penetration
from umr_pin.scene import Scene, SceneGeometry, SceneObject, box_mesh, identity_poses, with_convex_parts


def _moving_box(T=5):
    v, f = box_mesh([0.4, 0.4, 0.2])
    P = identity_poses(T)
    P[:, 0] = np.linspace(0.0, 1.0, T)
    P[:, 3:] = Rotation.from_euler("z", np.linspace(0, 0.8, T)[:, None]).as_quat()  # x, y, z, w
    return Scene((SceneObject("box", v, f, P, held=True),))


def test_object_distances_known_answer():
    scene = _moving_box()
    T = 5
    P = scene.objects[0].poses
    above = P[:, None, :3] + np.array([[0.0, 0.0, 0.1 + 0.03], [0.0, 0.0, 0.0]])  # 3 cm above the top; centre
    d = object_distances(scene, above)[:, :, 0]
    np.testing.assert_allclose(d[:, 0], 0.03, atol=1e-9)
    np.testing.assert_allclose(d[:, 1], 0.1, atol=1e-9)  # unsigned: centre to the nearest face
    assert d.shape == (T, 2)


def test_contact_preservation_counts(rng):
    scene = _moving_box()
    T, N = 5, 40
    o = scene.objects[0]
    local = rng.uniform(-0.2, 0.2, size=(N, 3))
    local[:, 2] = 0.1 + rng.uniform(0.0, 0.015, N)  # every source point within 1.5 cm of the top
    src = np.stack([local @ o.pose(t)[0].T + o.pose(t)[1] for t in range(T)])
    rob = src.copy()
    rob[:, : N // 4, 2] += 0.05  # a quarter of the robot points leave by 5 cm
    cp = contact_preservation(scene, src, rob)
    assert cp.source_contacts == T * N
    assert cp.share == pytest.approx(0.75)
    far = src + np.array([0.0, 0.0, 0.5])
    none = contact_preservation(scene, far, far)
    assert none.source_contacts == 0 and np.isnan(none.share)


def test_held_pose_error_rigid_and_drift(rng):
    scene = _moving_box()
    o = scene.objects[0]
    local = rng.normal(size=(6, 3)) * 0.1
    rigid = np.stack([local @ o.pose(t)[0].T + o.pose(t)[1] for t in range(5)])
    trans, rot = held_pose_error(o, rigid)
    assert trans.max() < 1e-12 and rot.max() < 1e-6
    drift = rigid + np.linspace(0, 0.02, 5)[:, None, None] * np.array([1.0, 0.0, 0.0])
    trans, rot = held_pose_error(o, drift)
    np.testing.assert_allclose(trans, np.linspace(0, 0.02, 5), atol=1e-12)  # a world shift, in the box frame
    assert rot.max() < 1e-6


def test_scene_penetration_depth(registry_robot):
    from umr_pin.robot.collision import CollisionSet

    g1 = registry_robot("g1")
    cs = CollisionSet(g1)
    q = g1.tpose.copy()
    # a 10 cm slab whose top is 1 cm above the floor the feet stand on; a second one far away
    v, f = box_mesh([2.0, 2.0, 0.1])
    P1, P2 = identity_poses(1), identity_poses(1)
    P1[0, :3] = [0.0, 0.0, -0.04]
    P2[0, :3] = [5.0, 0.0, 0.5]
    scene = with_convex_parts(Scene((SceneObject("slab", v, f, P1), SceneObject("far", v, f, P2))))
    floor = cs.floor_distances(q).phi.min()
    pen = scene_penetration(g1.model, q[None], cs, SceneGeometry.build(scene))
    assert pen.shape == (1, 2)
    assert pen[0, 0] == pytest.approx(0.01 - floor, abs=1e-4)
    assert pen[0, 1] == 0.0
