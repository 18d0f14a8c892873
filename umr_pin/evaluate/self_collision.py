"""Self-penetration between non-adjacent links, on convex hulls of the collision geometry (coal).

Uses :class:`umr_pin.robot.collision.CollisionSet` (the robot's convex collision objects):
convex hulls of the collision meshes (primitives kept); pairs on the same joint, on adjacent links
(skipping geometry-less joints) and the registry's exclusions are not checked, nor pairs already
touching in the reference pose (default the T-pose): they overlap by construction, like an SRDF
"disable collisions" entry.  **Approximation**: a hull contains its mesh, so hull penetration depths
are upper bounds of the meshes' (concave links such as the pelvis are fattened); depths are coal's
signed distances ``phi < 0`` (GJK/EPA).

Per frame ``d_t = max(0, -min_pairs phi)``; a frame penetrates when ``d_t > tol``.
"""

from __future__ import annotations

import numpy as np

from umr_pin.robot.collision import CollisionSet


def build_self_checker(robot, q_reference: np.ndarray | None = None) -> CollisionSet | None:
    """The robot's collision set (reference pose ``q_reference``, default the T-pose), or ``None``
    when the robot has no geometry at all."""
    if len(robot.collision_model.geometryObjects) == 0 and len(robot.visual_model.geometryObjects) == 0:
        return None
    return CollisionSet(robot, q_reference)


def self_penetration(robot, qs: np.ndarray, checker: CollisionSet | None = None, tol: float = 1e-3,
                     q_reference: np.ndarray | None = None) -> dict:
    """Self-penetration statistics of configurations ``qs`` (T, nq).

    Returns:
        ``max_depth`` (m), ``mean_depth`` (m, over penetrating frames), ``frame_share``,
        ``worst_frame``, ``worst_pair`` (two object names), ``pairs_checked``, ``series`` (T,) depth.
    """
    checker = build_self_checker(robot, q_reference) if checker is None else checker
    T = len(qs)
    depth = np.zeros(T)
    worst_pair: list[tuple[int, int] | None] = [None] * T
    if checker is not None and len(checker.pairs):
        for t, q in enumerate(np.asarray(qs, dtype=float)):
            d = checker.self_distances(q, threshold=0.0)
            if len(d.phi):
                k = int(np.argmin(d.phi))
                depth[t] = max(0.0, -float(d.phi[k]))
                worst_pair[t] = (int(d.pairs[k, 0]), int(d.pairs[k, 1]))
    pen = depth > tol
    t_w = int(np.argmax(depth)) if T else 0
    pair = None
    if pen.any() and worst_pair[t_w] is not None:
        pair = [checker.objects[i].name for i in worst_pair[t_w]]
    return {
        "max_depth": float(depth.max()) if T else 0.0,
        "mean_depth": float(depth[pen].mean()) if pen.any() else 0.0,
        "frame_share": float(pen.mean()) if T else 0.0,
        "worst_frame": t_w if pen.any() else None,
        "worst_pair": pair,
        "pairs_checked": len(checker.pairs) if checker is not None else 0,
        "tolerance": float(tol),
        "method": "coal signed distance on convex hulls of the collision geometry (robot.collision.CollisionSet: "
                  "non-adjacent links, pairs touching in the T-pose excluded)",
        "series": depth,
    }
