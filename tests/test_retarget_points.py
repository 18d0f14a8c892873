"""BoundPoints: batched positions / normals / Jacobians against Pinocchio frames and finite differences."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from umr_pin.errors import InputError
from umr_pin.retarget.points import BoundPoints, world_point_jacobians


@pytest.fixture(scope="module")
def g1(g1_urdf):
    return pin.buildModelFromUrdf(g1_urdf[0], pin.JointModelFreeFlyer())  # kinematics only: no meshes


def random_points(model, n, rng):
    return BoundPoints(rng.integers(0, model.njoints, n), rng.normal(size=(n, 3)) * 0.1, rng.normal(size=(n, 3)))


def random_q(model, rng):
    q = pin.randomConfiguration(model, -np.ones(model.nq), np.ones(model.nq))
    q[:3] = rng.normal(size=3)
    return q


def test_matches_pinocchio_frames(g1, rng):
    model = pin.Model(g1)
    bp = random_points(model, 60, rng)
    fids = bp.add_frames(model)
    data = model.createData()
    q = random_q(model, rng)
    kin = bp.evaluate(model, data, q)
    pin.updateFramePlacements(model, data)
    for i, f in enumerate(fids):
        M = data.oMf[int(f)]
        np.testing.assert_allclose(kin.positions[i], M.translation, atol=1e-12)
        np.testing.assert_allclose(kin.normals[i], M.rotation @ bp.local_normals[i], atol=1e-12)
        J = pin.getFrameJacobian(model, data, int(f), pin.LOCAL_WORLD_ALIGNED)
        np.testing.assert_allclose(kin.Jp[i], J[:3], atol=1e-12)
        np.testing.assert_allclose(kin.Jn[i], -np.cross(kin.normals[i][:, None], J[3:], axis=0), atol=1e-12)


def test_large_sets_placed_joint_by_joint_match_pinocchio_frames(g1, rng):
    # from WORLD_BY_JOINT points on a whole set is transformed per joint, below in one batch
    from umr_pin.retarget.points import WORLD_BY_JOINT

    model = pin.Model(g1)
    bp = random_points(model, WORLD_BY_JOINT + 7, rng)
    fids = bp.add_frames(model)
    data = model.createData()
    kin = bp.evaluate(model, data, random_q(model, rng))
    pin.updateFramePlacements(model, data)
    for i in rng.choice(len(bp), 200, replace=False):
        M = data.oMf[int(fids[i])]
        np.testing.assert_allclose(kin.positions[i], M.translation, atol=1e-12)
        np.testing.assert_allclose(kin.normals[i], M.rotation @ bp.local_normals[i], atol=1e-12)
    np.testing.assert_allclose(bp.positions(data), kin.positions, atol=1e-13)
    np.testing.assert_allclose(bp.normals(data), kin.normals, atol=1e-13)


def test_below_is_a_superset_of_the_points_under_a_height_and_skips_far_links(g1, rng):
    model = pin.Model(g1)
    bp = random_points(model, 400, rng)
    data = model.createData()
    for _ in range(5):
        q = random_q(model, rng)
        pin.forwardKinematics(model, data, q)
        z = bp.positions(data)[:, 2]
        for h in np.quantile(z, [0.05, 0.3, 0.7]):
            nf = bp.below(data, h)
            got = nf.index
            assert np.all(np.diff(got) > 0)  # increasing, no duplicates
            assert set(np.flatnonzero(z < h)) <= set(got.tolist())
            np.testing.assert_allclose(nf.heights, z[got], atol=1e-13)
            # whole links: every point of a joint read, and the joint's lowest point
            assert set(got.tolist()) == set(np.flatnonzero(np.isin(bp.joint_ids, nf.joints)).tolist())
            for j, low in zip(nf.joints, nf.lowest):
                assert low == pytest.approx(z[bp.joint_ids == j].min(), abs=1e-13)
            if h == np.quantile(z, 0.05):
                assert len(got) < len(bp)  # the broad phase leaves the high links out
        assert len(bp.below(data, z.min() - 1.0).index) == 0
    # stored joint by joint (no sort needed) or not: the answer is in index order either way
    grouped = bp.subset(np.argsort(bp.joint_ids, kind="stable"))
    shuffled = bp.subset(rng.permutation(len(bp)))
    assert grouped._ordered and not shuffled._ordered
    for s in (grouped, shuffled):
        z = s.positions(data)[:, 2]
        nf = s.below(data, np.quantile(z, 0.5))
        assert np.all(np.diff(nf.index) > 0)
        assert set(np.flatnonzero(z < np.quantile(z, 0.5))) <= set(nf.index.tolist())
        np.testing.assert_allclose(nf.heights, z[nf.index], atol=1e-13)


def test_finite_differences_through_integrate(g1, rng, fd_jacobian):
    model = g1
    data = model.createData()
    bp = random_points(model, 12, rng)
    q = random_q(model, rng)
    kin = bp.evaluate(model, data, q)
    plus = lambda x, d: pin.integrate(model, x, d)

    def pos(x):
        pin.forwardKinematics(model, data, x)
        return bp.positions(data)

    def nrm(x):
        pin.forwardKinematics(model, data, x)
        return bp.normals(data)

    Jp_fd = fd_jacobian(pos, q, plus=plus, ndx=model.nv).reshape(12, 3, model.nv)
    Jn_fd = fd_jacobian(nrm, q, plus=plus, ndx=model.nv).reshape(12, 3, model.nv)
    np.testing.assert_allclose(kin.Jp, Jp_fd, atol=1e-6)
    np.testing.assert_allclose(kin.Jn, Jn_fd, atol=1e-6)
    # the normals are unit and the subset path gives the same rows
    np.testing.assert_allclose(np.linalg.norm(kin.normals, axis=1), 1.0, atol=1e-12)
    pin.computeJointJacobians(model, data, q)
    Jp_sub, Jn_sub = bp.jacobians(model, data, idx=np.array([3, 7]))
    np.testing.assert_allclose(Jp_sub, kin.Jp[[3, 7]], atol=1e-14)
    np.testing.assert_allclose(Jn_sub, kin.Jn[[3, 7]], atol=1e-14)


def test_heights_and_subsets_match_the_positions(g1, rng):
    data = g1.createData()
    bp = random_points(g1, 80, rng)
    kin = bp.evaluate(g1, data, random_q(g1, rng))
    np.testing.assert_allclose(bp.heights(data), kin.positions[:, 2], atol=1e-13)
    idx = np.array([70, 3, 3, 41, 12])  # unsorted, repeated: the subset path renumbers its joints
    np.testing.assert_allclose(bp.heights(data, idx), kin.positions[idx, 2], atol=1e-13)
    np.testing.assert_allclose(bp.positions(data, idx), kin.positions[idx], atol=1e-13)
    np.testing.assert_allclose(bp.normals(data, idx), kin.normals[idx], atol=1e-13)
    assert bp.heights(data, np.zeros(0, dtype=np.int64)).shape == (0,)


def test_world_point_jacobians_equal_bound_point_jacobians(g1, rng):
    data = g1.createData()
    bp = random_points(g1, 20, rng)
    kin = bp.evaluate(g1, data, random_q(g1, rng))
    J = world_point_jacobians(g1, data, bp.joint_ids, kin.positions)
    np.testing.assert_allclose(J, kin.Jp, atol=1e-13)


def test_validation():
    with pytest.raises(InputError, match="local_positions"):
        BoundPoints(np.zeros(2, int), np.zeros((3, 3)), np.ones((2, 3)))
    with pytest.raises(InputError, match="non-zero"):
        BoundPoints(np.zeros(1, int), np.zeros((1, 3)), np.zeros((1, 3)))
