"""GroundContact / GroundAnchors / NoSlipRows: row values and finite differences."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from umr_pin.errors import InputError
from umr_pin.retarget.ground import GroundAnchors, GroundContact, NoSlipRows
from umr_pin.retarget.points import BoundPoints


@pytest.fixture(scope="module")
def g1(g1_urdf):
    return pin.buildModelFromUrdf(g1_urdf[0], pin.JointModelFreeFlyer())  # kinematics only: no meshes


def test_contact_rows_are_z_only(g1, rng, fd_jacobian):
    data = g1.createData()
    points = BoundPoints(rng.integers(1, g1.njoints, 20), rng.normal(size=(20, 3)) * 0.1, rng.normal(size=(20, 3)))
    q = pin.randomConfiguration(g1, -np.ones(g1.nq), np.ones(g1.nq))
    kin = points.evaluate(g1, data, q)
    idx = np.array([1, 4, 6, 11])
    s = np.array([1.0, 0.5, 0.05, 0.8])
    block = GroundContact(points, idx, np.zeros(4), weights=s**2)  # reference: row scale 10 s
    r, J = block.residual(g1, data, q, kin)
    np.testing.assert_allclose(r, 10.0 * s * kin.positions[idx, 2], atol=1e-12)
    np.testing.assert_allclose(J, 10.0 * s[:, None] * kin.Jp[idx, 2], atol=1e-12)
    J_fd = fd_jacobian(lambda x: block.residual(g1, data, x)[0], q,
                       plus=lambda a, d: pin.integrate(g1, a, d), ndx=g1.nv)
    np.testing.assert_allclose(J, J_fd, atol=1e-6 * max(1.0, np.abs(J).max()))


def test_anchors(g1, rng, fd_jacobian):
    data = g1.createData()
    points = BoundPoints(rng.integers(1, g1.njoints, 10), rng.normal(size=(10, 3)) * 0.1, rng.normal(size=(10, 3)))
    q = pin.randomConfiguration(g1, -np.ones(g1.nq), np.ones(g1.nq))
    kin = points.evaluate(g1, data, q)
    anchors = kin.positions[[0, 3]] * np.array([1.0, 1.0, 0.0])
    block = GroundAnchors(points, [0, 3], anchors, weights=[1.0, 0.25])
    r, J = block.residual(g1, data, q)
    expected = np.sqrt(25.0 * np.array([1.0, 0.25]))[:, None] * (kin.positions[[0, 3]] - anchors)
    np.testing.assert_allclose(r.reshape(2, 3), expected, atol=1e-12)
    assert np.allclose(r.reshape(2, 3)[:, :2], 0.0)  # the anchor only pins z here (x, y from the point)
    J_fd = fd_jacobian(lambda x: block.residual(g1, data, x)[0], q,
                       plus=lambda a, d: pin.integrate(g1, a, d), ndx=g1.nv)
    np.testing.assert_allclose(J, J_fd, atol=1e-6 * max(1.0, np.abs(J).max()))


def test_no_slip_rows_hold_xy_with_exact_jacobians_and_a_few_points_per_link(g1, rng, fd_jacobian):
    data = g1.createData()
    # 12 points on joint 5, 3 on joint 9
    jid = np.array([5] * 12 + [9] * 3)
    points = BoundPoints(jid, rng.normal(size=(15, 3)) * 0.1, rng.normal(size=(15, 3)))
    q = pin.randomConfiguration(g1, -np.ones(g1.nq), np.ones(g1.nq))
    kin = points.evaluate(g1, data, q)
    anchors = kin.positions + np.array([0.01, -0.02, 0.3])  # z is not read
    block = NoSlipRows(points, np.arange(15), anchors, tol=0.001, per_link=4)
    assert len(block.index) == 4 + 3  # spread subset of joint 5, every point of joint 9
    assert set(block.index[block.index >= 12].tolist()) == {12, 13, 14}
    rows = block.rows(g1, data, q, kin)
    assert len(rows) == 2 * 7 and rows.name == "no_slip" and rows.relaxable
    gap = np.tile([0.01, -0.02], 7)
    np.testing.assert_allclose(rows.lower, gap - 0.001, atol=1e-12)
    np.testing.assert_allclose(rows.upper, gap + 0.001, atol=1e-12)
    # the row matrix is d(p_xy)/d dq of the held points (finite differences through integrate)
    J_fd = fd_jacobian(lambda x: points.evaluate(g1, data, x).positions[block.index][:, :2].reshape(-1), q,
                       plus=lambda a, d: pin.integrate(g1, a, d), ndx=g1.nv)
    np.testing.assert_allclose(rows.A, J_fd, atol=1e-6 * max(1.0, np.abs(rows.A).max()))
    # satisfied at the anchors themselves: dq = 0 lies inside every band
    at = NoSlipRows(points, np.arange(15), kin.positions, tol=0.001).rows(g1, data, q, kin)
    assert at.violation(np.zeros(g1.nv)) == 0.0
    assert len(NoSlipRows(points, np.zeros(0, np.int64), np.zeros((0, 3))).rows(g1, data, q, kin)) == 0
    # the band test from placements: inside at the start, the largest x / y excess after a shift
    pin.forwardKinematics(g1, data, q)
    assert NoSlipRows(points, np.arange(15), kin.positions, tol=0.001).violation(data) == pytest.approx(-0.001, abs=1e-12)
    assert block.violation(data) == pytest.approx(0.02 - 0.001, abs=1e-12)  # start is 2 cm off in y



def test_no_slip_rows_take_one_band_per_point(g1, rng):
    """A (K,) ``tol`` (the slip bounds) follows the points the spread keeps, into the rows' bounds,
    the band test and the first-n restriction; a wrong shape or a negative width is an InputError."""
    data = g1.createData()
    jid = np.array([5] * 12 + [9] * 3)
    points = BoundPoints(jid, rng.normal(size=(15, 3)) * 0.1, rng.normal(size=(15, 3)))
    q = pin.randomConfiguration(g1, -np.ones(g1.nq), np.ones(g1.nq))
    kin = points.evaluate(g1, data, q)
    tol = 0.001 * (1.0 + np.arange(15))  # point i: (i + 1) mm
    start = kin.positions + np.array([0.0, 0.05, 0.0])
    block = NoSlipRows(points, np.arange(15), start, tol=tol, per_link=4)
    np.testing.assert_allclose(block.tol, 0.001 * (1.0 + block.index))
    rows = block.rows(g1, data, q, kin)
    half = np.repeat(block.tol, 2)
    gap = np.tile([0.0, 0.05], len(block.index))
    np.testing.assert_allclose(rows.lower, gap - half, atol=1e-12)
    np.testing.assert_allclose(rows.upper, gap + half, atol=1e-12)
    pin.forwardKinematics(g1, data, q)
    # every kept point is 5 cm off in y: the worst excess is over the narrowest kept band
    assert block.violation(data) == pytest.approx(0.05 - block.tol.min(), abs=1e-12)
    from umr_pin.retarget.retargeter import _first_points
    head = _first_points(block, 3)
    np.testing.assert_array_equal(head.tol, block.tol[:3])
    with pytest.raises(InputError, match="tol must be a scalar or"):
        NoSlipRows(points, np.arange(15), start, tol=np.ones(3))
    with pytest.raises(InputError, match="finite and >= 0"):
        NoSlipRows(points, np.arange(15), start, tol=-tol)

def test_no_slip_spread_memo_gives_the_same_points(rng):
    jid = np.array([5] * 12 + [9] * 7)
    points = BoundPoints(jid, rng.normal(size=(19, 3)) * 0.1, rng.normal(size=(19, 3)))
    start = rng.normal(size=(19, 3))
    memo: dict = {}
    plain = NoSlipRows(points, np.arange(19), start, per_link=4)
    first = NoSlipRows(points, np.arange(19), start, per_link=4, memo=memo)
    assert len(memo) == 2  # one spread per link with more than per_link points
    again = NoSlipRows(points, np.arange(19), start + 1.0, per_link=4, memo=memo)
    np.testing.assert_array_equal(first.index, plain.index)
    np.testing.assert_array_equal(again.index, plain.index)
    np.testing.assert_array_equal(again.start, start[plain.index] + 1.0)
    other = NoSlipRows(points, np.arange(1, 19), start[1:], per_link=4, memo=memo)  # another held set
    np.testing.assert_array_equal(other.index, NoSlipRows(points, np.arange(1, 19), start[1:], per_link=4).index)
    assert len(memo) == 3


def _foot_and_body_points(g1, rng):
    """(data, 46 points: 6 on the left foot then 40 anywhere, neutral q, their positions there)."""
    data = g1.createData()
    foot = g1.getJointId("left_ankle_roll_joint")
    jid = np.concatenate([np.full(6, foot), rng.integers(1, g1.njoints, 40)])
    points = BoundPoints(jid, rng.normal(size=(46, 3)) * 0.05, rng.normal(size=(46, 3)))
    q0 = pin.neutral(g1)
    return data, points, q0, points.evaluate(g1, data, q0).positions


def test_no_slip_rows_hold_the_points_against_a_pull_in_the_solver(g1, rng):
    from umr_pin.retarget.step import FrameSolver
    from umr_pin.retarget.tracking import PointTracking

    data, points, q0, p0 = _foot_and_body_points(g1, rng)
    pull = PointTracking(points, np.arange(46), p0 + np.array([0.05, 0.03, 0.0]), cost=10.0)
    held = np.arange(6)
    moved = {}
    for hold in (False, True):
        rows = [NoSlipRows(points, held, p0[held], tol=0.001, per_link=6)] if hold else []
        res = FrameSolver(g1).solve(q0, [pull], rows, points=points, iters=3)
        p = points.evaluate(g1, data, res.q).positions
        moved[hold] = np.linalg.norm(p[held, :2] - p0[held, :2], axis=1).max()
    assert moved[False] > 0.02  # the pull drags the foot points
    assert moved[True] <= 0.0015  # held within tol (plus linearisation error)


def test_anchor_tracker_keeps_targets_while_anchored():
    from umr_pin.retarget.ground import AnchorTracker

    tr = AnchorTracker(z_floor=0.01)
    a0 = tr.update([3, 7], np.array([[1.0, 2.0, 0.3], [4.0, 5.0, 0.2]]))
    np.testing.assert_allclose(a0, [[1.0, 2.0, 0.01], [4.0, 5.0, 0.01]])
    # point 3 stays (its anchor does not follow the robot), 7 leaves, 9 enters
    a1 = tr.update([9, 3], np.array([[0.5, 0.5, 0.0], [1.3, 2.2, 0.0]]))
    np.testing.assert_allclose(a1, [[0.5, 0.5, 0.01], [1.0, 2.0, 0.01]])
    assert set(tr.anchors) == {3, 9}
    # 7 re-enters: a fresh anchor at the current point
    a2 = tr.update([7], np.array([[6.0, 6.0, 1.0]]))
    np.testing.assert_allclose(a2, [[6.0, 6.0, 0.01]])
    # with target heights: the target, but never above the point's current height nor below the floor
    a3 = tr.update([1, 2, 4], np.array([[0.0, 0.0, 0.02], [0.0, 0.0, 0.08], [0.0, 0.0, 0.005]]),
                   heights=np.array([0.04, 0.04, 0.04]))
    np.testing.assert_allclose(a3[:, 2], [0.02, 0.04, 0.01])
    tr.reset()
    assert tr.anchors == {}


def test_anchor_is_renewed_when_its_source_point_creeps_past_the_drift():
    from umr_pin.retarget.ground import AnchorTracker

    tr = AnchorTracker(drift=0.02)
    robot = lambda x: np.array([[x, 0.0, 0.0]])
    np.testing.assert_allclose(tr.update([0], robot(0.0), robot(1.0)), [[0.0, 0.0, 0.0]])
    # the source creeps 1.5 cm: the anchor holds while the robot point is dragged along
    np.testing.assert_allclose(tr.update([0], robot(0.01), robot(1.015)), [[0.0, 0.0, 0.0]])
    # 2.5 cm from where the anchor was set: renewed at the robot's current position
    np.testing.assert_allclose(tr.update([0], robot(0.02), robot(1.025)), [[0.02, 0.0, 0.0]])
    # measured again from the renewal
    np.testing.assert_allclose(tr.update([0], robot(0.03), robot(1.04)), [[0.02, 0.0, 0.0]])
    # without source positions (or drift = inf) an anchor is never renewed
    assert np.allclose(AnchorTracker(drift=0.02).update([0], robot(0.5)), [[0.5, 0.0, 0.0]])


def test_anchor_tracker_matches_the_per_point_rule_on_random_sets(rng):
    """The vectorised tracker against the rule written point by point (module docstring): random
    anchored sets entering and leaving, creeping sources, some frames without heights."""
    from umr_pin.retarget.ground import AnchorTracker

    tr = AnchorTracker(z_floor=0.02, drift=0.05)
    anchors, sources = {}, {}
    for t in range(60):
        active = np.sort(rng.choice(30, size=rng.integers(0, 20), replace=False))
        cur, src = rng.normal(size=(len(active), 3)), rng.normal(scale=0.03, size=(len(active), 3))
        heights = rng.uniform(0, 0.05, size=len(active)) if t % 3 else None
        for i in [i for i in anchors if i not in set(active.tolist())]:
            del anchors[i], sources[i]
        want = np.empty((len(active), 3))
        for k, i in enumerate(active.tolist()):
            if i not in anchors or np.linalg.norm(src[k, :2] - sources[i]) > 0.05:
                z = 0.02 if heights is None else max(0.02, min(heights[k], cur[k, 2]))
                anchors[i] = np.array([*cur[k, :2], z])
                sources[i] = src[k, :2]
            want[k] = anchors[i]
        np.testing.assert_array_equal(tr.update(active[::-1], cur[::-1], src[::-1],
                                                None if heights is None else heights[::-1]), want[::-1])
        assert set(tr.anchors) == set(anchors)


def test_solver_does_not_stop_early_while_a_long_step_drags_a_held_foot(g1, rng):
    """The no-slip rows hold the LINEARISED motion: after one long step (a 14 cm pull and a turn)
    the held points are out of their band, which the cost test alone would accept (cost_tol 10:
    every step is a "small gain").  hold_tol keeps iterating until they are back."""
    from umr_pin.retarget.constraints import ConstraintRows
    from umr_pin.retarget.qp import QPSettings
    from umr_pin.retarget.step import FrameSolver, SolverSettings
    from umr_pin.retarget.tracking import PointTracking

    data, points, q0, p0 = _foot_and_body_points(g1, rng)
    turn = pin.utils.rotate("z", 0.2)
    pull = PointTracking(points, np.arange(6, 46), p0[6:] @ turn.T + np.array([0.1, 0.1, 0.0]), cost=10.0)
    held = NoSlipRows(points, np.arange(6), p0[:6], tol=0.001, per_link=6)

    class Cached:  # a block that keeps its rows over a frame's iterations (as the retargeter's)
        resets = 0

        def rows(self, model, data, q, kin=None):
            return ConstraintRows.empty(model.nv, "cached")

        def reset(self):
            self.resets += 1

    out = {}
    for tol in (np.inf, 1e-4):
        # no trust region: its long steps also make the cached rows re-read (counted below)
        settings = SolverSettings(iters=6, cost_tol=10.0, hold_tol=tol, qp=QPSettings(trust_radius=np.inf))
        cached = Cached()
        res = FrameSolver(g1, settings=settings).solve(q0, [pull], [held, cached], points=points)
        pin.forwardKinematics(g1, data, res.q)
        out[tol] = (res.iterations, held.violation(data), cached.resets)
    assert out[np.inf][:3:2] == (1, 0) and out[np.inf][1] > 1e-3  # one step, the foot dragged out of its band
    assert out[1e-4][0] > 1 and out[1e-4][1] <= 1e-4, out
    assert out[1e-4][2] == out[1e-4][0] - 1  # the cached rows re-read before every extra iteration
