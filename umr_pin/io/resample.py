"""Resampling a trajectory to another frame rate.

Frame ``i`` of a clip at ``fps`` sits at time ``t_i = i / fps`` (seconds).  A clip of ``T`` frames
spans ``[0, (T - 1) / fps]``; resampled at ``fps_out`` it has the frames
``t_k = k / fps_out`` for ``k = 0 .. floor((T - 1) * fps_out / fps)`` (never extrapolated).

Between the two neighbouring source frames ``i <= s < i + 1`` (``s = t * fps``, ``a = s - i``):

* positions and joint angles are interpolated linearly: ``x(t) = (1 - a) x_i + a x_{i+1}``;
* the root orientation by spherical linear interpolation (shortest arc)
  ``q(t) = q_i (q_i^{-1} q_{i+1})^a`` through :class:`scipy.spatial.transform.Slerp`,
  which is exact for a rotation at constant angular velocity.

Quaternions are x,y,z,w (:mod:`umr_pin.conventions`); the output keeps the sign hemisphere of the
source frame just before it, so a sign-continuous input stays sign-continuous.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from umr_pin.conventions import ROOT_NQ
from umr_pin.errors import InputError

#: Slack (in source frames) so that floating-point round-off does not drop the last frame.
_FRAME_EPS = 1e-9


def frame_times(n_frames: int, fps: float) -> np.ndarray:
    """Times (n_frames,) in seconds of the frames of a clip at ``fps``: ``t_i = i / fps``."""
    _check_fps(fps, "fps")
    return np.arange(int(n_frames), dtype=float) / float(fps)


def resampled_times(n_frames: int, fps_in: float, fps_out: float) -> np.ndarray:
    """Times (K,) in seconds of the frames at ``fps_out`` that lie inside a clip of ``n_frames`` at ``fps_in``."""
    _check_fps(fps_in, "fps_in")
    _check_fps(fps_out, "fps_out")
    if n_frames <= 0:
        raise InputError("resampling needs at least one frame, got an empty trajectory")
    n_out = int(np.floor((n_frames - 1) * fps_out / fps_in + _FRAME_EPS)) + 1
    return np.arange(n_out, dtype=float) / float(fps_out)


def _check_fps(fps: float, name: str) -> None:
    if not (np.isfinite(fps) and fps > 0):
        raise InputError(f"{name} must be a positive number of frames per second, got {fps}")


def _brackets(n_frames: int, fps_in: float, times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Left source frame index (K,) and blend weight a in [0, 1] (K,) for every output time."""
    s = np.clip(np.asarray(times, dtype=float) * fps_in, 0.0, n_frames - 1)
    i = np.minimum(np.floor(s + _FRAME_EPS).astype(np.int64), max(n_frames - 2, 0))
    a = np.clip(s - i, 0.0, 1.0) if n_frames > 1 else np.zeros_like(s)
    return i, a


def lerp(values: np.ndarray, fps_in: float, times: np.ndarray) -> np.ndarray:
    """Linear interpolation of ``values`` (T, ...) sampled at ``fps_in`` to ``times`` (K,) -> (K, ...)."""
    values = np.asarray(values, dtype=float)
    i, a = _brackets(len(values), fps_in, times)
    if len(values) == 1:
        return np.repeat(values, len(i), axis=0)
    a = a.reshape((-1,) + (1,) * (values.ndim - 1))
    return (1.0 - a) * values[i] + a * values[i + 1]


def slerp_xyzw(quats: np.ndarray, fps_in: float, times: np.ndarray) -> np.ndarray:
    """Spherical interpolation of unit quaternions (T, 4) x,y,z,w at ``fps_in`` to ``times`` (K,) -> (K, 4)."""
    quats = np.asarray(quats, dtype=float)
    if quats.ndim != 2 or quats.shape[1] != 4:
        raise InputError(f"root quaternions must be (T, 4), got {quats.shape}")
    i, _ = _brackets(len(quats), fps_in, times)
    if len(quats) == 1:
        out = np.repeat(quats / np.linalg.norm(quats, axis=1, keepdims=True), len(i), axis=0)
    else:
        src_t = frame_times(len(quats), fps_in)
        t = np.clip(np.asarray(times, dtype=float), src_t[0], src_t[-1])
        out = Slerp(src_t, Rotation.from_quat(quats))(t).as_quat()
    # Keep the hemisphere of the left source frame (q and -q are the same rotation).
    flip = np.einsum("ij,ij->i", out, quats[i]) < 0
    out[flip] *= -1.0
    return out


def resample_qpos(qpos: np.ndarray, fps_in: float, fps_out: float) -> np.ndarray:
    """Resample Pinocchio free-flyer configurations (T, nq) from ``fps_in`` to ``fps_out`` -> (K, nq).

    Columns 0:3 (root position) and 7: (scalar joints) are interpolated linearly, columns 3:7 (root
    quaternion x,y,z,w) by slerp.  Joints with more than one configuration entry (Pinocchio's
    unbounded revolute cos/sin pairs) are not supported by linear interpolation and must not be passed.
    """
    qpos = np.asarray(qpos, dtype=float)
    if qpos.ndim != 2 or qpos.shape[1] < ROOT_NQ:
        raise InputError(f"configurations must be (T, nq >= {ROOT_NQ}), got {qpos.shape}")
    times = resampled_times(len(qpos), fps_in, fps_out)
    out = lerp(qpos, fps_in, times)
    out[:, 3:7] = slerp_xyzw(qpos[:, 3:7], fps_in, times)
    return out
