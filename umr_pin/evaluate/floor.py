"""Floor penetration from the exact lowest point of the robot's geometry.

Per frame t the lowest point is ``z_t = min_p z_p(q_t)`` over the hull vertices of the meshes that
stand for the links (:mod:`.geometry`: visual, else collision, else skeleton capsules; exact for
those meshes), the penetration depth ``d_t = max(0, z_floor -
z_t)`` (metres).  A frame penetrates when ``d_t > tol``.  Reported: the largest depth, the mean
depth over penetrating frames, the share of penetrating frames, and the median height of the lowest
point over the frames that do not penetrate (how much the robot hovers).
"""

from __future__ import annotations

import numpy as np


def floor_penetration(lowest: np.ndarray, z_floor: float = 0.0, tol: float = 1e-3) -> dict:
    """Penetration statistics from the per-frame lowest heights ``lowest`` (T,), metres.

    Returns:
        ``max_depth`` (m), ``mean_depth`` (m, over penetrating frames, 0 if none), ``frame_share``
        (0..1), ``worst_frame`` (index) and ``median_clearance`` (m, lowest point above the floor
        over the other frames; NaN when every frame penetrates).
    """
    h = np.asarray(lowest, dtype=float) - float(z_floor)
    depth = np.maximum(0.0, -h)
    pen = depth > tol
    above = h[~pen]
    return {
        "max_depth": float(depth.max()),
        "mean_depth": float(depth[pen].mean()) if pen.any() else 0.0,
        "frame_share": float(pen.mean()),
        "worst_frame": int(np.argmax(depth)),
        "median_clearance": float(np.median(above)) if above.size else float("nan"),
        "tolerance": float(tol),
        "method": "exact lowest vertex of the link meshes (visual, else collision; via convex-hull vertices)",
    }
