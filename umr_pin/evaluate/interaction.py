"""Object and scene metrics: penetration depth, environment-contact preservation, held-object pose error.

Penetration (per frame t and object k): the deepest overlap of any robot convex collision object with
any convex part of object k (coal signed distance, :class:`~umr_pin.retarget.environment.EnvironmentCollision`),

    depth_k(t) = max(0, -min_{a, b in k} phi_ab(t))          metres.

Contact preservation (environment contacts): with the exact distance of a point to an object's mesh
(trimesh, in the object frame), source point i is in contact at frame t when its (robot-scaled)
distance is <= ``tol`` (2 cm); the contact is kept when the paired robot point is within ``tol`` too:

    preservation = |{(t, i): d_src <= tol and d_rob <= tol}| / |{(t, i): d_src <= tol}|.

Held-object relative pose error: the points of a set (robot or source) expressed in the object's
frame, x_i(t) = R_k(t)^T (p_i(t) - o_k(t)), should move rigidly with the object; the rigid transform
(Kabsch) from frame t0 to frame t of those points gives

    e_trans(t) = |translation|  (metres, of the points' centroid),   e_rot(t) = rotation angle (rad).

For a firm grasp both are 0 over the holding interval.

:func:`scene_report` is what ``umr-pin demo --interaction`` adds to its metrics: the scene placed as
Stage II placed it (scaled by the result's ``scale`` about its ``extras/scene_centre``) and the
penetration of each object.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from umr_pin.errors import InputError

#: Contact tolerance of the preservation measure (m).
CONTACT_TOL = 0.02


def scene_penetration(model, qpos: np.ndarray, collision_set, geometry, frame_ids: np.ndarray | None = None) -> np.ndarray:
    """(T, n_objects) penetration depth (m, >= 0) of the robot's collision objects into each scene object.

    ``geometry`` is a :class:`~umr_pin.scene.geometry.SceneGeometry` in robot size; robot frame t
    shows scene frame ``frame_ids[t]`` (default t).
    """
    from umr_pin.retarget.environment import EnvironmentCollision

    Q = np.asarray(qpos, dtype=float)
    ids = np.arange(len(Q)) if frame_ids is None else np.asarray(frame_ids, dtype=np.int64)
    n_obj = len(geometry.scene.objects)
    out = np.zeros((len(Q), n_obj))
    data = model.createData()
    for t, q in enumerate(Q):
        blk = EnvironmentCollision(collision_set, geometry.at(int(ids[t])), threshold=0.0)
        D = blk.distances(model, data, q, threshold=0.0)
        if len(D.phi):
            part = D.pair_index % len(geometry.radii)
            obj = geometry.object_ids[part]
            np.maximum.at(out[t], obj, -D.phi)
    return out


def object_distances(scene, points: np.ndarray, frame_ids: np.ndarray | None = None) -> np.ndarray:
    """(T, N, n_objects) unsigned distance (m) of world points ``points`` (T, N, 3) to each object's mesh."""
    import trimesh

    P = np.asarray(points, dtype=float)
    if P.ndim != 3 or P.shape[2] != 3:
        raise InputError(f"object_distances: points must be (T, N, 3), got {P.shape}")
    T, N = P.shape[:2]
    ids = np.arange(T) if frame_ids is None else np.asarray(frame_ids, dtype=np.int64)
    out = np.empty((T, N, len(scene.objects)))
    for k, o in enumerate(scene.objects):
        poses = [o.pose(int(t)) for t in ids]
        R = np.stack([r for r, _ in poses])
        p = np.stack([c for _, c in poses])
        local = np.einsum("tji,tnj->tni", R, P - p[:, None])  # R^T (x - p)
        mesh = trimesh.Trimesh(o.vertices, o.faces, process=False)
        _, d, _ = trimesh.proximity.closest_point(mesh, local.reshape(-1, 3))
        out[:, :, k] = d.reshape(T, N)
    return out


@dataclass(frozen=True)
class ContactPreservation:
    """Environment-contact preservation.

    Attributes:
        share: kept / source contacts (nan when the source has none).
        source_contacts: number of (frame, point) source contacts.
        kept: how many of them the robot keeps.
        per_object: share per object (nan without source contacts).
    """

    share: float
    source_contacts: int
    kept: int
    per_object: np.ndarray


def contact_preservation(scene, source_points: np.ndarray, robot_points: np.ndarray, tol: float = CONTACT_TOL,
                         frame_ids: np.ndarray | None = None) -> ContactPreservation:
    """Share of source environment contacts (distance <= ``tol``) the paired robot points keep.

    ``source_points`` and ``robot_points``: (T, N, 3) paired points (robot size, world frame).
    """
    S, R = np.asarray(source_points, float), np.asarray(robot_points, float)
    if S.shape != R.shape:
        raise InputError(f"contact_preservation: source and robot points must have one shape, got {S.shape} and {R.shape}")
    ds = object_distances(scene, S, frame_ids)
    src = ds <= tol
    cand = src.any(axis=2)
    # robot distances only where the source touches something
    tt, ii = np.nonzero(cand)
    dr = np.full(ds.shape, np.inf)
    if len(tt):
        ids = np.arange(len(S)) if frame_ids is None else np.asarray(frame_ids, dtype=np.int64)
        for t in np.unique(tt):
            sel = ii[tt == t]
            dr[t, sel] = object_distances(scene, R[t:t + 1, sel], ids[t:t + 1])[0]
    kept = src & (dr <= tol)
    n_src, n_kept = int(src.sum()), int(kept.sum())
    with np.errstate(invalid="ignore", divide="ignore"):
        per = kept.sum(axis=(0, 1)) / src.sum(axis=(0, 1))
    return ContactPreservation(n_kept / n_src if n_src else float("nan"), n_src, n_kept, per)


def _kabsch(A: np.ndarray, B: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(R, t) minimising sum |R a + t - b|^2 over paired rows of A, B (K, 3)."""
    ca, cb = A.mean(axis=0), B.mean(axis=0)
    U, _, Vt = np.linalg.svd((A - ca).T @ (B - cb))
    d = np.sign(np.linalg.det(Vt.T @ U.T))
    R = Vt.T @ np.diag([1.0, 1.0, d]) @ U.T
    return R, cb - R @ ca


def held_pose_error(obj, points: np.ndarray, frame_ids: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """((T,) translation error m, (T,) rotation error rad) of points (T, K, 3) relative to object ``obj``,
    each frame against the first (see the module docstring).  K >= 3 points, not collinear."""
    P = np.asarray(points, dtype=float)
    if P.ndim != 3 or P.shape[1] < 3:
        raise InputError(f"held_pose_error: points must be (T, K >= 3, 3), got {P.shape}")
    ids = np.arange(len(P)) if frame_ids is None else np.asarray(frame_ids, dtype=np.int64)
    local = np.empty_like(P)
    for t, f in enumerate(ids.tolist()):
        R, p = obj.pose(f)
        local[t] = (P[t] - p) @ R
    trans, rot = np.zeros(len(P)), np.zeros(len(P))
    for t in range(len(P)):
        R, _ = _kabsch(local[0], local[t])
        trans[t] = float(np.linalg.norm(local[t].mean(axis=0) - local[0].mean(axis=0)))
        rot[t] = float(np.arccos(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0)))
    return trans, rot


def scene_report(robot, result, scene, tol: float = 0.005, source=None, correspondence=None,
                 contact_points: int = 512) -> dict:
    """Scene metrics of a :class:`~umr_pin.io.result.RetargetResult` retargeted with ``scene``.

    The scene is placed as Stage II placed it: scaled by the result's ``scale`` about its
    ``extras/scene_centre``.  Returns ``{"objects": {name: {"max_depth", "mean_depth", "frame_share",
    "worst_frame"}}, "max_depth", "tolerance"}`` (metres; ``frame_share``: frames deeper than
    ``tol``), and with the ``source`` motion and the Stage I ``correspondence`` also
    ``"contacts"``: environment-contact preservation (:func:`contact_preservation`, 2 cm) over
    ``contact_points`` evenly spaced correspondence points, the source points scaled like the targets.

    Raises:
        InputError: the result does not say where Stage II placed the scene (no ``scene_centre``
            extra: it was solved without the scene, or resampled).
    """
    from umr_pin.correspondence.binding import interpolate
    from umr_pin.evaluate.geometry import joint_placements
    from umr_pin.robot.collision import CollisionSet
    from umr_pin.scene.decompose import with_convex_parts
    from umr_pin.scene.geometry import SceneGeometry

    centre = dict(result.extras).get("scene_centre")
    if centre is None:
        raise InputError("scene_report: the result has no extras/scene_centre; expected a result retargeted "
                         "with this scene and not resampled")
    centre, scale = np.asarray(centre, dtype=float), float(result.scale)
    qs, ids = np.asarray(result.qpos), np.asarray(result.frame_ids)
    placed = with_convex_parts(scene).scaled(scale, centre)
    pen = scene_penetration(robot.model, qs, CollisionSet(robot), SceneGeometry.build(placed), ids)
    objects = {}
    for k, o in enumerate(scene.objects):
        d = pen[:, k]
        objects[o.name] = {"max_depth": float(d.max()), "mean_depth": float(d.mean()),
                           "frame_share": float((d > tol).mean()), "worst_frame": int(d.argmax())}
    out = {"objects": objects, "max_depth": float(pen.max()) if pen.size else 0.0, "tolerance": float(tol)}
    if source is not None and correspondence is not None:
        c = correspondence
        sel = np.linspace(0, c.n_points - 1, min(contact_points, c.n_points)).astype(np.int64)
        src = centre + scale * (interpolate(source.vertices(ids), source.faces, np.asarray(c.human_faces)[sel],
                                            np.asarray(c.human_bary)[sel]) - centre)
        R, o = joint_placements(robot.model, qs)
        j = np.asarray(c.robot_joint_ids)[sel]
        rob = np.einsum("tnij,nj->tni", R[:, j], np.asarray(c.robot_local_points)[sel]) + o[:, j]
        cp = contact_preservation(placed, src, rob, frame_ids=ids)
        out["contacts"] = {"share": cp.share, "source_contacts": cp.source_contacts, "kept": cp.kept,
                           "per_object": {o.name: float(v) for o, v in zip(scene.objects, cp.per_object)},
                           "tolerance": CONTACT_TOL, "points": int(len(sel))}
    return out


__all__ = ["CONTACT_TOL", "ContactPreservation", "contact_preservation", "held_pose_error", "object_distances",
           "scene_penetration", "scene_report"]
