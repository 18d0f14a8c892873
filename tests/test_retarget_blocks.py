"""NormalEquations: J^T J and J^T r summed per joint equal the dense stacked rows."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from umr_pin.retarget.blocks import NormalEquations, normal_equations, stack_residuals
from umr_pin.retarget.ground import GroundAnchors, GroundContact
from umr_pin.retarget.points import BoundPoints
from umr_pin.retarget.self_contact import SelfContactPairs
from umr_pin.retarget.smoothness import VelocitySmoothness
from umr_pin.retarget.tracking import NormalTracking, PointTracking


@pytest.fixture(scope="module")
def g1(g1_urdf):
    return pin.buildModelFromUrdf(g1_urdf[0], pin.JointModelFreeFlyer())  # kinematics only: no meshes


def test_per_joint_sums_equal_the_dense_rows(g1, rng):
    data = g1.createData()
    points = BoundPoints(rng.integers(1, g1.njoints, 70), rng.normal(size=(70, 3)) * 0.1, rng.normal(size=(70, 3)))
    other = BoundPoints(rng.integers(1, g1.njoints, 9), rng.normal(size=(9, 3)) * 0.1, rng.normal(size=(9, 3)))
    q = pin.randomConfiguration(g1, -np.ones(g1.nq), np.ones(g1.nq))
    kin = points.evaluate(g1, data, q)
    q_prev = pin.randomConfiguration(g1, -np.ones(g1.nq), np.ones(g1.nq))
    jid = points.joint_ids
    same = [(i, j) for i in range(70) for j in range(i + 1, 70) if jid[i] == jid[j]][:3]
    pairs = np.vstack([rng.integers(0, 70, size=(40, 2)), np.tile([[4, 11]], (3, 1)), same])
    assert len(same) == 3
    blocks = [PointTracking(points, np.arange(0, 40), kin.positions[:40] + rng.normal(size=(40, 3)) * 0.05,
                            rng.uniform(0.5, 2.0, 40), cost=10.0),
              NormalTracking(points, np.arange(20, 60), rng.normal(size=(40, 3)), cost=2.0),
              GroundContact(points, np.array([3, 7, 50, 61]), np.zeros(4), rng.uniform(0.1, 1.0, 4)),
              GroundAnchors(points, np.array([1, 2]), kin.positions[[1, 2]] + 0.01),
              # a block on another point set (its own kinematics) and two dense blocks
              PointTracking(other, np.arange(len(other)), rng.normal(size=(len(other), 3)), cost=3.0),
              SelfContactPairs(points, np.array([[0, 69], [5, 30]]), np.array([0.0, 0.02]), 1.0, cost=50.0),
              # many pairs: joint pairs that repeat, both points on one joint, inactive ones
              SelfContactPairs(points, pairs, rng.uniform(0.0, 0.3, len(pairs)), rng.uniform(0.1, 1.0, len(pairs)),
                               cost=20.0),
              VelocitySmoothness(q_prev, cost=1.0)]
    r, J = stack_residuals(blocks, g1, data, q, kin)
    JtJ, Jtr, ss, rows = normal_equations(blocks, g1, data, q, kin)
    scale = np.abs(J.T @ J).max()
    np.testing.assert_allclose(JtJ, J.T @ J, atol=1e-12 * scale)
    np.testing.assert_allclose(Jtr, J.T @ r, atol=1e-12 * max(1.0, np.abs(J.T @ r).max()))
    assert ss == pytest.approx(float(r @ r), rel=1e-12) and rows == len(r)
    # without the shared kinematics every block evaluates its own points: same sums
    JtJ2, Jtr2, _, _ = normal_equations(blocks, g1, data, q, None)
    np.testing.assert_allclose(JtJ2, J.T @ J, atol=1e-12 * scale)
    # the cost needs no matrices: they are formed on first read only
    ne = NormalEquations(blocks, g1, data, q, kin)
    assert "_matrices" not in ne.__dict__ and ne.sum_squares == pytest.approx(ss)
    np.testing.assert_allclose(ne.JtJ, JtJ, atol=1e-12 * scale)
