"""Trajectory filter: known answers, smoothing, endpoints, constants, tangent-space rotation smoothing,
point rows (dense known answer, Pinocchio points, windows)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from scipy.spatial.transform import Rotation

from umr_pin.errors import InputError
from umr_pin.retarget import filter as filter_module
from umr_pin.retarget.filter import (
    FilterSettings,
    FrameRows,
    filter_trajectory,
    smooth_columns,
    smooth_rotations,
    temporal_summary,
)


@pytest.fixture(scope="module")
def g1(g1_urdf):
    return pin.buildModelFromUrdf(g1_urdf[0], pin.JointModelFreeFlyer())


def test_matches_dense_normal_equations(rng):
    T = 23
    s = FilterSettings(w1=0.3, w2=0.1, w3=0.01)
    D = [np.diff(np.eye(T), n=k, axis=0) for k in (1, 2, 3)]
    A = np.eye(T) + 0.3 * D[0].T @ D[0] + 0.1 * D[1].T @ D[1] + 0.01 * D[2].T @ D[2]
    x = rng.normal(size=(T, 3))
    free, fixed = np.arange(1, T - 1), np.array([0, T - 1])
    expected = x.copy()
    expected[free] = np.linalg.solve(A[np.ix_(free, free)], x[free] - A[np.ix_(free, fixed)] @ x[fixed])
    np.testing.assert_allclose(smooth_columns(x, s), expected, atol=1e-12)
    # without anchors the whole system is solved
    s_free = FilterSettings(anchor_start=False, anchor_end=False)
    A2 = np.eye(T) + 0.1 * D[1].T @ D[1] + 0.01 * D[2].T @ D[2]
    np.testing.assert_allclose(smooth_columns(x, s_free), np.linalg.solve(A2, x), atol=1e-12)


def test_smoother_endpoints_constants_and_ramps(rng):
    T = 400
    t = np.linspace(0, 4 * np.pi, T)
    clean = np.sin(t)
    noisy = clean + rng.normal(scale=0.05, size=T)
    out = smooth_columns(noisy)  # the reference weights are a mild filter
    assert out[0] == noisy[0] and out[-1] == noisy[-1]
    assert np.abs(np.diff(out, 2)).mean() < 0.6 * np.abs(np.diff(noisy, 2)).mean()
    assert np.abs(out - clean).mean() < 0.85 * np.abs(noisy - clean).mean()
    strong = smooth_columns(noisy, FilterSettings(w2=10.0, w3=1.0))
    assert np.abs(strong - clean).mean() < 0.5 * np.abs(noisy - clean).mean()
    np.testing.assert_allclose(smooth_columns(np.full(T, 1.7)), 1.7, atol=1e-12)
    ramp = 0.3 + 0.01 * np.arange(T)
    np.testing.assert_allclose(smooth_columns(ramp), ramp, atol=1e-10)  # D2 and D3 of a line vanish


def test_rotation_constant_and_unit(rng):
    q0 = Rotation.from_rotvec([0.3, -1.0, 2.0]).as_quat()
    q = np.tile(q0, (50, 1))
    np.testing.assert_allclose(smooth_rotations(q), q, atol=1e-12)
    noisy = (Rotation.from_quat(q) * Rotation.from_rotvec(rng.normal(scale=0.05, size=(50, 3)))).as_quat()
    out = smooth_rotations(noisy)
    np.testing.assert_allclose(np.linalg.norm(out, axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(out[[0, -1]], noisy[[0, -1]], atol=1e-12)


def test_rotation_matches_slerp_path_across_pi(rng):
    # three full turns about a tilted axis (the rotation angle crosses pi many times) plus noise
    T = 300
    axis = np.array([0.2, 0.1, 1.0]) / np.linalg.norm([0.2, 0.1, 1.0])
    angles = np.linspace(0.0, 6 * np.pi, T)
    base = Rotation.from_rotvec([0.1, 0.0, 0.0])
    clean = base * Rotation.from_rotvec(angles[:, None] * axis)
    noisy = clean * Rotation.from_rotvec(rng.normal(scale=0.03, size=(T, 3)))
    noisy_q = noisy.as_quat()
    noisy_q[::7] *= -1.0  # sign flips must not matter
    strong = FilterSettings(w2=10.0, w3=1.0)
    out = Rotation.from_quat(smooth_rotations(noisy_q, strong))
    err_out = (clean.inv() * out).magnitude()
    err_raw = (clean.inv() * noisy).magnitude()
    assert err_out.mean() < 0.6 * err_raw.mean()
    steps = (out[:-1].inv() * out[1:]).magnitude()
    assert steps.max() < 0.2  # no jump anywhere (true step 0.063 rad)
    # a noise-free constant-rate turn (the slerp path) is a fixed point
    clean_out = Rotation.from_quat(smooth_rotations(clean.as_quat(), strong))
    assert (clean.inv() * clean_out).magnitude().max() < 1e-9


def test_filter_trajectory_on_g1(g1, rng):
    T = 60
    q0 = pin.neutral(g1)
    traj = np.tile(q0, (T, 1))
    traj[:, 7:] = 0.2 * np.sin(np.linspace(0, 3, T))[:, None] + rng.normal(scale=0.02, size=(T, g1.nq - 7))
    traj[:, 0] = np.linspace(0, 1, T) + rng.normal(scale=0.01, size=T)
    traj[:, 3:7] = (Rotation.from_rotvec(np.c_[np.zeros(T), np.zeros(T), np.linspace(0, 1, T)])
                    * Rotation.from_rotvec(rng.normal(scale=0.02, size=(T, 3)))).as_quat()
    knee = g1.joints[g1.getJointId("left_knee_joint")].idx_q
    traj[10:20, knee] = -0.5  # below the knee's lower limit (-0.087)
    calls = []

    def project(q):
        calls.append(q.shape)
        return q

    out = filter_trajectory(g1, traj, project=project)
    assert calls == [(T, g1.nq)]
    np.testing.assert_allclose(out[[0, -1]], np.stack([filter_trajectory(g1, traj)[0], traj[-1]]), atol=1e-12)
    assert out[:, knee].min() >= g1.lowerPositionLimit[knee] - 1e-12
    np.testing.assert_allclose(np.linalg.norm(out[:, 3:7], axis=1), 1.0, atol=1e-12)
    before, after = temporal_summary(traj), temporal_summary(out)
    assert after["p95_abs_d2"] < 0.5 * before["p95_abs_d2"]
    assert np.abs(np.diff(out[:, 0], 2)).mean() < np.abs(np.diff(traj[:, 0], 2)).mean()
    with pytest.raises(InputError, match="qpos"):
        filter_trajectory(g1, traj[:, :10])


def _noisy_g1(g1, rng, T, swing=0.1, jitter=1.0):
    traj = np.tile(pin.neutral(g1), (T, 1))
    traj[:, 7:] = swing * np.sin(np.linspace(0, 2, T))[:, None] + rng.normal(scale=0.01 * jitter, size=(T, g1.nq - 7))
    traj[:, :3] += rng.normal(scale=0.005 * jitter, size=(T, 3))
    traj[:, 3:7] = Rotation.from_rotvec(rng.normal(scale=0.02 * jitter, size=(T, 3))).as_quat()
    return traj


def _wide(g1):
    from umr_pin.retarget.constraints import JointLimits

    return JointLimits(np.full(g1.nq, -np.inf), np.full(g1.nq, np.inf))


def test_point_rows_match_the_dense_objective(g1, rng):
    """Rows without root-translation columns: the answer of the dense normal equations in the
    filter's coordinates (joint values, body-frame rotation delta), endpoints fixed."""
    T, nv = 9, g1.nv
    s = FilterSettings()
    traj = _noisy_g1(g1, rng, T)
    jv = np.arange(6, nv)
    zero = rng.choice(jv, size=10, replace=False)  # columns no row reads: filtered alone
    rows = []
    for t in (1, 3, 4, 7, 8):
        A, B = rng.normal(size=(4, nv)), rng.normal(size=(4, nv))
        A[:, :3] = B[:, :3] = 0.0
        A[:, zero] = B[:, zero] = 0.0
        rows.append(FrameRows(t, rng.normal(size=4), 3.0 * A, None if t == 3 else 3.0 * B))
    out = filter_trajectory(g1, traj, s, _wide(g1), rows=rows)
    # dense: unknowns z (T, 3 + nj) over the rotation delta and the joints, frames 1..T-2 free
    m = 3 + len(jv)
    _, c = filter_module._rotation_coordinates(traj[:, 3:7])
    X = np.hstack([c, traj[:, 7:]])
    Q = filter_module._difference_gram(T, s).toarray()
    free = np.arange(1, T - 1)
    n = len(free) * m
    H = np.kron(np.eye(len(free)) + Q[np.ix_(free, free)], np.eye(m))
    g = (Q @ X)[free].reshape(-1)
    cols = np.r_[3:6, jv]
    for fr in rows:
        Jr = np.zeros((len(fr.r), n))
        k = fr.t - 1
        if 0 <= k < len(free):
            Jr[:, k * m:(k + 1) * m] += fr.A[:, cols]
        if fr.B is not None and 0 <= k - 1 < len(free):
            Jr[:, (k - 1) * m:k * m] -= fr.B[:, cols]
        H += Jr.T @ Jr
        g += Jr.T @ fr.r
    z = np.linalg.solve(H, -g).reshape(len(free), m)
    np.testing.assert_allclose(out[free, 7:] - traj[free, 7:], z[:, 3:], atol=1e-9)
    delta = (Rotation.from_quat(traj[:, 3:7]).inv() * Rotation.from_quat(out[:, 3:7])).as_rotvec()
    np.testing.assert_allclose(delta[free], z[:, :3], atol=1e-9)
    # the translation has no row: filtered alone; the endpoints are the raw ones
    np.testing.assert_allclose(out[:, :3], smooth_columns(traj[:, :3], s), atol=1e-12)
    np.testing.assert_allclose(out[[0, -1]], traj[[0, -1]], atol=1e-12)
    # no rows: the column filter, bit for bit
    np.testing.assert_array_equal(filter_trajectory(g1, traj, s, _wide(g1), rows=[]),
                                  filter_trajectory(g1, traj, s, _wide(g1)))
    with pytest.raises(InputError, match="FrameRows at t=9"):
        filter_trajectory(g1, traj, rows=[FrameRows(9, np.zeros(1), np.zeros((1, nv)))])
    with pytest.raises(InputError, match="FrameRows at t=0"):
        filter_trajectory(g1, traj, rows=[FrameRows(0, np.zeros(1), np.zeros((1, nv)), np.zeros((1, nv)))])


def _foot_point(g1, data, q):
    j = g1.getJointId("left_ankle_roll_joint")
    pin.forwardKinematics(g1, data, q)
    pin.computeJointJacobians(g1, data, q)
    local = np.array([0.05, 0.02, -0.03])
    M = data.oMi[j]
    p = M.act(local)
    J6 = pin.getJointJacobian(g1, data, j, pin.LOCAL_WORLD_ALIGNED)
    J = J6[:3] - pin.skew(p - M.translation) @ J6[3:]
    return p, J


def test_point_rows_hold_a_robot_point_with_pinocchio_kinematics(g1, rng):
    """Rows built from Pinocchio's point Jacobian (root translation, rotation and joints all read):
    a point pinned to a target ends at it, a point held from frame to frame stops stepping."""
    T = 25
    traj = _noisy_g1(g1, rng, T)
    data = g1.createData()
    P, J = zip(*(_foot_point(g1, data, q) for q in traj))
    target = np.array(P) + rng.normal(scale=0.005, size=(T, 3))  # a few millimetres away
    w = 1e3  # sqrt of the cost
    pinned = [FrameRows(t, w * (P[t] - target[t]), w * J[t]) for t in range(T)]
    out = filter_trajectory(g1, traj, rows=pinned, limits=_wide(g1))
    before = np.linalg.norm(np.array(P) - target, axis=1)[1:-1]
    after = np.linalg.norm(np.array([_foot_point(g1, data, q)[0] for q in out]) - target, axis=1)[1:-1]
    assert before.mean() > 5e-3 and after.max() < 2e-4
    traj = _noisy_g1(g1, rng, T, swing=0.0, jitter=0.2)  # a jittering stance: held, the foot moves by mm
    P, J = zip(*(_foot_point(g1, data, q) for q in traj))
    held = [FrameRows(t, w * (P[t] - P[t - 1]), w * J[t], w * J[t - 1]) for t in range(1, T)]
    plain, hold = filter_trajectory(g1, traj, limits=_wide(g1)), filter_trajectory(g1, traj, rows=held, limits=_wide(g1))
    step = lambda Q: np.linalg.norm(np.diff([_foot_point(g1, data, q)[0] for q in Q], axis=0), axis=1)
    # the ends are fixed: the least sum of squared steps spreads the net displacement evenly
    even = np.linalg.norm(P[-1] - P[0]) / (T - 1)
    assert step(plain).mean() > 2e-3 and np.abs(step(hold) - even).max() < 0.1 * even


def test_point_rows_in_windows_match_one_solve(g1, rng, monkeypatch):
    """Long clips are solved in overlapping windows: the same answer as one solve when a chain of
    held rows is shorter than the overlap."""
    T, nv = 160, g1.nv
    traj = _noisy_g1(g1, rng, T)
    rows = []
    for start in range(3, T - 20, 30):  # stances of 15 frames
        for t in range(start, start + 15):
            A = np.zeros((2, nv))
            A[:, rng.choice(nv, size=8, replace=False)] = rng.normal(size=(2, 8))
            rows.append(FrameRows(t, 30.0 * rng.normal(size=2), 300.0 * A, 300.0 * A))
    whole = filter_trajectory(g1, traj, rows=rows)
    monkeypatch.setattr(filter_module, "COUPLED_WINDOW", 40)
    monkeypatch.setattr(filter_module, "COUPLED_OVERLAP", 30)
    windows = filter_trajectory(g1, traj, rows=rows)
    assert np.abs(whole - traj).max() > 1e-2  # the rows move the trajectory
    np.testing.assert_allclose(windows, whole, atol=1e-7)
    # a row source is asked window by window (every column then solved jointly): the same answer
    asked = []

    def source(s, e):
        asked.append((s, e))
        return [r for r in rows if s <= r.t < e]

    np.testing.assert_allclose(filter_trajectory(g1, traj, rows=source), windows, atol=1e-9)
    assert asked == [(0, 70), (10, 110), (50, 150), (90, 160)]  # windows of 40 frames, 30 more each side


def test_point_rows_respect_joint_limits_without_moving_the_points(g1, rng):
    """A joint the rows would push past its limit is held at the bound and the other joints absorb
    the rest: the pinned point still reaches its targets (clipping afterwards would move it)."""
    from umr_pin.retarget.constraints import JointLimits

    T = 25
    traj = _noisy_g1(g1, rng, T, swing=0.0, jitter=0.2)
    data = g1.createData()
    P, J = zip(*(_foot_point(g1, data, q) for q in traj))
    target = np.array(P) + rng.normal(scale=0.005, size=(T, 3))
    pinned = [FrameRows(t, 1e3 * (P[t] - target[t]), 1e3 * J[t]) for t in range(T)]
    free = filter_trajectory(g1, traj, rows=pinned, limits=_wide(g1))
    # the left knee's range is narrower than its raw values: the free answer leaves it
    knee = g1.joints[g1.getJointId("left_knee_joint")].idx_q
    lo, hi = np.full(g1.nq, -np.inf), np.full(g1.nq, np.inf)
    lo[knee], hi[knee] = np.percentile(traj[:, knee], [30, 70])
    tight = JointLimits(lo, hi)
    assert ((free[:, knee] < lo[knee] - 1e-4) | (free[:, knee] > hi[knee] + 1e-4)).sum() >= 3
    out = filter_trajectory(g1, traj, rows=pinned, limits=tight)
    assert lo[knee] <= out[:, knee].min() and out[:, knee].max() <= hi[knee]
    miss = lambda Q: np.linalg.norm(np.array([_foot_point(g1, data, q)[0] for q in Q]) - target, axis=1)[1:-1].max()
    assert miss(out) < 2e-4 and miss(tight.clamp(g1, free)) > 5 * miss(out)
