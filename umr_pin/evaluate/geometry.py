"""The robot's geometry reduced to what the metrics need: convex-hull vertices per geometry object.

The meshes are the ones :func:`umr_pin.robot.surface.link_geometry` picks for each link (visual,
else collision, else skeleton capsules), in the frame of the link's joint.

For any direction ``d`` the extreme point of a point set along ``d`` is a vertex of its convex hull,
so the lowest point of a mesh at any pose,

    min_v z(M_j(q) v) = min_{v in hull vertices} z(M_j(q) v),

is *exact* on the hull vertices (``M_j`` is the placement of the geometry's parent joint).  The G1's
visual meshes hold ~870k vertices; their hulls a few thousand, so floor and foot metrics are exact
and cheap.  The hulls come from ``scipy.spatial.ConvexHull`` (qhull) on the mesh vertices.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from scipy.spatial import ConvexHull, QhullError

from umr_pin.errors import InputError
from umr_pin.robot.kinematics import joint_placements as placements_now

log = logging.getLogger(__name__)

#: Frames per chunk of the vectorised per-frame computations.
CHUNK = 256


@dataclass(frozen=True)
class HullPoints:
    """Hull vertices of every geometry object, in the frames of their parent joints.

    Attributes:
        local: (P, 3) metres, each point in its parent joint's frame.
        joint: (P,) int Pinocchio joint id each point is fixed to.
        link: (P,) int index into ``link_names`` of the link (BODY frame) owning the geometry.
        link_names: names of the links that own geometry.
    """

    local: np.ndarray
    joint: np.ndarray
    link: np.ndarray
    link_names: tuple[str, ...]

    def world(self, model: pin.Model, data: pin.Data, q: np.ndarray) -> np.ndarray:
        """(P, 3) world positions of the points at configuration ``q`` (nq,)."""
        pin.forwardKinematics(model, data, np.asarray(q, dtype=float))
        R, t = placements_now(data, np.arange(model.njoints))
        return np.einsum("pij,pj->pi", R[self.joint], self.local) + t[self.joint]

    def world_trajectory(self, model: pin.Model, qs: np.ndarray) -> np.ndarray:
        """(T, P, 3) world positions for configurations ``qs`` (T, nq); memory T * P * 24 bytes."""
        data = model.createData()
        return np.stack([self.world(model, data, q) for q in np.asarray(qs, dtype=float)])

    def lowest_heights(self, R: np.ndarray, o: np.ndarray, chunk: int = CHUNK) -> np.ndarray:
        """(T,) height of the lowest point per frame from joint placements ``R`` (T, J, 3, 3), ``o`` (T, J, 3).

        Per joint j only the z row is needed, ``z = l R_j[2]^T + o_j[2]``; frames go in chunks so
        memory stays ``chunk * P`` numbers whatever the clip length.
        """
        T = len(R)
        out = np.full(T, np.inf)
        for j in np.unique(self.joint):
            pts = self.local[self.joint == j]  # (P_j, 3)
            for s in range(0, T, chunk):
                z = np.einsum("pk,tk->tp", pts, R[s:s + chunk, j, 2, :]) + o[s:s + chunk, j, 2, None]
                out[s:s + chunk] = np.minimum(out[s:s + chunk], z.min(axis=1))
        return out


def joint_placements(model: pin.Model, qs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World rotations (T, J, 3, 3) and positions (T, J, 3) of every joint (J = model.njoints) at ``qs``."""
    data = model.createData()
    qs = np.asarray(qs, dtype=float)
    R = np.empty((len(qs), model.njoints, 3, 3))
    o = np.empty((len(qs), model.njoints, 3))
    every = np.arange(model.njoints)
    for t, q in enumerate(qs):
        pin.forwardKinematics(model, data, q)
        R[t], o[t] = placements_now(data, every)
    return R, o


def unique_rows(v: np.ndarray) -> np.ndarray:
    """The distinct rows of ``v`` (N, 3) in lexicographic order: ``np.unique(v, axis=0)`` by one
    ``lexsort`` of the columns (np.unique sorts the rows as records: 0.7 s of the G1's ~870k
    visual-mesh vertices, this 0.1 s).  Not ``trimesh.grouping.unique_rows`` (the collision hulls'
    dedupe): it keeps first occurrences in input order, and qhull's hull of the same points in
    that order has another vertex set (near-coplanar points) on 1 G1, 5 Talos, 3 GR1T2 and 2 GR3
    links."""
    v = np.asarray(v, dtype=float).reshape(-1, 3)
    if len(v) < 2:
        return v.copy()
    s = v[np.lexsort((v[:, 2], v[:, 1], v[:, 0]))]
    new = np.ones(len(s), dtype=bool)
    new[1:] = (s[1:] != s[:-1]).any(axis=1)
    return s[new]


def _hull_vertices(v: np.ndarray) -> np.ndarray:
    if len(v) < 5:
        return v
    try:
        return v[ConvexHull(v).vertices]
    except QhullError:  # flat or degenerate geometry: keep every vertex (still exact)
        return v


def robot_parts(robot) -> dict[int, list]:
    """Per joint id, the meshes (joint frame) that stand for its link.

    The choice of :func:`umr_pin.robot.surface.link_geometry` (visual, else collision, else skeleton
    capsules for geometry-poor robots), measured in the neutral configuration.
    """
    geo = getattr(robot, "link_geometry", None)  # RobotModel caches it (one choice for every user)
    if geo is None:
        from umr_pin.robot.surface import link_geometry

        geo = link_geometry(robot, robot.neutral())
    return geo.parts(("visual", "collision"))


def hull_points(robot) -> HullPoints:
    """Hull vertices of the meshes standing for each link (:func:`robot_parts`), in joint frames.

    A :class:`~umr_pin.robot.model.RobotModel` computes them once (its ``hull_points``, read-only
    arrays): the retargeter's floor corners and the evaluator both read them (1.1 s on the G1,
    whose visual meshes hold ~870k vertices).

    Args:
        robot: a :class:`umr_pin.robot.model.RobotModel` (or any object with its geometry).
    """
    cached = getattr(robot, "hull_points", None)
    if isinstance(cached, HullPoints):
        return cached
    return compute_hull_points(robot)


def compute_hull_points(robot) -> HullPoints:
    """:func:`hull_points` computed afresh (read-only arrays)."""
    local, joint, link = [], [], []
    names: list[str] = []
    for jid, parts in sorted(robot_parts(robot).items()):
        for part in parts:
            v = _hull_vertices(unique_rows(part.mesh.vertices))
            if part.link_name not in names:
                names.append(part.link_name)
            local.append(v)
            joint.append(np.full(len(v), jid, dtype=np.int64))
            link.append(np.full(len(v), names.index(part.link_name), dtype=np.int64))
    if not local:
        raise InputError(f"{robot.spec.description}: the robot has no geometry and no skeleton to stand for it")
    arrays = [np.concatenate(local), np.concatenate(joint), np.concatenate(link)]
    for a in arrays:
        a.flags.writeable = False  # shared by every reader of the robot's hulls
    return HullPoints(*arrays, tuple(names))
