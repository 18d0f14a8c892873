"""Velocity / acceleration smoothness over joints and root: known answers and finite differences."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from umr_pin.retarget.smoothness import (
    AccelerationSmoothness,
    VelocitySmoothness,
    dof_weights,
)


@pytest.fixture(scope="module")
def g1(g1_urdf):
    return pin.buildModelFromUrdf(g1_urdf[0], pin.JointModelFreeFlyer())  # kinematics only: no meshes


def test_known_answer_constant_velocity(g1, rng):
    data = g1.createData()
    q0 = pin.randomConfiguration(g1, -np.ones(g1.nq), np.ones(g1.nq))
    v = rng.normal(size=g1.nv) * 0.1
    q1 = pin.integrate(g1, q0, v)
    q2 = pin.integrate(g1, q1, v)
    w = dof_weights(g1, joints=1.0, root_translation=4.0, root_rotation=9.0)
    r, _ = VelocitySmoothness(q1, w).residual(g1, data, q2)
    np.testing.assert_allclose(r, np.sqrt(w) * v, atol=1e-10)  # root included
    ra, _ = AccelerationSmoothness(q1, w, q_prev2=q0).residual(g1, data, q2)
    np.testing.assert_allclose(ra, 0.0, atol=1e-10)  # constant twist: no acceleration


def test_finite_differences(g1, rng, fd_jacobian):
    data = g1.createData()
    qs = [pin.randomConfiguration(g1, -np.ones(g1.nq), np.ones(g1.nq)) for _ in range(3)]
    w = dof_weights(g1, 1.0, 2.0, 3.0)
    for block in (VelocitySmoothness(qs[1], w), AccelerationSmoothness(qs[1], w, q_prev2=qs[0])):
        _, J = block.residual(g1, data, qs[2])
        J_fd = fd_jacobian(lambda x, b=block: b.residual(g1, data, x)[0], qs[2],
                           plus=lambda a, d: pin.integrate(g1, a, d), ndx=g1.nv)
        np.testing.assert_allclose(J, J_fd, atol=1e-6)
        assert np.abs(J[:6, :6] - np.diag(np.sqrt(block.cost * w[:6]))).max() > 1e-3  # root is not identity
