"""CollisionSet: floor distances = lowest hull vertex, signs, self pairs vs brute force, exclusions."""

from __future__ import annotations

import copy
import dataclasses

import coal
import numpy as np
import pinocchio as pin
import pytest
from scipy.spatial import ConvexHull, cKDTree

from umr_pin.errors import ConfigError
from umr_pin.robot import RobotModel
from umr_pin.robot.collision import CollisionSet


@pytest.fixture(scope="module")
def g1() -> RobotModel:
    return RobotModel.load("g1")


@pytest.fixture(scope="module")
def g1_set(g1) -> CollisionSet:
    return CollisionSet(g1)


def _random_q(robot, rng, spread=0.6) -> np.ndarray:
    q = robot.tpose.copy()
    q[7:] = np.clip(q[7:] + rng.normal(0.0, spread, robot.n_joints), robot.lower, robot.upper)
    return q


def _world_vertices(cs: CollisionSet, k: int) -> np.ndarray | None:
    """World vertices of object k if it is a hull / convex (else None), from the current placement."""
    k = int(k)
    g = cs.geometry_model.geometryObjects[k]
    shape = g.geometry
    if not isinstance(shape, coal.ConvexBase):
        return None
    M = cs.geometry_data.oMg[k]
    P = np.asarray(shape.points(), dtype=float) if callable(shape.points) else np.asarray(shape.points)
    return P @ M.rotation.T + M.translation


def test_floor_distance_is_the_lowest_hull_vertex(g1, g1_set, rng):
    cs = g1_set
    kinds = {o.kind for o in cs.objects}
    assert "hull" in kinds and "primitive" in kinds  # G1: meshes + spheres/cylinders
    for _ in range(3):
        q = _random_q(g1, rng)
        q[2] -= 0.3  # push part of the robot through the floor
        f = cs.floor_distances(q)
        assert f.phi.shape == (cs.n_objects,) and f.points.shape == (cs.n_objects, 3)
        np.testing.assert_array_equal(f.joint_ids, [o.joint_id for o in cs.objects])
        n_hull = 0
        for k, obj in enumerate(cs.objects):
            V = _world_vertices(cs, k)
            if V is not None:
                np.testing.assert_allclose(f.phi[k], V[:, 2].min(), atol=1e-6)
                n_hull += 1
            elif isinstance(cs.geometry_model.geometryObjects[k].geometry, coal.Sphere):
                g = cs.geometry_model.geometryObjects[k]
                np.testing.assert_allclose(f.phi[k], cs.geometry_data.oMg[k].translation[2] - g.geometry.radius,
                                           atol=1e-9)
            # the witness point is the object's lowest point: its height is phi (above z = 0)
            np.testing.assert_allclose(f.points[k, 2], f.phi[k], atol=1e-6)
        assert n_hull >= 20
        assert (f.phi < 0).any() and (f.phi > 0).any()  # signed: penetration is negative


def test_floor_height_shifts_phi(g1, g1_set, rng):
    q = _random_q(g1, rng)
    f0 = g1_set.floor_distances(q)
    f1 = g1_set.floor_distances(q, floor_z=0.07)
    np.testing.assert_allclose(f1.phi, f0.phi - 0.07, atol=1e-12)
    np.testing.assert_allclose(f1.points, f0.points, atol=1e-12)


def _inside(V: np.ndarray, p: np.ndarray, tol: float) -> bool:
    hull = ConvexHull(V)
    return bool(np.max(hull.equations[:, :3] @ p + hull.equations[:, 3]) <= tol)


def test_self_distances_agree_with_brute_force(g1, g1_set, rng):
    cs = g1_set
    seen_neg = seen_pos = 0
    for _ in range(4):
        q = _random_q(g1, rng, spread=1.0)
        s = cs.self_distances(q, threshold=0.05)
        everything = cs.self_distances(q, threshold=np.inf)
        assert len(everything.phi) == len(cs.pairs)
        # the bounding-sphere filter never drops a pair that is closer than the threshold
        # and keeps no farther one; ``rows`` are the pairs' rows of ``cs.pairs``
        close = {tuple(p) for p, d in zip(everything.pairs, everything.phi) if d < 0.05}
        assert close == {tuple(p) for p in s.pairs}
        np.testing.assert_array_equal(cs.pairs[s.rows], s.pairs)
        np.testing.assert_array_equal(cs.pairs[everything.rows], everything.pairs)
        np.testing.assert_array_equal(s.joint_ids, cs.joint_ids[s.pairs])
        hulls = 0
        for (a, b), d, pa, pb, n in zip(s.pairs, s.phi, s.pa, s.pb, s.normal):
            Va, Vb = _world_vertices(cs, a), _world_vertices(cs, b)
            np.testing.assert_allclose(np.linalg.norm(n), 1.0, atol=1e-6)
            np.testing.assert_allclose(pb - pa, d * n, atol=1e-6)
            # the same direction as coal's own normal (a to b), penetrating or not
            k = cs.geometry_model.findCollisionPair(pin.CollisionPair(int(a), int(b)))
            coal_n = np.asarray(pin.computeDistance(cs.geometry_model, cs.geometry_data, k).normal)
            np.testing.assert_allclose(n, coal_n, atol=0.02)
            if Va is None or Vb is None or hulls >= 12:  # brute force on a dozen hull pairs per pose
                continue
            hulls += 1
            # witness points lie on/in their objects; the distance is at most the closest vertex pair
            assert _inside(Va, pa, 1e-6) and _inside(Vb, pb, 1e-6)
            assert d <= cKDTree(Vb).query(Va)[0].min() + 1e-6
            if d > 1e-4:
                seen_pos += 1
                assert not _inside(Vb, pa, 0.0) and not _inside(Va, pb, 0.0)
            elif d < -1e-4:  # penetration: each witness is inside the other object
                seen_neg += 1
                assert _inside(Vb, pa, 1e-6) and _inside(Va, pb, 1e-6)
    assert seen_pos > 0 and seen_neg > 0


def test_distance_bound_skips_only_far_pairs(g1, g1_set, rng):
    """The bound from the last computed distance never hides a pair closer than the threshold, and
    it does skip pairs on a slowly moving sequence (or it would not be worth having)."""
    cached = CollisionSet(g1)
    q = _random_q(g1, rng, spread=0.5)
    skipped = 0
    for t in range(30):
        if t % 10 == 0:  # now and then a jump: the bound must let the moved pairs through
            q = _random_q(g1, rng, spread=0.5)
        else:
            q = q.copy()
            q[7:] = np.clip(q[7:] + rng.normal(0.0, 0.02, g1.n_joints), g1.lower, g1.upper)
            q[:3] += rng.normal(0.0, 0.01, 3)
        got = cached.self_distances(q, threshold=0.1)
        truth = g1_set.self_distances(q, threshold=np.inf)
        close = {tuple(p): d for p, d in zip(truth.pairs, truth.phi) if d < 0.1}
        have = {tuple(p): d for p, d in zip(got.pairs, got.phi)}
        assert set(close) <= set(have)
        np.testing.assert_allclose([have[k] for k in close], list(close.values()), atol=1e-6)
        c, r = g1_set.world_spheres()
        a, b = g1_set.pairs[:, 0], g1_set.pairs[:, 1]
        spheres = int(np.count_nonzero(np.linalg.norm(c[a] - c[b], axis=1) - r[a] - r[b] < 0.1))
        skipped += spheres - len(got.phi)
    assert skipped > 100


def test_adjacent_same_joint_and_reference_contacts_are_excluded(g1, g1_set):
    cs = g1_set
    model = g1.model
    pair_joints = {frozenset(map(int, cs.joint_ids[p])) for p in cs.pairs}
    assert all(len(j) == 2 for j in pair_joints)  # never two objects of the same joint
    for name, parent in [("left_hip_pitch_link", "pelvis"), ("left_knee_link", "left_hip_yaw_link"),
                         ("left_elbow_link", "left_shoulder_yaw_link"), ("torso_link", "waist_pitch_link")]:
        if not (model.existFrame(name) and model.existFrame(parent)):
            continue
        ja = model.frames[model.getFrameId(name)].parentJoint
        jb = model.frames[model.getFrameId(parent)].parentJoint
        assert frozenset((ja, jb)) not in pair_joints
    assert "adjacent" in cs.excluded.values()
    # a non-adjacent pair far apart at the T-pose is checked
    lk = model.frames[model.getFrameId("left_knee_link")].parentJoint
    rk = model.frames[model.getFrameId("right_knee_link")].parentJoint
    assert frozenset((lk, rk)) in pair_joints
    # reference contacts: excluded pairs touch at the T-pose, kept pairs are separated there
    everything = cs.self_distances(g1.tpose, threshold=np.inf)
    assert np.all(everything.phi > 0)
    for (a, b), why in cs.excluded.items():
        if why == "reference contact":
            k = cs.geometry_model.findCollisionPair(pin.CollisionPair(a, b))
            assert pin.computeDistance(cs.geometry_model, cs.geometry_data, k).min_distance <= 0


def test_config_exclusions(g1):
    robot = copy.copy(g1)  # same model and meshes, another registry entry
    robot.spec = dataclasses.replace(g1.spec, collision_exclude=(("left_knee_link", "right_knee_link"),))
    cs = CollisionSet(robot, q_reference=g1.tpose)
    lk = robot.model.frames[robot.model.getFrameId("left_knee_link")].parentJoint
    rk = robot.model.frames[robot.model.getFrameId("right_knee_link")].parentJoint
    assert frozenset((lk, rk)) not in {frozenset(map(int, cs.joint_ids[p])) for p in cs.pairs}
    assert "config" in cs.excluded.values()
    robot.spec = dataclasses.replace(g1.spec, collision_exclude=(("left_knee_link", "no_such_link"),))
    with pytest.raises(ConfigError, match="no_such_link"):
        CollisionSet(robot, q_reference=g1.tpose)


def test_human_uses_visual_hulls_and_simple_humanoid_capsules():
    human = RobotModel.load("human")
    q = human.set_root_on_floor(human.neutral())
    cs = CollisionSet(human, q_reference=q)
    assert cs.n_objects > 10 and {o.source for o in cs.objects} == {"visual"}
    f = cs.floor_distances(q)
    assert abs(f.phi.min()) < 1e-6  # standing on the floor: its lowest vertex is at z = 0
    simple = RobotModel.load("simple_humanoid")
    q = simple.set_root_on_floor(simple.neutral())
    cs = CollisionSet(simple, q_reference=q)
    assert {o.kind for o in cs.objects} == {"skeleton"}
    assert all(isinstance(g.geometry, (coal.Capsule, coal.Sphere)) for g in cs.geometry_model.geometryObjects[:-1])
    # known answer: the lowest capsule point is the lowest bone end minus the capsule radius
    geo = simple.link_geometry
    data = simple.forward(q)
    ends = [data.oMi[j].act(e)[2] for j, parts in geo.skeleton.items() for p in parts for e in p.segment[:2]]
    f = cs.floor_distances(q)
    np.testing.assert_allclose(f.phi.min(), min(ends) - geo.radius, atol=1e-6)


def test_update_replaces_only_for_a_new_configuration(g1, rng):
    """update(q) skips the placement pass for the q of the last update, and follows a q changed in
    place (it keeps a copy): the placements always equal a fresh Pinocchio update at q."""
    cs = CollisionSet(g1)
    gd_ref = pin.GeometryData(cs.geometry_model)
    data = g1.model.createData()

    def check(q):
        pin.updateGeometryPlacements(g1.model, data, cs.geometry_model, gd_ref, q)
        for k in range(cs.n_objects):
            np.testing.assert_allclose(cs.geometry_data.oMg[k].homogeneous, gd_ref.oMg[k].homogeneous, atol=1e-12)

    q = _random_q(g1, rng)
    cs.update(q)
    check(q)
    spheres = cs.world_spheres()[0]
    cs.update(q.copy())  # same configuration: the spheres of the last update are kept
    assert cs.world_spheres()[0] is spheres
    q[7:] += 0.2  # changed in place
    cs.update(q)
    check(q)
    assert not np.allclose(cs.world_spheres()[0], spheres)


def test_reset_forgets_the_earlier_queries(g1, rng):
    """After reset() a set answers as a new one, bit for bit, whatever it answered before (coal
    warm-starts each pair's support search from its last query: without the reset the same
    distances came out up to 6e-7 m and the witness points up to 1 cm different)."""
    qs = [_random_q(g1, rng, spread=0.3) for _ in range(12)]
    fresh = [CollisionSet(g1) for _ in qs]
    want = [(cs.self_distances(q, 0.05), cs.floor_distances(q)) for cs, q in zip(fresh, qs)]
    used = CollisionSet(g1)
    for q in reversed(qs):  # another history
        used.self_distances(q, 0.05)
        used.floor_distances(q)
    for q, (s_ref, f_ref) in zip(qs, want):
        used.reset()
        s, f = used.self_distances(q, 0.05), used.floor_distances(q)
        for a, b in zip(s + f, s_ref + f_ref):
            assert np.array_equal(a, b)
