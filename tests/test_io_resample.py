"""Tests of umr_pin.io.resample against motions with known answers (constant rates)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from umr_pin.errors import InputError
from umr_pin.io.readers import Trajectory
from umr_pin.io.resample import frame_times, resample_qpos, resampled_times, slerp_xyzw

OMEGA = 1.3  # rad/s
AXIS = np.array([1.0, 2.0, 2.0]) / 3.0


def _constant_rate_qpos(n: int, fps: float) -> np.ndarray:
    """Root moving at constant velocity, rotating at OMEGA about AXIS, joints at constant rates."""
    t = frame_times(n, fps)
    q = np.zeros((n, 9))
    q[:, 0:3] = np.array([0.4, -0.2, 0.05]) * t[:, None] + np.array([1.0, 2.0, 0.8])
    q[:, 3:7] = Rotation.from_rotvec(OMEGA * t[:, None] * AXIS).as_quat()
    q[:, 7] = 0.7 * t - 0.3
    q[:, 8] = -2.1 * t
    return q


def _same_rotation(a: np.ndarray, b: np.ndarray) -> float:
    """Largest angle (rad) between rotations given as x,y,z,w quaternion rows."""
    return float((Rotation.from_quat(a).inv() * Rotation.from_quat(b)).magnitude().max())


def test_frame_counts_and_times():
    np.testing.assert_allclose(frame_times(4, 120.0), [0, 1 / 120, 2 / 120, 3 / 120])
    assert len(resampled_times(121, 120, 30)) == 31  # 1 s -> 31 frames at 30 fps
    assert len(resampled_times(120, 120, 30)) == 30  # last frame at 119/120 s: 29/30 s is the last inside
    assert len(resampled_times(994, 120, 30)) == 249  # the CMU clip -> the GMR output frame count
    assert resampled_times(10, 30, 120)[-1] == pytest.approx(9 / 30)


def test_120_to_30_is_every_fourth_frame():
    q = _constant_rate_qpos(121, 120.0)
    out = resample_qpos(q, 120.0, 30.0)
    assert out.shape == (31, 9)
    np.testing.assert_allclose(out[:, [0, 1, 2, 7, 8]], q[::4][:, [0, 1, 2, 7, 8]], atol=1e-12)
    assert _same_rotation(out[:, 3:7], q[::4, 3:7]) < 1e-9


@pytest.mark.parametrize("fps_out", [50.0, 47.0, 200.0])
def test_constant_rate_motion_is_reproduced_between_samples(fps_out):
    q = _constant_rate_qpos(121, 120.0)
    out = resample_qpos(q, 120.0, fps_out)
    expected = _constant_rate_qpos(len(out), fps_out)
    np.testing.assert_allclose(out[:, [0, 1, 2, 7, 8]], expected[:, [0, 1, 2, 7, 8]], atol=1e-12)
    # slerp is exact for a rotation at constant angular velocity
    assert _same_rotation(out[:, 3:7], expected[:, 3:7]) < 1e-9
    np.testing.assert_allclose(np.linalg.norm(out[:, 3:7], axis=1), 1.0, atol=1e-12)


def test_slerp_ignores_quaternion_sign_flips_and_keeps_the_hemisphere():
    fps = 10.0
    q = _constant_rate_qpos(11, fps)[:, 3:7]
    flipped = q.copy()
    flipped[1::2] *= -1.0  # same rotations, alternating sign
    times = resampled_times(11, fps, 25.0)
    out = slerp_xyzw(flipped, fps, times)
    expected = Rotation.from_rotvec(OMEGA * times[:, None] * AXIS).as_quat()
    assert _same_rotation(out, expected) < 1e-9
    left = np.minimum(np.floor(times * fps + 1e-9).astype(int), 9)
    assert (np.einsum("ij,ij->i", out, flipped[left]) > 0).all()


def test_trajectory_resample_maps_frame_ids():
    q = _constant_rate_qpos(121, 120.0)
    traj = Trajectory.from_qpos(q, ("a", "b"), 120.0, frame_ids=np.arange(121) + 10)
    out = traj.resample(30.0)
    assert out.fps == 30.0 and out.n_frames == 31
    np.testing.assert_array_equal(out.frame_ids, np.arange(0, 121, 4) + 10)
    np.testing.assert_allclose(out.joints, q[::4, 7:], atol=1e-12)


def test_single_frame_and_bad_rates():
    q = _constant_rate_qpos(1, 30.0)
    out = resample_qpos(q, 30.0, 120.0)
    np.testing.assert_allclose(out, q, atol=1e-12)
    with pytest.raises(InputError, match="fps_out"):
        resample_qpos(q, 30.0, 0.0)
    with pytest.raises(InputError, match="nq"):
        resample_qpos(np.zeros((4, 3)), 30.0, 60.0)
