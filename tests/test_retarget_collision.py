"""Distances for the QP from the robot's CollisionSet: broad phases, numbering, floor witnesses, linearisation."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from umr_pin.retarget.collision import floor_distances, self_distances


@pytest.fixture(scope="module")
def g1(registry_robot):
    from umr_pin.robot.collision import CollisionSet

    robot = registry_robot("g1")
    return robot, CollisionSet(robot)


def crouched_q(model, rng, z=0.55):
    # numpy's rng, not pin.randomConfiguration (Pinocchio's global RNG makes the pose depend on test order)
    lo = np.maximum(model.lowerPositionLimit[7:], -0.8)
    hi = np.minimum(model.upperPositionLimit[7:], 0.8)
    q = pin.neutral(model)
    q[7:] = rng.uniform(lo, hi)
    q[:3] = [0.0, 0.0, z]
    return q


def test_floor_broad_phase_and_witnesses(g1, rng):
    robot, cs = g1
    for z_floor in (0.0, 0.1):
        q = crouched_q(robot.model, rng)
        full = cs.floor_distances(q, floor_z=z_floor)
        D = floor_distances(cs, q, z_floor, threshold=0.1)
        expect = np.flatnonzero(full.phi < 0.1)
        assert len(expect) and set(D.pair_index.tolist()) == set(expect.tolist())
        np.testing.assert_allclose(D.phi, full.phi[D.pair_index])
        np.testing.assert_allclose(D.witness1[:, 2] - z_floor, D.phi, atol=1e-9)  # lowest point's height
        assert np.all(D.witness2[:, 2] == z_floor) and np.all(D.joint2 == 0)
        assert np.array_equal(D.joint1, cs.joint_ids[D.pair_index])


def test_self_pairs_are_numbered_after_the_objects(g1, rng):
    robot, cs = g1
    q = crouched_q(robot.model, rng)
    near = self_distances(cs, q, threshold=0.1)
    every = self_distances(cs, q, threshold=np.inf)
    expect = set(every.pair_index[every.phi < 0.1].tolist())
    assert set(near.pair_index.tolist()) == expect and len(expect) > 0
    rows = near.pair_index - cs.n_objects
    assert np.array_equal(cs.joint_ids[cs.pairs[rows, 0]], near.joint1)
    assert np.array_equal(cs.joint_ids[cs.pairs[rows, 1]], near.joint2)


@pytest.mark.parametrize("kind", ["floor", "self"])
def test_linearisation_matches_small_steps(g1, rng, kind):
    robot, cs = g1
    model = robot.model
    data = model.createData()
    q = crouched_q(model, rng)
    fn = (lambda x: floor_distances(cs, x)) if kind == "floor" else (lambda x: self_distances(cs, x, np.inf))
    D = fn(q)
    pin.computeJointJacobians(model, data, q)
    A = D.jacobians(model, data)
    dq = rng.normal(size=model.nv)
    dq *= 1e-3 / np.linalg.norm(dq)
    D2 = fn(pin.integrate(model, q, dq))
    lookup = dict(zip(D2.pair_index.tolist(), D2.phi))
    sel = np.array([p in lookup for p in D.pair_index.tolist()])
    phi2 = np.array([lookup[p] for p in D.pair_index[sel].tolist()])
    assert np.abs(phi2 - D.phi[sel]).max() > 1e-5
    # coal's default GJK tolerance (1e-6 m): first order to a few micrometres for a 1 mm step
    np.testing.assert_allclose(D.phi[sel] + A[sel] @ dq, phi2, atol=5e-6)
