"""Convex collision geometry: hull vs mesh distances, adjacency filter, broad phase, linearisation."""

from __future__ import annotations

import coal
import numpy as np
import pinocchio as pin
import pytest

from umr_pin.retarget.collision import (
    CollisionChecker,
    convex_hull_geometry,
    self_collision_pairs,
)


@pytest.fixture(scope="module")
def g1(g1_urdf):
    model, collision, _ = pin.buildModelsFromUrdf(*g1_urdf, pin.JointModelFreeFlyer())
    return model, collision, CollisionChecker.build(model, collision)


def crouched_q(model, rng, z=0.6):
    q = pin.randomConfiguration(model, -0.8 * np.ones(model.nq), 0.8 * np.ones(model.nq))
    q[:3] = [0.0, 0.0, z]
    q[3:7] = [0.0, 0.0, 0.0, 1.0]
    return q


def test_hull_floor_distance_is_conservative(g1):
    model, collision, checker = g1
    data = model.createData()
    q = pin.neutral(model)
    q[2] = 0.85
    D = checker.distances(model, data, q, which="floor")
    gdata = collision.createData()
    pin.updateGeometryPlacements(model, data, collision, gdata)
    floor = coal.Halfspace(np.array([0.0, 0.0, 1.0]), 0.0)
    for k, p in enumerate(D.pair_index):
        name = checker.names(int(p))[0]
        gid = collision.getGeometryId(name)
        go = collision.geometryObjects[gid]
        if not isinstance(go.geometry, coal.BVHModelBase):
            continue
        res = coal.DistanceResult()
        coal.distance(go.geometry, coal.Transform3s(gdata.oMg[gid].rotation, gdata.oMg[gid].translation), floor, coal.Transform3s(),
                      coal.DistanceRequest(), res)
        # a hull contains its mesh: never farther, and on the G1 feet/legs within a few mm
        assert D.phi[k] <= res.min_distance + 1e-6
        assert res.min_distance - D.phi[k] < 5e-3, name


def test_adjacent_links_are_excluded(g1):
    model, _, checker = g1
    objs = checker.geom_model.geometryObjects
    for p in checker.self_pairs:
        a = objs[int(checker._obj1[p])].parentJoint
        b = objs[int(checker._obj2[p])].parentJoint
        assert a != b and model.parents[a] != b and model.parents[b] != a
    names = {checker.names(int(p)) for p in checker.self_pairs}
    assert ("left_knee_link_0", "left_ankle_pitch_link_0") not in names  # knee -> ankle pitch: adjacent
    assert any("left_wrist_yaw" in a + b and "torso" in a + b for a, b in names)


def test_reference_pose_filter(g1):
    model, collision, _ = g1
    hulls = convex_hull_geometry(collision)
    q = pin.neutral(model)
    all_pairs = self_collision_pairs(model, hulls)
    kept = self_collision_pairs(model, hulls, q_ref=q, min_clearance=0.009)
    assert 0 < len(all_pairs) - len(kept) < 20  # near pairs at the neutral pose (torso-shoulder, elbow-wrist)


def test_broad_phase_keeps_every_near_pair(g1, rng):
    model, _, checker = g1
    data = model.createData()
    for _ in range(3):
        q = crouched_q(model, rng)
        full = checker.distances(model, data, q)
        near = checker.distances(model, data, q, threshold=0.1)
        expected = set(full.pair_index[full.phi < 0.1].tolist())
        assert set(near.pair_index.tolist()) == expected
        assert (full.phi < 0).any()  # random crouched poses penetrate: signed distances


def test_linearisation_matches_small_steps(g1, rng):
    model, _, checker = g1
    data = model.createData()
    q = crouched_q(model, rng)
    pin.computeJointJacobians(model, data, q)
    D = checker.distances(model, data, threshold=0.1)
    A = D.jacobians(model, data)
    dq = rng.normal(size=model.nv)
    dq *= 1e-4 / np.linalg.norm(dq)
    D2 = checker.distances(model, data, pin.integrate(model, q, dq))
    phi2 = D2.phi[np.searchsorted(D2.pair_index, D.pair_index)]
    change = phi2 - D.phi
    assert np.abs(change).max() > 1e-6
    np.testing.assert_allclose(D.phi + A @ dq, phi2, atol=2e-8)
