"""Trajectory filter: known answers, smoothing, endpoints, constants, tangent-space rotation smoothing."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from scipy.spatial.transform import Rotation

from umr_pin.errors import InputError
from umr_pin.retarget.filter import (
    FilterSettings,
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
