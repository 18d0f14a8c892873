"""Environment blocks: contact-map known answers, FD Jacobians of the contact residual and of the
penetration rows, the spread choice of plane-row vertices, and a solve that keeps the robot out of
a box it is pulled into."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from umr_pin.retarget.environment import (
    EnvironmentCollision,
    EnvironmentContact,
    EnvironmentSettings,
    environment_map,
    shape_vertices,
    spread_deepest,
)
from umr_pin.retarget.points import BoundPoints
from umr_pin.scene import Scene, SceneGeometry, SceneObject, box_mesh, identity_poses, with_convex_parts


@pytest.fixture(scope="module")
def g1(registry_robot):
    return registry_robot("g1")


@pytest.fixture(scope="module")
def collision_set(g1):
    from umr_pin.robot.collision import CollisionSet

    return CollisionSet(g1)


def _box_scene(centre, extents=(0.4, 0.6, 0.2), quat=(0.0, 0.0, 0.0, 1.0)):
    v, f = box_mesh(extents)
    P = identity_poses(1)
    P[0, :3], P[0, 3:] = centre, quat
    return with_convex_parts(Scene((SceneObject("box", v, f, P),)))


def test_contact_map_known_answer():
    env = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    src = np.array([[0.0, 0.0, 0.05],     # 5 cm above sample 0: active, strength 0.5
                    [1.0, 0.0, 0.002],    # 2 mm: snapped to touching, strength 0.98
                    [0.5, 0.0, 0.3],      # too far
                    [1.0, 0.09, 0.0]])    # 9 cm: active, strength clipped to 0.5
    m = environment_map(src, env)
    np.testing.assert_array_equal(m.index, [0, 1, 3])
    np.testing.assert_array_equal(m.env_index, [0, 1, 1])
    np.testing.assert_allclose(m.vectors, [[0, 0, 0.05], [0, 0, 0], [0, 0.09, 0]], atol=1e-15)
    np.testing.assert_allclose(m.strength, [0.5, 0.98, 0.5])
    capped = environment_map(src, env, EnvironmentSettings(max_points=2))
    np.testing.assert_array_equal(capped.index, [0, 1])  # the two closest


def test_contact_residual_fd_jacobian(g1, rng, fd_jacobian):
    model = g1.model
    data = model.createData()
    n = 40
    pts = BoundPoints(rng.integers(1, model.njoints, n), rng.normal(size=(n, 3)) * 0.05, rng.normal(size=(n, 3)))
    q = pin.randomConfiguration(model, -np.ones(model.nq), np.ones(model.nq))
    idx = rng.choice(n, 12, replace=False)
    blk = EnvironmentContact(pts, idx, rng.normal(size=(12, 3)), rng.normal(size=(12, 3)) * 0.05,
                             rng.uniform(0.25, 1.0, 12), cost=100.0)
    r, J = blk.residual(model, data, q)
    # known value: sqrt(cost w) ((p - o) - v)
    p = pts.evaluate(model, data, q).positions[idx]
    np.testing.assert_allclose(r.reshape(-1, 3), np.sqrt(100 * blk.weights)[:, None] * (p - blk.env_points - blk.vectors))
    num = fd_jacobian(lambda x: blk.residual(model, data, x)[0], q, plus=lambda a, d: pin.integrate(model, a, d),
                      ndx=model.nv)
    np.testing.assert_allclose(J, num, atol=1e-6)


def _foot_pose(g1, lift):
    """A G1 pose with the left foot sole ``lift`` metres above z = 0.2 (a box top), knee bent."""
    q = g1.tpose.copy()
    model = g1.model
    for name, val in (("left_hip_pitch_joint", -0.6), ("left_knee_joint", 1.0), ("left_ankle_pitch_joint", -0.4)):
        q[model.joints[model.getJointId(name)].idx_q] = val
    return q


@pytest.mark.parametrize("depth", [0.02, -0.01])  # separated by 2 cm, penetrating by 1 cm
def test_penetration_rows_fd(g1, collision_set, fd_jacobian, depth):
    model = g1.model
    data = model.createData()
    q = _foot_pose(g1, 0.0)
    cs = collision_set
    fl = cs.floor_distances(q)
    # put a box under the lowest object so that the gap is `depth`
    k = int(np.argmin(fl.phi))
    x, y = fl.points[k, :2]
    top = fl.points[k, 2] - depth
    geo = SceneGeometry.build(_box_scene([x, y, top - 0.1], extents=(0.5, 0.5, 0.2)))
    blk = EnvironmentCollision(cs, geo.at(0), threshold=0.05)
    D = blk.distances(model, data, q)
    assert len(D.phi) >= 1
    assert D.phi.min() == pytest.approx(depth, abs=2e-3)
    rows = blk.rows(model, data, q)
    witness = rows.ids >= 0  # one witness row per pair, then the plane rows (ids -1 - pair)
    assert rows.relaxable and witness.sum() == len(D.phi) and (~witness).sum() >= len(D.phi)
    np.testing.assert_allclose(rows.lower[witness], -D.phi[np.argsort(D.phi, kind="stable")])
    # plane rows: the deepest vertex of the closest pair lies on the plane through the witness
    # points to first order, so its bound equals the pair's own -phi (the box face is flat)
    k0 = int(rows.ids[0])
    plane = rows.lower[rows.ids == -1 - k0]
    assert plane.max() == pytest.approx(rows.lower[0], abs=2e-3)

    def phi_of(x):
        d = blk.distances(model, data, x, threshold=1.0)
        lookup = dict(zip(d.pair_index.tolist(), d.phi.tolist()))
        return np.array([lookup[int(i)] for i in rows.ids[witness]])

    num = fd_jacobian(phi_of, q, eps=1e-6, plus=lambda a, d: pin.integrate(model, a, d), ndx=model.nv)
    # d phi / d dq = -n^T J_wa  (the rows' A), to the GJK/EPA accuracy
    assert np.abs(num).max() > 0.1  # the rows move with the legs
    np.testing.assert_allclose(rows.A[witness], num, atol=2e-4 * max(1.0, np.abs(num).max()))


def test_solve_keeps_the_foot_out_of_the_box(g1, collision_set):
    from umr_pin.retarget.step import FrameSolver, SolverSettings
    from umr_pin.retarget.tracking import PointTracking

    model = g1.model
    data = model.createData()
    q0 = g1.tpose.copy()
    cs = collision_set
    fl = cs.floor_distances(q0)
    foot = int(np.argmin(fl.phi))
    x, _y = fl.points[foot, :2]
    # a 10 cm box under the feet; the foot is pulled 5 cm into it
    geo = SceneGeometry.build(_box_scene([x + 0.05, 0.0, 0.05], extents=(0.6, 0.8, 0.1)))
    lim_q = q0.copy()
    lim_q[2] += 0.1  # start standing on the box top
    jid = int(cs.joint_ids[foot])
    pts = BoundPoints(np.full(3, jid), np.zeros((3, 3)) + [[0, 0, 0], [0.05, 0, 0], [0, 0.03, 0]], np.ones((3, 3)))
    pos = pts.evaluate(model, data, lim_q).positions
    track = PointTracking(pts, np.arange(3), pos - [0.0, 0.0, 0.05], cost=100.0)
    solver = FrameSolver(model, settings=SolverSettings(first_iters=8))
    res = solver.solve(lim_q, [track], [EnvironmentCollision(cs, geo.at(0))], points=pts, first=True)
    d = EnvironmentCollision(cs, geo.at(0)).distances(model, data, res.q, threshold=0.2)
    assert d.phi.min() > -5e-3
    free = solver.solve(lim_q, [track], [], points=pts, first=True)
    d_free = EnvironmentCollision(cs, geo.at(0)).distances(model, data, free.q, threshold=0.2)
    assert d_free.phi.min() < -0.02  # without the rows the foot goes in


def test_spread_deepest_spans_both_ends_of_a_tilted_foot():
    """A 0.24 m cylinder foot lying along x, heel 20 mm higher than the toe, against the plane z = 0
    (n = -z from the foot to the part): the four deepest rim vertices all sit on the toe rim, the
    spread choice starts at the deepest and also takes the heel rim's lowest vertex."""
    import coal

    local = shape_vertices(coal.Cylinder(0.03, 0.24))  # axis z, rims at z = +-0.12
    R = pin.utils.rotate("y", np.pi / 2 + np.arcsin(0.02 / 0.24))  # axis -> x, tilted
    x = local @ R.T + [0.0, 0.0, 0.03]
    n = np.array([0.0, 0.0, -1.0])
    depth = x @ n  # the plane's h = 0
    toe = np.sign(x[:, 0]) == np.sign(x[np.argmax(depth), 0])
    plain = np.argsort(-depth, kind="stable")[:4]
    assert toe[plain].all()  # the failure the spread choice fixes
    pick = spread_deepest(x, n, depth, 4)
    assert pick[0] == np.argmax(depth) and len(set(pick.tolist())) == 4
    heel_lowest = np.flatnonzero(~toe)[np.argmax(depth[~toe])]
    assert heel_lowest in pick
    assert len(spread_deepest(x, n, depth, 0)) == 0 and len(spread_deepest(x[:2], n, depth[:2], 4)) == 2
