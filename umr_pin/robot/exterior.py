"""Exterior faces of a triangle soup: the faces an outside observer can see (UMR "first hit" filter).

Robot visual meshes often hold hidden inner shells and faces buried where links overlap; sampling
them would put points inside the robot.  A face ``f`` with centre ``c_f`` is tested from the 26
view directions ``d`` of the 3 x 3 x 3 grid minus its centre (normalised)::

    origin = c_f + D d,   direction = -d,   D = max(2 * bbox diagonal, 1 m)

and is *exterior* when Embree's first hit is ``f`` itself in at least ``min_views`` (2) views.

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


def exterior_faces(vertices: np.ndarray, faces: np.ndarray, min_views: int = MIN_VIEWS,
                   ray_distance: float | None = None, intersector=None) -> ExteriorFaces:
    """Classify the faces of a triangle soup as exterior (visible from outside) or hidden.

    Args:
        vertices: (V, 3) float, metres (any frame; the classification is frame-independent).
        faces: (F, 3) int triangles (winding may be inconsistent).
        min_views: views in which a face must be the first hit.
        ray_distance: start distance D of the rays (m); default ``max(2 * bbox diagonal, 1 m)``.
        intersector: a :func:`ray_intersector` of the same mesh, to reuse its BVH.

    Returns:
        :class:`ExteriorFaces`.
    """
    v = np.asarray(vertices, dtype=float)
    f = np.asarray(faces, dtype=np.int64)
    n_faces = len(f)
    tri = v[f]
    centres = tri.mean(axis=1)
    winding = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    if ray_distance is None:
        diag = float(np.linalg.norm(v.max(axis=0) - v.min(axis=0))) if len(v) else 0.0
        ray_distance = max(2.0 * diag, MIN_RAY_DISTANCE)
    ri = intersector if intersector is not None else ray_intersector(v, f)
    hits = np.zeros(n_faces, dtype=np.int64)
    vote = np.zeros(n_faces)
    rays = 0
    for d in view_directions():
        todo = np.flatnonzero(hits < min_views)
        if todo.size == 0:
            break
        origins = centres[todo] + ray_distance * d
        first = ri.intersects_first(origins, np.broadcast_to(-d, origins.shape))
        rays += todo.size
        own = first == todo
        hits[todo[own]] += 1
        vote[todo[own]] += winding[todo[own]] @ d
    mask = hits >= min_views
    outward = np.sign(vote).astype(np.int64)
    log.debug("exterior filter: %d of %d faces exterior, %d rays", int(mask.sum()), n_faces, rays)
    return ExteriorFaces(mask=mask, hits=hits, outward=outward, rays=rays)
