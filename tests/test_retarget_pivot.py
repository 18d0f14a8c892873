"""Pivots: the floor point a planted link turns about (known answers), the 2-D affine map, the
height-only candidates of the ground map, and the Retargeter's pivot points on G1's foot."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pinocchio as pin
import pytest

from umr_pin.retarget.contacts import ground_map
from umr_pin.retarget.pivot import PULL, affine_2d, source_pivot
from umr_pin.retarget.retargeter import Retargeter
from umr_pin.retarget.settings import ContactSettings, RetargetSettings


def _foot(rng, n=12):
    """A 20 x 8 cm foot-like cloud of points 0-3 cm above the floor."""
    return np.column_stack([rng.uniform(0.0, 0.2, n), rng.uniform(-0.04, 0.04, n), rng.uniform(0.0, 0.03, n)])


def _turn(P, centre, angle, axis=(0.0, 0.0, 1.0)):
    R = pin.AngleAxis(angle, np.asarray(axis, dtype=float) / np.linalg.norm(axis)).matrix()
    return (P - centre) @ R.T + centre


def test_a_turn_on_the_ball_of_the_foot_has_its_centre_as_pivot(rng):
    P = _foot(rng)
    ball = np.array([0.18, 0.01, 0.0])
    cur = _turn(P, ball, 0.3)  # 17 degrees in a frame
    exact = source_pivot(P, cur, pull=1e-12)
    np.testing.assert_allclose(exact.xy, ball[:2], atol=1e-9)
    assert exact.step < 1e-9 and exact.z == pytest.approx(cur[:, 2].min())
    assert exact.reach == pytest.approx(np.min(np.linalg.norm(cur[:, :2] - ball[:2], axis=1)))
    # the default pull blends the centre with the lowest point: (s c + w x_low) / (s + w)
    s, w = 2.0 - 2.0 * np.cos(0.3), PULL
    x_low = cur[np.argmin(cur[:, 2]), :2]
    np.testing.assert_allclose(source_pivot(P, cur).xy, (s * ball[:2] + w * x_low) / (s + w), atol=1e-9)
    # beyond the last point (a turn on the toe tip): found there, its reach says how far
    tip = np.array([0.25, 0.0, 0.0])
    far = source_pivot(P, _turn(P, tip, -0.2), pull=1e-12)
    np.testing.assert_allclose(far.xy, tip[:2], atol=1e-9)
    assert far.reach > 0.04


def test_a_slide_moves_every_point_and_a_tilt_leaves_the_axis_still(rng):
    P = _foot(rng)
    slide = source_pivot(P, P + [0.006, -0.008, 0.0])
    assert slide.step == pytest.approx(0.01, abs=1e-9)  # a translation: every point moves 1 cm
    # heel lift about the toe edge x = 0.2 on the floor: the edge stays still, and the pull picks
    # the point of it nearest the lowest point (the one on the edge)
    P[0] = [0.2, 0.01, 0.0]
    tilt = _turn(P, np.array([0.2, 0.0, 0.0]), 0.15, axis=(0.0, 1.0, 0.0))
    piv = source_pivot(P, tilt)
    assert piv.z == pytest.approx(0.0, abs=1e-12) and piv.step < 1e-9
    np.testing.assert_allclose(piv.xy, [0.2, 0.01], atol=1e-9)


def test_too_few_or_collinear_points_have_no_pivot(rng):
    P = _foot(rng)
    assert source_pivot(P[:2], P[:2] + 0.01) is None
    line = np.column_stack([np.linspace(0, 0.2, 6), np.zeros(6), np.zeros(6)])
    assert source_pivot(line, line + [0.0, 0.01, 0.0]) is None


def test_affine_2d_recovers_a_known_map(rng):
    A = np.array([[1.1, 0.2], [-0.1, 0.9]])
    b = np.array([0.3, -0.2])
    src = rng.normal(size=(7, 2))
    x = rng.normal(size=2)
    np.testing.assert_allclose(affine_2d(src, src @ A.T + b, x), A @ x + b, atol=1e-12)


def test_low_index_keeps_the_fast_planted_points():
    s = ContactSettings()
    z = np.array([0.0, 0.01, 0.02, 0.3])
    speed = np.array([0.5, 0.05, 0.4, 0.0])
    gm = ground_map(z, 0.0, s, 0.0, speed)
    assert gm.anchor_index.tolist() == [1]  # slow and low
    assert gm.low_index.tolist() == [0, 1, 2]  # low, whatever the speed; the 0.3 m point is not


@pytest.fixture(scope="module")
def g1_rt(registry_robot, identity_correspondence):
    robot = registry_robot("g1")
    _, corr = identity_correspondence(robot)
    settings = RetargetSettings.from_dict({"constraints": {"floor_collision": False, "self_collision": False}})
    return robot, Retargeter(robot, corr, settings)


def test_the_retargeter_binds_the_pivot_to_the_turning_link(g1_rt):
    robot, rt = g1_rt
    model, data = robot.model, robot.model.createData()
    q = robot.tpose.copy()
    pin.framesForwardKinematics(model, data, q)
    pts = rt.points
    robot_p = pts.positions(data)
    foot = int(model.getJointId("left_ankle_roll_joint"))
    on = np.flatnonzero(pts.joint_ids == foot)
    low = on[np.argsort(robot_p[on, 2])[:10]]  # the foot's 10 lowest points
    # the source: the robot's own points (targets = robot), turned 0.2 rad about the lowest of them
    # (the default pull leaves that centre where it is)
    ball = robot_p[low[0]].copy()
    prev = robot_p.copy()
    prev[low] = _turn(robot_p[low], ball, -0.2)  # previous frame = this one turned back
    gm = SimpleNamespace(low_index=low, anchor_index=np.zeros(0, np.int64))
    dt = 1 / 30
    got = rt._pivots(data, gm, prev, robot_p, robot_p, dt)
    assert got is not None
    bp, world = got
    assert bp.joint_ids.tolist() == [foot]
    # robot = source here, so the affine map is the identity: the pivot is the centre, at the lowest height
    np.testing.assert_allclose(world[0, :2], ball[:2], atol=1e-9)
    assert world[0, 2] == pytest.approx(robot_p[low, 2].min())
    np.testing.assert_allclose(bp.positions(data), world, atol=1e-12)  # bound where it is now
    # none when the link is anchored, when the pivot slides faster than pivot_speed, or is out of reach
    anchored = SimpleNamespace(low_index=low, anchor_index=low[:1])
    assert rt._pivots(data, anchored, prev, robot_p, robot_p, dt) is None
    fast = robot_p.copy()
    fast[low] -= [0.0, 0.005, 0.0]  # a slide at 0.15 m/s (a turn plus a shift is a turn about another point)
    assert rt._pivots(data, gm, fast, robot_p, robot_p, dt) is None
    tip = np.array([*robot_p[low, :2].mean(axis=0) + [0.5, 0.0], robot_p[low, 2].min()])  # 0.5 m away
    away = robot_p.copy()
    away[low] = _turn(robot_p[low], tip, -0.2)
    assert source_pivot(away[low], robot_p[low]).reach > rt.settings.contacts.pivot_reach
    assert rt._pivots(data, gm, away, robot_p, robot_p, dt) is None


def test_slip_bounds_hold_the_low_points_of_unanchored_links_to_their_source_speed(g1_rt):
    """``_slip_rows``: a few spread points of each link with low but no anchored points (the lowest
    such link of a chain), each with the band (source speed + slip_margin) * dt around its
    warm-start position; none on an anchored link, none without low points."""
    robot, rt = g1_rt
    model, data = robot.model, robot.model.createData()
    pin.framesForwardKinematics(model, data, robot.tpose)
    pts = rt.points
    robot_p = pts.positions(data)
    left = int(model.getJointId("left_ankle_roll_joint"))
    right = int(model.getJointId("right_ankle_roll_joint"))
    on_l, on_r = np.flatnonzero(pts.joint_ids == left), np.flatnonzero(pts.joint_ids == right)
    low = np.concatenate([on_l[np.argsort(robot_p[on_l, 2])[:10]], on_r[np.argsort(robot_p[on_r, 2])[:5]]])
    speed = np.linspace(0.0, 1.0, len(pts))
    dt, c = 1 / 30, rt.settings.contacts
    gm = SimpleNamespace(low_index=low, anchor_index=low[-1:])  # the right foot is anchored
    got = rt._slip_rows(gm, speed, robot_p, dt)
    assert got is not None and set(got.index.tolist()) <= set(low[:10].tolist())
    assert len(got.index) == c.no_slip_points  # spread over the left foot's ten
    assert (pts.joint_ids[got.index] == left).all()
    np.testing.assert_allclose(got.tol, (speed[got.index] + c.slip_margin) * dt)
    np.testing.assert_allclose(got.start, robot_p[got.index])
    rows = got.rows(model, data, robot.tpose)
    assert rows.optional and rows.violation(np.zeros(model.nv)) == 0.0  # the zero step meets them
    both = SimpleNamespace(low_index=low, anchor_index=low[[0, -1]])
    assert rt._slip_rows(both, speed, robot_p, dt) is None
    # a shin planted by height above the foot: only the foot, the lowest link of the chain, is bounded
    knee = int(model.getJointId("left_knee_joint"))
    on_k = np.flatnonzero(pts.joint_ids == knee)
    shin = on_k[np.argsort(robot_p[on_k, 2])[:6]]
    with_shin = SimpleNamespace(low_index=np.concatenate([low, shin]), anchor_index=low[-1:])
    np.testing.assert_array_equal(rt._slip_rows(with_shin, speed, robot_p, dt).index, got.index)
    alone = rt._slip_rows(SimpleNamespace(low_index=shin, anchor_index=low[:0]), speed, robot_p, dt)
    assert (pts.joint_ids[alone.index] == knee).all() and len(alone.index) == c.no_slip_points
    assert rt._slip_rows(SimpleNamespace(low_index=low[:0], anchor_index=low[:0]), speed, robot_p, dt) is None
