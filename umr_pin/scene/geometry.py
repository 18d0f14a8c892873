"""coal geometry of a scene: one ``coal.Convex`` hull per convex part, placed per frame.

Parts come from :mod:`umr_pin.scene.decompose` (object frame).  Hulls are built with qhull through a
coal BVH model (``buildConvexHull(False, "Qt")``, as for the robot in :mod:`umr_pin.robot.collision`).
At frame t part j of object k sits at the object's pose ``(R_k(t), p_k(t))``; a bounding sphere
(local AABB centre and radius) per part serves as broad phase.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import coal
import numpy as np

from umr_pin.errors import InputError
from umr_pin.scene.objects import Scene


def convex_shape(vertices: np.ndarray) -> coal.ConvexBase:
    """Convex hull (coal) of (P, 3) vertices."""
    v = np.asarray(vertices, dtype=float)
    bvh = coal.BVHModelOBBRSS()
    bvh.beginModel(0, len(v))
    bvh.addVertices(v)
    bvh.endModel()
    bvh.buildConvexHull(False, "Qt")
    shape = bvh.convex
    shape.computeLocalAABB()
    return shape


@dataclass(frozen=True)
class PlacedParts:
    """Every convex part of a scene at one frame.

    Attributes:
        shapes: the coal hulls (object frame).
        transforms: coal placements (object pose) of each part.
        centres: (P, 3) world bounding-sphere centres.
        radii: (P,) bounding-sphere radii (m).
        object_ids: (P,) int object index of each part.
        vertices: per part its hull vertices (object frame).
    """

    shapes: tuple = field(repr=False)
    transforms: tuple = field(repr=False)
    centres: np.ndarray
    radii: np.ndarray
    object_ids: np.ndarray
    vertices: tuple = field(default=(), repr=False)


@dataclass(frozen=True)
class SceneGeometry:
    """coal hulls of every convex part of ``scene`` (each object needs ``parts``).

    Build with :meth:`build`.
    """

    scene: Scene
    shapes: tuple = field(repr=False)
    object_ids: np.ndarray
    centres: np.ndarray
    radii: np.ndarray
    vertices: tuple = field(default=(), repr=False)

    @classmethod
    def build(cls, scene: Scene) -> SceneGeometry:
        shapes, ids, c, r, verts = [], [], [], [], []
        for k, o in enumerate(scene.objects):
            if not o.parts:
                raise InputError(f"{o.name}: no convex parts; run umr_pin.scene.decompose.with_convex_parts first")
            for p in o.parts:
                s = convex_shape(p)
                shapes.append(s)
                ids.append(k)
                c.append(np.asarray(s.aabb_center, dtype=float))
                r.append(float(s.aabb_radius))
                verts.append(np.asarray(s.points(), dtype=float).reshape(-1, 3))
        return cls(scene, tuple(shapes), np.array(ids, dtype=np.int64), np.array(c).reshape(-1, 3), np.array(r),
                   tuple(verts))

    def at(self, t: int) -> PlacedParts:
        """The parts placed at frame ``t`` (hull vertices in the object frame included)."""
        poses = [o.pose(t) for o in self.scene.objects]
        tfs, centres = [], np.empty_like(self.centres)
        for j, k in enumerate(self.object_ids.tolist()):
            R, p = poses[k]
            tfs.append(coal.Transform3s(R, p))
            centres[j] = R @ self.centres[j] + p
        return PlacedParts(self.shapes, tuple(tfs), centres, self.radii, self.object_ids, self.vertices)


__all__ = ["PlacedParts", "SceneGeometry", "convex_shape"]
