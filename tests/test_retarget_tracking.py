"""PointTracking / NormalTracking: known values, row scaling by sqrt(cost) and finite differences."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from umr_pin.errors import InputError
from umr_pin.retarget.blocks import stack_residuals
from umr_pin.retarget.points import BoundPoints
from umr_pin.retarget.tracking import NormalTracking, PointTracking


@pytest.fixture(scope="module")
def g1(g1_urdf):
    return pin.buildModelFromUrdf(g1_urdf[0], pin.JointModelFreeFlyer())  # kinematics only: no meshes


@pytest.fixture
def setup(g1, rng):
    points = BoundPoints(rng.integers(1, g1.njoints, 30), rng.normal(size=(30, 3)) * 0.1, rng.normal(size=(30, 3)))
    q = pin.randomConfiguration(g1, -np.ones(g1.nq), np.ones(g1.nq))
    return g1, g1.createData(), points, q


def test_values_and_scaling(setup, rng):
    model, data, points, q = setup
    kin = points.evaluate(model, data, q)
    idx = np.array([2, 5, 9])
    offset = rng.normal(size=(3, 3))
    w = np.array([1.0, 4.0, 0.25])
    block = PointTracking(points, idx, kin.positions[idx] - offset, weights=w, cost=9.0)
    r, J = block.residual(model, data, q)
    np.testing.assert_allclose(r.reshape(3, 3), 3.0 * np.sqrt(w)[:, None] * offset, atol=1e-12)
    np.testing.assert_allclose(J.reshape(3, 3, -1), 3.0 * np.sqrt(w)[:, None, None] * kin.Jp[idx], atol=1e-12)
    # the shared-kinematics path gives the same rows
    r2, J2 = block.residual(model, data, q, kin)
    np.testing.assert_allclose(r2, r, atol=1e-14)
    np.testing.assert_allclose(J2, J, atol=1e-14)
    nblock = NormalTracking(points, idx, kin.normals[idx] * 2.0)  # targets are normalised
    rn, _ = nblock.residual(model, data, q)
    np.testing.assert_allclose(rn, 0.0, atol=1e-12)


def test_finite_differences(setup, rng, fd_jacobian):
    model, data, points, q = setup
    idx = np.arange(0, 30, 3)
    blocks = [PointTracking(points, idx, rng.normal(size=(10, 3)), weights=rng.uniform(0.1, 5, 10), cost=20.0),
              NormalTracking(points, idx, rng.normal(size=(10, 3)), weights=rng.uniform(0.1, 5, 10), cost=5.0)]
    for b in blocks:
        _, J = b.residual(model, data, q)
        J_fd = fd_jacobian(lambda x, b=b: b.residual(model, data, x)[0], q,
                           plus=lambda a, d: pin.integrate(model, a, d), ndx=model.nv)
        np.testing.assert_allclose(J, J_fd, atol=1e-6 * max(1.0, np.abs(J).max()))
    r, J = stack_residuals(blocks, model, data, q)
    assert r.shape == (60,) and J.shape == (60, model.nv)


def test_validation(setup):
    points = setup[2]
    with pytest.raises(InputError, match="targets"):
        PointTracking(points, [0, 1], np.zeros((3, 3)))
    with pytest.raises(InputError, match="weights"):
        PointTracking(points, [0, 1], np.zeros((2, 3)), weights=[-1.0, 1.0])
    with pytest.raises(InputError, match="indices"):
        NormalTracking(points, [0, 99], np.ones((2, 3)))


def test_shared_kinematics_of_another_point_set_is_not_used(setup, rng):
    model, data, points, q = setup
    other = BoundPoints(points.joint_ids, points.local_positions + 0.05, points.local_normals)
    kin_other = other.evaluate(model, data, q)  # same length, different points
    block = PointTracking(points, np.arange(5), rng.normal(size=(5, 3)))
    r_own, _ = block.residual(model, data, q)
    r_shared, _ = block.residual(model, data, q, kin_other)
    np.testing.assert_allclose(r_shared, r_own, atol=1e-14)
