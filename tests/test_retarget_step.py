"""FrameSolver: Gauss-Newton iterations recover a known pose, respect the floor and the limits."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from umr_pin.retarget.constraints import FloorPoints, JointLimits
from umr_pin.retarget.points import BoundPoints
from umr_pin.retarget.qp import FLAG_TRUST_REGION
from umr_pin.retarget.smoothness import VelocitySmoothness
from umr_pin.retarget.step import FrameSolver, SolverSettings
from umr_pin.retarget.tracking import NormalTracking, PointTracking


@pytest.fixture(scope="module")
def g1(g1_urdf):
    return pin.buildModelFromUrdf(g1_urdf[0], pin.JointModelFreeFlyer())


@pytest.fixture
def scene(g1, rng):
    n = 300
    points = BoundPoints(rng.integers(1, g1.njoints, n), rng.normal(size=(n, 3)) * 0.05, rng.normal(size=(n, 3)))
    lim = JointLimits.from_model(g1)
    q_true = pin.neutral(g1)
    q_true[2] = 0.8
    q_true[7:] = np.clip(rng.normal(scale=0.4, size=g1.nq - 7), lim.lower[7:] + 0.05, lim.upper[7:] - 0.05)
    q_true[3:7] = pin.Quaternion(pin.exp3(np.array([0.1, -0.05, 0.3]))).coeffs()
    return points, lim, q_true


def test_recovers_a_known_pose(g1, scene):
    points, lim, q_true = scene
    kin = points.evaluate(g1, g1.createData(), q_true)
    blocks = [PointTracking(points, np.arange(len(points)), kin.positions, cost=10.0),
              NormalTracking(points, np.arange(len(points)), kin.normals, cost=1.0)]
    solver = FrameSolver(g1, lim)
    q0 = pin.neutral(g1)
    q0[2] = 0.8
    res = solver.solve(q0, blocks, points=points, first=True)
    assert res.iterations <= 15 and res.flags & FLAG_TRUST_REGION  # the first steps are long
    assert res.cost < 1e-8
    err = np.linalg.norm(pin.difference(g1, q_true, res.q))
    assert err < 1e-3
    # one more single-iteration frame from the answer stays there
    again = solver.solve(res.q, blocks + [VelocitySmoothness(res.q)], points=points)
    assert again.iterations == 1 and np.linalg.norm(pin.difference(g1, res.q, again.q)) < 1e-4


def test_floor_and_limits_hold(g1, scene):
    points, lim, q_true = scene
    data = g1.createData()
    kin = points.evaluate(g1, data, q_true)
    targets = kin.positions - np.array([0.0, 0.0, 0.5])  # half a metre into the floor
    tracking = PointTracking(points, np.arange(len(points)), targets, cost=10.0)
    floor = FloorPoints(points, z_floor=0.0, max_rows=128)
    solver = FrameSolver(g1, lim, SolverSettings(first_iters=10))
    res = solver.solve(q_true, [tracking], [floor], points=points, first=True)
    z = points.evaluate(g1, data, res.q).positions[:, 2]
    assert z.min() > -2e-3  # linearised rows: second-order error only
    assert res.q[2] < q_true[2] - 0.2  # it still moved down towards the targets
    assert np.all(res.q[7:] >= lim.lower[7:] - 1e-12) and np.all(res.q[7:] <= lim.upper[7:] + 1e-12)
    np.testing.assert_allclose(np.linalg.norm(res.q[3:7]), 1.0, atol=1e-12)
