"""Joint-limit violations.

For joint j at frame t the violation is ``e_tj = max(lower_j - q_tj, q_tj - upper_j, 0)`` (rad or
m).  An entry counts when ``e_tj > tol``; the worst is ``max e_tj`` with its joint and frame.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np


def limit_violations(joints: np.ndarray, lower: np.ndarray, upper: np.ndarray,
                     joint_names: Sequence[str], tol: float = 1e-6) -> dict:
    """Violation statistics of ``joints`` (T, n) against ``lower``/``upper`` (n,).

    Returns:
        ``count`` (violating (frame, joint) entries), ``frames`` (frames with any violation),
        ``worst`` (rad/m), ``worst_joint``, ``worst_frame``, ``per_joint`` {name: worst} of the
        violating joints, ``series`` (T,) worst violation per frame.
    """
    q = np.asarray(joints, dtype=float)
    e = np.maximum(np.maximum(np.asarray(lower) - q, q - np.asarray(upper)), 0.0)
    bad = e > tol
    t, j = np.unravel_index(int(np.argmax(e)), e.shape) if e.size else (0, 0)
    worst_per_joint = e.max(axis=0) if len(q) else np.zeros(q.shape[1])
    return {
        "count": int(bad.sum()),
        "frames": int(bad.any(axis=1).sum()),
        "worst": float(e.max()) if e.size else 0.0,
        "worst_joint": str(joint_names[j]) if e.size and bad.any() else None,
        "worst_frame": int(t) if e.size and bad.any() else None,
        "per_joint": {str(joint_names[k]): float(worst_per_joint[k]) for k in np.flatnonzero(worst_per_joint > tol)},
        "tolerance": float(tol),
        "series": e.max(axis=1) if e.size else np.zeros(len(q)),
    }
