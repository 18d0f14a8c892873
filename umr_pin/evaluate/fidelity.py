"""Fidelity against the source through a point correspondence: position and normal errors per segment.

A correspondence pairs N robot points (fixed in joint frames) with N source surface points (a
triangle and barycentric weights on the source mesh).  At robot frame t showing source frame s(t),

    p_i(t) = R_{j_i}(q_t) l_i + o_{j_i}(q_t)                    robot point (world)
    y_i(t) = scale * sum_k b_ik v_{f_i,k}(s(t))                 scaled source point
    e_i(t) = |p_i(t) - y_i(t)| / H                              H = robot height (T-pose)
    a_i(t) = angle(R_{j_i} n_i, n^src_i(t))                     degrees; n^src from area-weighted
                                                                vertex normals (correspondence.binding)

The source is scaled about the world origin (the floor stays at z = 0).  Reported overall and per
segment label: mean and p95 of ``e`` (unitless, fraction of the robot height) and mean of ``a``.

Self-contact preservation: at each frame the source contacts are the pairs (i, k) of bound source
points closer than ``contact_dist`` (scaled metres; k-d tree ``query_pairs``) whose segments are
labelled, different and not adjacent (:data:`umr_pin.sources.segments.ADJACENT`); the robot keeps
one when ``|p_i - p_k| < keep_dist``.  Reported: the number of source contact pairs over the clip,
the share kept (recall) and the kept share per frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from umr_pin.correspondence.binding import interpolate, vertex_normals
from umr_pin.errors import InputError
from umr_pin.robot.kinematics import joint_placements
from umr_pin.sources.segments import SEGMENTS, adjacency_matrix


@dataclass(frozen=True)
class PointCorrespondence:
    """Robot points bound to source surface points.

    Attributes:
        robot_joint: (N,) int Pinocchio joint id of each robot point.
        robot_local: (N, 3) metres, in that joint's frame.
        robot_normal: (N, 3) unit normals in the joint frames, or ``None``.
        source_face: (N,) int triangle of the source mesh.
        source_barycentric: (N, 3) weights on that triangle.
        segment: (N,) int labels into :data:`umr_pin.sources.segments.SEGMENTS` (``-1``: none).
        scale: human-to-robot scale applied to the source points.
    """

    robot_joint: np.ndarray
    robot_local: np.ndarray
    robot_normal: np.ndarray | None
    source_face: np.ndarray
    source_barycentric: np.ndarray
    segment: np.ndarray
    scale: float = 1.0

    @classmethod
    def from_correspondence(cls, corr) -> "PointCorrespondence":
        """The evaluator's view of a Stage I :class:`umr_pin.correspondence.Correspondence`."""
        return cls(robot_joint=np.asarray(corr.robot_joint_ids), robot_local=np.asarray(corr.robot_local_points),
                   robot_normal=np.asarray(corr.robot_local_normals), source_face=np.asarray(corr.human_faces),
                   source_barycentric=np.asarray(corr.human_bary), segment=np.asarray(corr.segments),
                   scale=float(corr.scale))

    def __post_init__(self) -> None:
        n = len(np.asarray(self.robot_joint))
        for name in ("robot_local", "source_face", "source_barycentric", "segment"):
            if len(np.asarray(getattr(self, name))) != n:
                raise InputError(f"PointCorrespondence: '{name}' has {len(np.asarray(getattr(self, name)))} rows; "
                                 f"expected {n} like robot_joint")


def _contact_pairs(y: np.ndarray, seg: np.ndarray, allowed: np.ndarray, contact_dist: float) -> np.ndarray:
    """(m, 2) pairs of points ``y`` (N, 3) closer than ``contact_dist`` whose segment pair is ``allowed``."""
    from scipy.spatial import cKDTree

    pairs = cKDTree(y).query_pairs(contact_dist, output_type="ndarray")
    if len(pairs) == 0:
        return pairs.reshape(0, 2)
    a, b = seg[pairs[:, 0]], seg[pairs[:, 1]]
    ok = (a >= 0) & (b >= 0)
    ok[ok] = allowed[a[ok], b[ok]]
    return pairs[ok]


def fidelity(robot, qs: np.ndarray, source, source_ids: np.ndarray, corr: PointCorrespondence,
             contact_dist: float = 0.02, keep_dist: float = 0.03) -> dict:
    """Position / normal errors and self-contact preservation over configurations ``qs`` (T, nq).

    ``source_ids`` (T,) gives the source frame of each robot frame; ``contact_dist`` and
    ``keep_dist`` are the source contact and robot keep distances (metres, robot scale).
    """
    seg_all = np.asarray(corr.segment, dtype=np.int64)
    allowed = ~adjacency_matrix()
    n_src, n_kept, kept_series = 0, 0, []
    model, data = robot.model, robot.model.createData()
    H = float(robot.height)
    faces = np.asarray(source.faces)
    joint = np.asarray(corr.robot_joint, dtype=np.int64)
    errs, angs = [], []
    for ids, verts in source.chunks(np.asarray(source_ids)):
        y = corr.scale * interpolate(verts, faces, corr.source_face, corr.source_barycentric)  # (c, N, 3)
        for k in range(len(ids)):
            t = len(errs)
            pin.forwardKinematics(model, data, np.asarray(qs[t], dtype=float))
            R, o = joint_placements(data, np.arange(model.njoints))
            R, o = R[joint], o[joint]
            p = np.einsum("nij,nj->ni", R, corr.robot_local) + o
            errs.append(np.linalg.norm(p - y[k], axis=1) / H)
            pairs = _contact_pairs(y[k], seg_all, allowed, contact_dist)
            kept = np.linalg.norm(p[pairs[:, 0]] - p[pairs[:, 1]], axis=1) < keep_dist
            n_src, n_kept = n_src + len(pairs), n_kept + int(kept.sum())
            kept_series.append(kept.mean() if len(pairs) else np.nan)
            if corr.robot_normal is not None:
                nrm = interpolate(vertex_normals(verts[k], faces), faces, corr.source_face, corr.source_barycentric)
                nrm /= np.maximum(np.linalg.norm(nrm, axis=1, keepdims=True), 1e-12)
                n_rob = np.einsum("nij,nj->ni", R, corr.robot_normal)
                cos = np.clip(np.einsum("ni,ni->n", n_rob, nrm), -1.0, 1.0)
                angs.append(np.degrees(np.arccos(cos)))
    e = np.stack(errs)
    a = np.stack(angs) if angs else None
    out = {"position_error_mean": float(e.mean()), "position_error_p95": float(np.percentile(e, 95)),
           "normal_angle_mean_deg": float(a.mean()) if a is not None else None,
           "unit": "fraction of robot height", "segments": {}, "series": e.mean(axis=1),
           "self_contacts": {"source_pairs": n_src, "kept": n_kept,
                             "recall": n_kept / n_src if n_src else None,
                             "contact_dist": contact_dist, "keep_dist": keep_dist,
                             "kept_share_per_frame": np.asarray(kept_series)}}
    seg = np.asarray(corr.segment)
    for label in np.unique(seg):
        sel = seg == label
        name = SEGMENTS[int(label)] if 0 <= label < len(SEGMENTS) else "unlabelled"
        out["segments"][name] = {"position_error_mean": float(e[:, sel].mean()),
                                 "normal_angle_mean_deg": float(a[:, sel].mean()) if a is not None else None}
    return out
