"""Joint velocity, acceleration and jerk by finite differences.

With frame period ``dt = 1 / fps`` and joints ``q`` (T, n)::

    v = diff(q) / dt,   a = diff(q, 2) / dt^2,   j = diff(q, 3) / dt^3

(rad/s, rad/s^2, rad/s^3).  Reported per quantity: the 95th percentile and the maximum of ``|.|``
over every frame and joint, and the joint holding the maximum.  Clips too short for a difference
report zeros.  The root position gets the same statistics on the norms of its differences
(:func:`root_smoothness`, m/s, m/s^2, m/s^3).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

_QUANTITIES = (("velocity", 1), ("acceleration", 2), ("jerk", 3))


def derivative(joints: np.ndarray, fps: float, order: int) -> np.ndarray:
    """(T - order, n) ``order``-th finite difference of ``joints`` (T, n) times ``fps**order``."""
    return np.diff(np.asarray(joints, dtype=float), n=order, axis=0) * float(fps) ** order


def joint_smoothness(joints: np.ndarray, fps: float, joint_names: Sequence[str]) -> dict:
    """{velocity, acceleration, jerk: {p95, max, max_joint}} of ``joints`` (T, n) at ``fps``."""
    out = {}
    for name, order in _QUANTITIES:
        d = np.abs(derivative(joints, fps, order))
        if d.size == 0:
            out[name] = {"p95": 0.0, "max": 0.0, "max_joint": None}
            continue
        _, j = np.unravel_index(int(np.argmax(d)), d.shape)
        out[name] = {"p95": float(np.percentile(d, 95)), "max": float(d.max()), "max_joint": str(joint_names[j])}
    return out


def root_smoothness(root_pos: np.ndarray, fps: float) -> dict:
    """{speed, acceleration, jerk: {p95, max}} of the root position (T, 3): norms of the finite
    differences (m/s, m/s^2, m/s^3)."""
    out = {}
    for name, order in (("speed", 1), ("acceleration", 2), ("jerk", 3)):
        d = np.linalg.norm(derivative(root_pos, fps, order), axis=1)
        out[name] = {"p95": float(np.percentile(d, 95)) if d.size else 0.0, "max": float(d.max()) if d.size else 0.0}
    return out


def speed_series(joints: np.ndarray, fps: float) -> np.ndarray:
    """(T,) largest joint speed per frame (rad/s; the first frame repeats the second)."""
    v = np.abs(derivative(joints, fps, 1))
    if v.size == 0:
        return np.zeros(len(joints))
    s = v.max(axis=1)
    return np.concatenate([s[:1], s])
