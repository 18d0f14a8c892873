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


def test_final_cost_off_returns_the_same_pose(g1, scene):
    points, lim, q_true = scene
    kin = points.evaluate(g1, g1.createData(), q_true)
    blocks = [PointTracking(points, np.arange(len(points)), kin.positions, cost=10.0)]
    q0 = pin.neutral(g1)
    q0[2] = 0.8
    full = FrameSolver(g1, lim).solve(q0, blocks, points=points, iters=2)
    short = FrameSolver(g1, lim).solve(q0, blocks, points=points, iters=2, final_cost=False)
    np.testing.assert_allclose(short.q, full.q, atol=1e-12)  # numpy reductions may differ in the last bit
    assert short.iterations == full.iterations == 2 and np.isnan(short.cost) and np.isfinite(full.cost)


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


def test_sequence_with_collision_rows_keeps_the_warm_start(registry_robot):
    # 30 frames of a sinusoidal G1 motion, every block and constraint on, one QP object warm across
    # frames: with ProxSuite's Ruiz preconditioner frozen at the first init this exact sequence had a
    # warm solve stall at the iteration limit (solve 40); the default settings must not.  (Recorded
    # with the retired CollisionChecker hulls; the robot's CollisionSet now gives the rows.)
    import coal

    from umr_pin.retarget.constraints import FloorCollision, SelfCollision
    from umr_pin.retarget.smoothness import AccelerationSmoothness
    from umr_pin.robot.collision import CollisionSet

    rng = np.random.default_rng(0)
    robot = registry_robot("g1")
    model, collision = robot.model, robot.collision_model
    data = model.createData()
    lim = JointLimits.from_model(model)

    def hull_points(n):
        joints, pos = [], []
        for go in collision.geometryObjects:
            g = go.geometry
            if isinstance(g, coal.BVHModelBase):
                g.buildConvexHull(False, "Qt")
                verts = np.array(g.convex.points())
            else:
                verts = rng.normal(size=(20, 3)) * 0.02
            pos.append(verts @ go.placement.rotation.T + go.placement.translation)
            joints.append(np.full(len(verts), go.parentJoint))
        pos, joints = np.concatenate(pos), np.concatenate(joints)
        pick = rng.choice(len(pos), size=n, replace=len(pos) < n)
        return BoundPoints(joints[pick], pos[pick], rng.normal(size=(n, 3)))

    sel, every = hull_points(456), hull_points(4096)
    cset = CollisionSet(robot)
    q0 = pin.neutral(model)
    amp, phase = rng.uniform(0.1, 0.5, model.nq - 7), rng.uniform(0, 2 * np.pi, model.nq - 7)
    frames = []
    for t in range(30):
        q = q0.copy()
        q[7:] = np.clip(amp * np.sin(2 * np.pi * t / 40 + phase), lim.lower[7:], lim.upper[7:])
        q[0] = 0.01 * t
        pin.forwardKinematics(model, data, q)
        q[2] = 0.79 - min(0.0, every.positions(data)[:, 2].min() - 0.79)
        frames.append(q)
    solver = FrameSolver(model, lim)
    cons = [FloorPoints(every), FloorCollision(cset), SelfCollision(cset)]
    q = q0.copy()
    q[2] = frames[0][2]
    hist, errors, flags = [], [], 0
    idx = np.arange(len(sel))
    for t in range(30):
        tg = sel.evaluate(model, data, frames[t])
        blocks = [PointTracking(sel, idx, tg.positions, weights=10.0), NormalTracking(sel, idx, tg.normals)]
        if hist:
            blocks.append(VelocitySmoothness(hist[-1]))
        if len(hist) > 1:
            blocks.append(AccelerationSmoothness(hist[-1], q_prev2=hist[-2]))
        res = solver.solve(q, blocks, cons, points=sel, first=(t == 0))
        q = res.q
        hist.append(q)
        flags |= res.flags
        errors.append(np.linalg.norm(sel.evaluate(model, data, q).positions - tg.positions, axis=1).mean())
    # no stalled warm solve (a warm solve redone cold for its multiplier signs is not a stall)
    assert solver.qp.stats["warm_failures"] == solver.qp.stats["sign_failures"]
    assert not flags & 1
    assert np.mean(errors[1:]) < 0.02  # metres: one GN step per frame follows the motion


def test_kinematics_reuse_is_exact(g1, scene, rng):
    points, lim, q_true = scene
    solver = FrameSolver(g1, lim)
    k1 = solver.kinematics(q_true, points)
    assert solver.kinematics(q_true.copy(), points) is k1  # same q: reused
    q2 = pin.integrate(g1, q_true, rng.normal(scale=1e-3, size=g1.nv))
    k2 = solver.kinematics(q2, points)
    assert k2 is not k1
    fresh = points.evaluate(g1, g1.createData(), q2)
    np.testing.assert_allclose(k2.Jp, fresh.Jp, atol=1e-14)
    # the data left behind is at the requested q even on a cache hit
    pin.forwardKinematics(g1, solver.data, q_true)  # something else moved the workspace
    assert solver.kinematics(q2, points) is k2
    expected = g1.createData()
    pin.computeJointJacobians(g1, expected, q2)
    np.testing.assert_allclose(solver.data.oMi[5].translation, expected.oMi[5].translation, atol=1e-14)
    np.testing.assert_allclose(solver.data.J, expected.J, atol=1e-14)


def test_a_frame_does_not_end_inside_the_rows_it_did_not_have(g1, scene):
    """Rows kept over a frame's iterations (read at its warm start) miss a point that was above the
    floor band there: one long step (15 cm down, cost_tol 10 makes it the last) puts it 5 cm into
    the floor.  The feasibility test reads the rows at the last iterate and takes the smallest step
    back inside them (the rotation it may use costs a second one); the rows it read last are those
    the next frame, warm-started there, keeps."""
    from umr_pin.retarget.qp import QPSettings
    from umr_pin.retarget.retargeter import _OncePerFrame

    points, lim, q_true = scene
    data = g1.createData()
    z0 = points.evaluate(g1, data, q_true).positions[:, 2]
    q_start = q_true.copy()
    q_start[2] += 0.1 - z0.min()  # the lowest point 10 cm up, above the 5 cm band
    kin = points.evaluate(g1, data, q_start)
    tracking = PointTracking(points, np.arange(len(points)), kin.positions - np.array([0.0, 0.0, 0.15]), cost=10.0)
    out = {}
    for tol, extra in ((np.inf, 0), (1e-3, 2)):
        floor = _OncePerFrame(FloorPoints(points, z_floor=0.0, band=0.05, max_rows=128))
        settings = SolverSettings(iters=1, cost_tol=10.0, feasibility_tol=tol, feasibility_iters=extra,
                                  qp=QPSettings())
        res = FrameSolver(g1, lim, settings).solve(q_start, [tracking], [floor], points=points)
        out[tol] = (res, points.evaluate(g1, data, res.q).positions[:, 2].min(), floor)
    res, low, _ = out[np.inf]
    assert res.iterations == 1 and low < -0.04  # the 15 cm root step, no row held it
    res, low, floor = out[1e-3]
    assert 1 < res.iterations <= 3 and -1e-3 < low < 2e-3  # back on the floor, not lifted off it
    # the rows read at the last iterate stay for a frame warm-started there, and only for it
    kept = floor._at
    np.testing.assert_array_equal(kept[0], res.q)
    floor.start(res.q.copy())
    assert floor._at is kept
    fresh = FloorPoints(points, z_floor=0.0, band=0.05, max_rows=128).rows(g1, data, res.q)
    np.testing.assert_array_equal(floor.rows(g1, data, res.q).lower, fresh.lower)
    q_other = res.q.copy()
    q_other[0] += 1e-9
    floor.start(q_other)
    assert floor._at is None


def test_feasibility_settings_are_checked():
    from umr_pin.errors import ConfigError

    with pytest.raises(ConfigError, match="feasibility_tol"):
        SolverSettings(feasibility_tol=0.0)
    with pytest.raises(ConfigError, match="feasibility_iters"):
        SolverSettings(feasibility_iters=-1)


def test_a_trust_region_step_makes_cached_rows_read_again(g1, scene):
    """Rows cached at a frame's first iterate miss what a long step brings close: after every step
    the trust region cut, the solver has them re-read (and not after a short one)."""
    from umr_pin.retarget.constraints import ConstraintRows

    points, lim, q_true = scene
    kin = points.evaluate(g1, g1.createData(), q_true)
    tracking = PointTracking(points, np.arange(len(points)), kin.positions, cost=10.0)

    class Cached:
        resets = 0

        def rows(self, model, data, q, kin=None):
            return ConstraintRows.empty(model.nv, "cached")

        def reset(self):
            self.resets += 1

    q0 = pin.neutral(g1)
    q0[2] = 0.8
    out = []
    for start in (q0, q_true):  # far from the answer (long steps), at it (short ones)
        cached = Cached()
        res = FrameSolver(g1, lim, SolverSettings(iters=3, cost_tol=1e-12)).solve(start, [tracking], [cached],
                                                                               points=points)
        out.append((res, cached.resets))
    (far, far_resets), (near, near_resets) = out
    assert far.flags & FLAG_TRUST_REGION and far_resets == far.iterations == 3
    assert not near.flags & FLAG_TRUST_REGION and near_resets == 0
