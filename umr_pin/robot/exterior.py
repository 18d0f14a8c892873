"""Exterior faces of a triangle soup: the faces an outside observer can see (UMR "first hit" filter).

Robot visual meshes often hold hidden inner shells and faces buried where links overlap; sampling
them would put points inside the robot.  A face ``f`` with centre ``c_f`` is tested from the 26
view directions ``d`` of the 3 x 3 x 3 grid minus its centre (normalised)::

    origin = c_f + D d,   direction = -d,   D = max(2 * bbox diagonal, 1 m)

and is *exterior* when Embree's first hit is ``f`` itself in at least ``min_views`` (2) views.

The first hit of that ray is ``f`` exactly when nothing lies on the segment from ``c_f`` to the
ray origin, so each view is cast the other way, as an Embree *occlusion* query from
``c_f + eps d`` along ``+d`` with length ``D`` (``eps`` = 1e-4 m, the reference's nudge): the same
answer (99.9 % agreement measured on GR1T2; they differ only for faces with another face within
``eps`` of their centre) at about 2.5x less cost, because an occlusion ray stops at any hit and
the rays of hidden faces end on the shell right around them.

The same rays orient the face: a ray travelling along ``-d`` that first hits ``f`` arrives from
its outside, so the outward normal satisfies ``n . d > 0``.  The sign of ``sum_views (n_f . d)``
over the views that hit ``f`` tells whether the stored winding points out (+1) or in (-1); this
makes normals outward even on meshes with inconsistent winding.

Speed: a face stops being tested once it has ``min_views`` hits (it cannot become hidden again),
and the six axis views go first, so most exterior faces need 2-4 rays; hidden faces need all 26.
"""

from __future__ import annotations

import itertools
import logging
from dataclasses import dataclass

import numpy as np
import trimesh

log = logging.getLogger(__name__)

#: A face is exterior when it is the first hit in at least this many of the 26 views (reference value).
MIN_VIEWS = 2
#: Smallest ray start distance (m) (reference value).
MIN_RAY_DISTANCE = 1.0
#: Offset (m) of a ray's start from the face it leaves (the reference's nudge).
RAY_NUDGE = 1e-4
#: A view in the plane of a face (|n . d| below this) cannot hit it and is not counted.
MIN_VIEW_COSINE = 1e-3


def view_directions() -> np.ndarray:
    """(26, 3) unit view directions: the 3 x 3 x 3 grid minus its centre, axis views first."""
    grid = np.array([d for d in itertools.product((-1, 0, 1), repeat=3) if any(d)], dtype=float)
    order = np.argsort(np.abs(grid).sum(axis=1), kind="stable")  # 6 axis, 12 edge, 8 corner views
    grid = grid[order]
    return grid / np.linalg.norm(grid, axis=1, keepdims=True)


@dataclass(frozen=True)
class ExteriorFaces:
    """Result of :func:`exterior_faces`.

    Attributes:
        mask: (F,) bool, the face is exterior.
        hits: (F,) int, views in which the face was the first hit (counting stops at ``min_views``).
        outward: (F,) +1 when the face's winding normal ``(b - a) x (c - a)`` points outward, -1 when
            it points inward, 0 for faces never hit.
        rays: number of rays cast.
    """

    mask: np.ndarray
    hits: np.ndarray
    outward: np.ndarray
    rays: int


def ray_intersector(vertices: np.ndarray, faces: np.ndarray):
    """An Embree-backed ``trimesh`` ray intersector for the mesh (raises ImportError without embreex).

    Embree is required: the pure-python intersector is two orders of magnitude slower.
    """
    from trimesh.ray.ray_pyembree import RayMeshIntersector

    mesh = trimesh.Trimesh(vertices=np.asarray(vertices, dtype=float), faces=np.asarray(faces), process=False)
    return RayMeshIntersector(mesh)


class _OcclusionScene:
    """An Embree scene of one triangle mesh answering "does the segment o + t d, 0 < t < D, hit it?".

    Built with ``embreex`` directly (what trimesh's Embree intersector wraps) because trimesh exposes
    only first-hit queries; vertices are shifted to their minimum corner before the float32 cast.
    """

    def __init__(self, vertices: np.ndarray, faces: np.ndarray):
        from embreex import rtcore_scene
        from embreex.mesh_construction import TriangleMesh

        self.origin = vertices.min(axis=0) if len(vertices) else np.zeros(3)
        self.scene = rtcore_scene.EmbreeScene()
        TriangleMesh(scene=self.scene, vertices=(vertices - self.origin).astype(np.float32),
                     indices=np.asarray(faces, dtype=np.int32))

    def occluded(self, origins: np.ndarray, direction: np.ndarray, length: float) -> np.ndarray:
        """(n,) bool: the ray from each origin along the unit ``direction`` hits a face within ``length``."""
        o = np.ascontiguousarray(origins - self.origin, dtype=np.float32)
        d = np.ascontiguousarray(np.broadcast_to(direction, o.shape), dtype=np.float32)
        res = self.scene.run(o, d, query="OCCLUDED", dists=np.full(len(o), length, dtype=np.float32))
        return np.asarray(res) != -1


def exterior_faces(vertices: np.ndarray, faces: np.ndarray, min_views: int = MIN_VIEWS,
                   ray_distance: float | None = None) -> ExteriorFaces:
    """Classify the faces of a triangle soup as exterior (visible from outside) or hidden.

    Args:
        vertices: (V, 3) float, metres (any frame; the classification is frame-independent).
        faces: (F, 3) int triangles (winding may be inconsistent).
        min_views: views in which a face must be the first hit.
        ray_distance: start distance D of the rays (m); default ``max(2 * bbox diagonal, 1 m)``.

    Returns:
        :class:`ExteriorFaces`.
    """
    v = np.asarray(vertices, dtype=float)
    f = np.asarray(faces, dtype=np.int64)
    n_faces = len(f)
    tri = v[f]
    centres = tri.mean(axis=1)
    winding = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    unit = winding / np.maximum(np.linalg.norm(winding, axis=1, keepdims=True), 1e-300)
    if ray_distance is None:
        diag = float(np.linalg.norm(v.max(axis=0) - v.min(axis=0))) if len(v) else 0.0
        ray_distance = max(2.0 * diag, MIN_RAY_DISTANCE)
    scene = _OcclusionScene(v, f)
    hits = np.zeros(n_faces, dtype=np.int64)
    vote = np.zeros(n_faces)
    rays = 0
    for d in view_directions():
        todo = np.flatnonzero(hits < min_views)
        if todo.size == 0:
            break
        todo = todo[np.abs(unit[todo] @ d) > MIN_VIEW_COSINE]
        seen = todo[~scene.occluded(centres[todo] + RAY_NUDGE * d, d, ray_distance)]
        rays += todo.size
        hits[seen] += 1
        vote[seen] += winding[seen] @ d
    mask = hits >= min_views
    outward = np.sign(vote).astype(np.int64)
    log.debug("exterior filter: %d of %d faces exterior, %d rays", int(mask.sum()), n_faces, rays)
    return ExteriorFaces(mask=mask, hits=hits, outward=outward, rays=rays)
