"""Self-penetration between non-adjacent links, on convex hulls of the collision geometry (coal).

Uses :class:`umr_pin.retarget.collision.CollisionChecker` (the same checker the solver uses):
convex hulls of the collision meshes (primitives kept), pairs on the same or on parent/child joints
excluded, and pairs that already overlap in the neutral configuration excluded (they overlap by
construction, like an SRDF "disable collisions" entry).  **Approximation**: a hull contains its
mesh, so hull penetration depths are upper bounds of the mesh's (concave links such as the pelvis
are fattened); depths are coal's signed distances ``phi < 0`` (EPA).

Per frame ``d_t = max(0, -min_pairs phi)``; a frame penetrates when ``d_t > tol``.
"""

from __future__ import annotations

import numpy as np

from umr_pin.retarget.collision import CollisionChecker


def build_self_checker(robot) -> CollisionChecker | None:
    """The robot's self-collision checker, or ``None`` when it has no collision geometry."""
    if len(robot.collision_model.geometryObjects) == 0:
        return None
    return CollisionChecker.build(robot.model, robot.collision_model, floor=False, self_collision=True,
                                  q_ref=robot.neutral(), min_clearance=0.0, tolerance=1e-6)


def self_penetration(robot, qs: np.ndarray, checker: CollisionChecker | None = None, tol: float = 1e-3) -> dict:
    """Self-penetration statistics of configurations ``qs`` (T, nq).

    Returns:
        ``max_depth`` (m), ``mean_depth`` (m, over penetrating frames), ``frame_share``,
        ``worst_frame``, ``worst_pair`` (two geometry names), ``pairs_checked``, ``series`` (T,) depth.
    """
    checker = build_self_checker(robot) if checker is None else checker
    T = len(qs)
    depth = np.zeros(T)
    worst_pair: list[int | None] = [None] * T
    if checker is not None and len(checker.self_pairs):
        data = robot.model.createData()
        for t, q in enumerate(np.asarray(qs, dtype=float)):
            d = checker.distances(robot.model, data, q, threshold=0.0, which="self")
            if len(d.phi):
                k = int(np.argmin(d.phi))
                depth[t] = -float(d.phi[k])
                worst_pair[t] = int(d.pair_index[k])
    pen = depth > tol
    t_w = int(np.argmax(depth))
    pair = checker.names(worst_pair[t_w]) if checker is not None and worst_pair[t_w] is not None and pen.any() else None
    return {
        "max_depth": float(depth.max()) if T else 0.0,
        "mean_depth": float(depth[pen].mean()) if pen.any() else 0.0,
        "frame_share": float(pen.mean()) if T else 0.0,
        "worst_frame": t_w if pen.any() else None,
        "worst_pair": list(pair) if pair else None,
        "pairs_checked": int(len(checker.self_pairs)) if checker is not None else 0,
        "tolerance": float(tol),
        "method": "coal signed distance on convex hulls of the collision geometry (non-adjacent links, "
                  "pairs overlapping in the neutral pose excluded)",
        "series": depth,
    }
