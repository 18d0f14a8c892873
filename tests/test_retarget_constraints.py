"""Constraint blocks: joint-limit bounds, floor rows of bound points and geometry, self-collision rows."""

from __future__ import annotations

import dataclasses

import numpy as np
import pinocchio as pin
import pytest

from umr_pin.errors import ConfigError
from umr_pin.retarget.collision import floor_distances, self_distances
from umr_pin.retarget.constraints import (
    ConstraintRows,
    FloorCollision,
    FloorPoints,
    JointLimits,
    SelfCollision,
)
from umr_pin.retarget.points import BoundPoints


@pytest.fixture(scope="module")
def g1(g1_urdf):
    return pin.buildModelFromUrdf(g1_urdf[0], pin.JointModelFreeFlyer()), None


def crouched_q(model, rng, z=0.6):
    # numpy's rng, not pin.randomConfiguration (Pinocchio's global RNG makes the pose depend on test order)
    lo = np.maximum(model.lowerPositionLimit[7:], -0.8)
    hi = np.minimum(model.upperPositionLimit[7:], 0.8)
    q = pin.neutral(model)
    q[7:] = rng.uniform(lo, hi)
    q[:3] = [0.0, 0.0, z]
    return q


def small_step(model, rng, size=1e-4):
    dq = rng.normal(size=model.nv)
    return dq * size / np.linalg.norm(dq)


def test_joint_limit_bounds(g1, rng):
    model, _ = g1
    lim = JointLimits.from_model(model, {"left_knee_joint": (0.0, 1.0)})
    q = pin.neutral(model)
    q[7:] = rng.uniform(-0.5, 0.5, model.nq - 7)
    lb, ub = lim.bounds(model, q)
    assert np.all(np.isinf(lb[:6])) and np.all(np.isinf(ub[:6]))  # root free
    np.testing.assert_allclose(lb[6:], lim.lower[7:] - q[7:])
    np.testing.assert_allclose(ub[6:], lim.upper[7:] - q[7:])
    knee = model.joints[model.getJointId("left_knee_joint")]
    assert lim.lower[knee.idx_q] == 0.0 and lim.upper[knee.idx_q] == 1.0
    far = q.copy()
    far[7:] = 10.0
    clamped = lim.clamp(model, far)
    np.testing.assert_allclose(clamped[7:], lim.upper[7:])
    np.testing.assert_allclose(clamped[:7], far[:7])  # root untouched
    with pytest.raises(ConfigError, match="unknown joint"):
        JointLimits.from_model(model, {"no_such_joint": (0, 1)})
    with pytest.raises(ConfigError, match="do not overlap"):
        JointLimits.from_model(model, {"left_knee_joint": (5.0, 6.0)})


def test_floor_points_rows(g1, rng):
    model, _ = g1
    data = model.createData()
    n = 400
    points = BoundPoints(rng.integers(1, model.njoints, n), rng.normal(size=(n, 3)) * 0.08, rng.normal(size=(n, 3)))
    q = crouched_q(model, rng, z=0.45)
    block = FloorPoints(points, z_floor=0.0, max_rows=16)
    rows = block.rows(model, data, q)
    kin = points.evaluate(model, data, q)
    z = kin.positions[:, 2]
    n_cand = int((z < 0.05).sum())
    assert len(rows) == min(16, n_cand) and n_cand > 0
    idx = np.argsort(z, kind="stable")[: len(rows)]
    np.testing.assert_array_equal(rows.ids, idx)
    np.testing.assert_allclose(-rows.lower, z[idx], atol=1e-12)  # lower = z_floor - z, lowest first
    rows2 = block.rows(model, data, q, kin)
    np.testing.assert_allclose(rows2.A, rows.A, atol=1e-14)
    dq = small_step(model, rng)
    pin.forwardKinematics(model, data, pin.integrate(model, q, dq))
    z_new = points.positions(data)[idx, 2]
    np.testing.assert_allclose(z[idx] + rows.A @ dq, z_new, atol=1e-8)


def test_floor_rows_add_the_exact_lowest_vertex_the_subsample_misses(g1, rng):
    """A link whose subsample (4 sole corners) misses its lowest vertex (3 mm lower, mid-sole)
    gets a row for that vertex, with its own id; a vertex within REFINE_TOL of the subsample does
    not; lowest() is exact."""
    from umr_pin.retarget.constraints import REFINE_TOL

    model, _ = g1
    data = model.createData()
    foot = model.getJointId("left_ankle_roll_joint")
    q = pin.neutral(model)
    pin.forwardKinematics(model, data, q)
    R, o = data.oMi[foot].rotation, data.oMi[foot].translation
    sole = np.array([[0.1, 0.05, 0], [0.1, -0.05, 0], [-0.05, 0.05, 0], [-0.05, -0.05, 0.0]])
    to_local = lambda w: (w - o) @ R  # world -> joint frame
    corners = to_local(sole + [0, 0, 0.01])  # 1 cm above the floor
    for dip, expect in ((0.003, True), (0.5 * REFINE_TOL, False)):
        extra = to_local(np.array([[0.02, 0.0, 0.01 - dip]]))
        vertices = np.vstack([corners, extra])
        pts = BoundPoints(np.full(4, foot), corners, np.tile([0, 0, 1.0], (4, 1)))
        ver = BoundPoints(np.full(5, foot), vertices, np.tile([0, 0, 1.0], (5, 1)))
        cover = np.zeros(model.njoints)
        cover[foot] = np.linalg.norm(corners - extra, axis=1).min()
        block = FloorPoints(pts, z_floor=0.0, refine=ver, coverage=cover)
        rows = block.rows(model, data, q)
        assert (4 + 4 in rows.ids.tolist()) == expect  # refine index 4, offset by len(points)
        # lowest(): exact below the floor (here raised to 9.5 mm), at least the floor otherwise
        low = dataclasses.replace(block, z_floor=0.0095).lowest(data)
        assert low == pytest.approx(0.007, abs=1e-9) if expect else low >= 0.0095
        if expect:
            k = rows.ids.tolist().index(8)
            assert -rows.lower[k] == pytest.approx(0.01 - dip, abs=1e-9)
            np.testing.assert_allclose(rows.A[k], ver.evaluate(model, data, q, idx=np.array([4])).Jp[0, 2], atol=1e-12)
    # without refine: the subsample's 4 rows only
    assert len(FloorPoints(pts, z_floor=0.0).rows(model, data, q)) == 4


def test_rows_violation():
    rows = ConstraintRows(np.eye(2), np.array([0.0, -np.inf]), np.array([np.inf, 1.0]))
    assert rows.violation(np.array([0.5, 0.5])) == 0.0
    assert rows.violation(np.array([-0.2, 1.5])) == pytest.approx(0.5)


@pytest.fixture(scope="module")
def g1_robot_set(registry_robot):
    from umr_pin.robot.collision import CollisionSet

    robot = registry_robot("g1")
    return robot, CollisionSet(robot)


@pytest.mark.parametrize("kind", ["floor", "self"])
def test_rows_from_the_robot_collision_set(g1_robot_set, rng, kind):
    robot, cset = g1_robot_set
    model = robot.model
    data = model.createData()
    block = FloorCollision(cset) if kind == "floor" else SelfCollision(cset, max_rows=32)
    q = crouched_q(model, rng, z=0.55)
    rows = block.rows(model, data, q)
    assert 0 < len(rows) <= block.max_rows
    phi = block.margin - rows.lower
    assert np.all(np.diff(phi) >= 0) and phi.max() < block.threshold  # closest first, under the threshold
    dq = small_step(model, rng, 1e-3)
    q2 = pin.integrate(model, q, dq)
    D2 = floor_distances(cset, q2) if kind == "floor" else self_distances(cset, q2, threshold=np.inf)
    lookup = {int(p): v for p, v in zip(D2.pair_index, D2.phi)}
    phi2 = np.array([lookup[int(p)] for p in rows.ids])
    change = phi2 - phi
    assert np.abs(change).max() > 1e-5
    # coal's default GJK tolerance (1e-6 m) in the robot's set: first order to a few micrometres
    np.testing.assert_allclose(phi + rows.A @ dq, phi2, atol=5e-6)
