"""Pivots: the floor point a planted link turns about when none of its tracked points is slow.

The anchors (:mod:`umr_pin.retarget.contacts`) hold the planted source points that move slower than
``anchor_speed``.  A foot that turns on its ball moves every tracked point faster than that: on CMU
131_01 (frames 45-47, 12-23 degrees a frame) the slowest of Romeo's 27 left-foot points moved
0.19-0.27 m/s while the source foot's lowest vertex moved 5-9 cm/s, nothing was held, and the robot
foot turned about its own ankle: its lowest point slid over the floor at 0.4-1.1 m/s.

Between the previous and the current frame the link's planted target points move by a rigid motion
x -> R x + t (least squares: scipy's ``Rotation.align_vectors`` on the centred points).  On the
plane z = z_0 of the lowest of them a point x moves by v(x) = [(R - I) x + t]_xy per frame; the pivot

    x* = argmin_x ||v(x)||^2 + w ||x - x_low||^2        (x in that plane, w = :data:`PULL`)

is the point that moves least, pulled towards the lowest point x_low (which also picks one where a
pure translation or a tilt leaves a line or the whole plane equally still).  It is held when it moves
slower than ``pivot_speed`` and lies within ``pivot_reach`` of a planted point (a turn on the toe
tip is beyond the last tracked point: 2-2.5 cm on Romeo's foot).

On the robot, x* is carried by the 2-D affine map (least squares) of the planted targets of the
previous frame onto the robot's points at the warm start, the previous frame's solution, and bound
to the link at the height of its lowest planted point there; the no-slip rows then hold it
(:class:`~umr_pin.retarget.ground.NoSlipRows`), and the foot turns about it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

#: Weight w of the pull towards the lowest point, against the squared motion per frame.  For a turn
#: by theta about c the pivot is the blend (s c + w x_low) / (s + w), s = 2 - 2 cos theta: at 1e-2
#: 90 % the centre for a 17-degree turn, 80 % the lowest point (where the robot's foot is on the
#: floor) for a 3-degree one.  Measured against 1e-6 (the centre itself, out to the toe tip), 7 robots x 2
#: CMU clips: planted sliding 1.31 vs 1.48 cm/s (1.85 without pivots), the same fidelity.
PULL = 1e-2

#: Fewest planted points of a link for a rigid fit (and a 2-D affine map to the robot).
MIN_POINTS = 3


@dataclass(frozen=True)
class SourcePivot:
    """Where a link's planted source points turn about between two frames.

    Attributes:
        xy: (2,) the pivot x* (m, horizontal, scaled source).
        z: height z_0 of the lowest planted point (m).
        step: |v(x*)|, its horizontal motion over the frame (m).
        reach: distance from x* to the nearest planted point (m, horizontal).
    """

    xy: np.ndarray
    z: float
    step: float
    reach: float


def source_pivot(prev: np.ndarray, cur: np.ndarray, pull: float = PULL) -> SourcePivot | None:
    """The pivot of points ``prev`` (K, 3) moved to ``cur`` (K, 3) (one link, two frames) with the
    pull weight ``pull``, or ``None`` when fewer than :data:`MIN_POINTS` or all on one line."""
    prev = np.asarray(prev, dtype=float)
    cur = np.asarray(cur, dtype=float)
    if len(cur) < MIN_POINTS:
        return None
    ca, cb = prev.mean(axis=0), cur.mean(axis=0)
    a, b = prev - ca, cur - cb
    if np.linalg.matrix_rank(a, tol=1e-6) < 2:
        return None
    R = Rotation.align_vectors(b, a)[0].as_matrix()  # R a_i ~ b_i
    t = cb - R @ ca
    low = int(np.argmin(cur[:, 2]))
    z0 = float(cur[low, 2])
    x_low = cur[low, :2]
    M = (R - np.eye(3))[:2, :2]
    off = (R - np.eye(3))[:2, 2] * z0 + t[:2]
    w = np.sqrt(pull)
    A = np.vstack([M, w * np.eye(2)])
    x = np.linalg.lstsq(A, np.concatenate([-off, w * x_low]), rcond=None)[0]
    step = float(np.linalg.norm(M @ x + off))
    reach = float(np.min(np.linalg.norm(cur[:, :2] - x, axis=1)))
    return SourcePivot(x, z0, step, reach)


def affine_2d(src: np.ndarray, dst: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``x`` (2,) carried by the least-squares 2-D affine map of ``src`` (K, 2) onto ``dst`` (K, 2)."""
    src = np.asarray(src, dtype=float)
    X = np.hstack([src, np.ones((len(src), 1))])
    coef = np.linalg.lstsq(X, np.asarray(dst, dtype=float), rcond=None)[0]  # (3, 2)
    return np.append(np.asarray(x, dtype=float), 1.0) @ coef
