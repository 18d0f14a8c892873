"""SelfContactPairs: one-sided clearance, two-sided contact, finite differences."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from umr_pin.errors import InputError
from umr_pin.retarget.points import BoundPoints
from umr_pin.retarget.self_contact import TOUCH_EPS, SelfContactPairs


@pytest.fixture(scope="module")
def g1(g1_urdf):
    return pin.buildModelFromUrdf(g1_urdf[0], pin.JointModelFreeFlyer())  # kinematics only: no meshes


@pytest.fixture
def setup(g1, rng):
    points = BoundPoints(rng.integers(1, g1.njoints, 12), rng.normal(size=(12, 3)) * 0.1, rng.normal(size=(12, 3)))
    q = pin.randomConfiguration(g1, -np.ones(g1.nq), np.ones(g1.nq))
    data = g1.createData()
    kin = points.evaluate(g1, data, q)
    pairs = np.array([[0, 1], [2, 3], [4, 5], [6, 7]])
    d = np.linalg.norm(kin.positions[pairs[:, 0]] - kin.positions[pairs[:, 1]], axis=1)
    return g1, data, points, q, pairs, d


def test_activation(setup):
    model, data, points, q, pairs, d = setup
    # pair 0: source farther than robot -> active (clearance violated)
    # pair 1: source nearer than robot and apart -> inactive (one-sided)
    # pair 2: source touching -> active, two-sided, pulls together
    # pair 3: source farther by 0 -> inactive boundary: d == d_src is not < d_src
    near = max(d[1] - 0.05, 0.5 * d[1])  # nearer than the robot's pair, still apart in the source
    assert near >= TOUCH_EPS, d[1]  # the premise of pair 1 (the seeded pose has it)
    d_src = np.array([d[0] + 0.05, near, 0.0, d[3]])
    block = SelfContactPairs(points, pairs, d_src, weights=[1.0, 1.0, 0.5, 1.0])
    r, J = block.residual(model, data, q)
    np.testing.assert_allclose(r[0], np.sqrt(500.0) * -0.05, atol=1e-12)
    assert r[1] == 0.0 and not J[1].any()
    np.testing.assert_allclose(r[2], np.sqrt(250.0) * d[2], atol=1e-12)
    assert r[2] > 0.0  # minimising it brings the points together
    assert r[3] == 0.0


def test_finite_differences(setup, fd_jacobian):
    model, data, points, q, pairs, d = setup
    block = SelfContactPairs(points, pairs, np.array([d[0] + 0.1, 0.0, 0.005, d[3] + 0.2]),
                             weights=[1.0, 0.3, 0.7, 0.1])
    r, J = block.residual(model, data, q)
    assert np.all(r != 0.0)
    J_fd = fd_jacobian(lambda x: block.residual(model, data, x)[0], q,
                       plus=lambda a, dd: pin.integrate(model, a, dd), ndx=model.nv)
    np.testing.assert_allclose(J, J_fd, atol=1e-6 * max(1.0, np.abs(J).max()))


def test_coincident_points_use_source_direction(g1, rng):
    data = g1.createData()
    points = BoundPoints(np.array([5, 5]), np.array([[0.0, 0.0, 0.1]] * 2), np.ones((2, 3)))
    q = pin.neutral(g1)
    block = SelfContactPairs(points, [[0, 1]], [0.0], source_directions=[[0.0, 0.0, 1.0]])
    kin = points.evaluate(g1, data, q)
    r, J = block.residual(g1, data, q)
    assert r[0] == 0.0 and np.all(np.isfinite(J))
    np.testing.assert_allclose(J[0], 0.0, atol=1e-12)  # same link: J_a - J_b = 0 whatever the direction
    with pytest.raises(InputError, match="source_distances"):
        SelfContactPairs(points, [[0, 1]], [-1.0])
    assert kin.positions.shape == (2, 3)
