"""Environment surface samples: area-weighted points on every object, moved with the object per frame.

Each object's mesh is sampled in its own frame with
:func:`umr_pin.sampling.sample_even` (area-weighted candidates thinned by farthest-point
sampling, the reference's 1024 points per object), so point m of object k is fixed in that frame and
at frame t lies at

    o_m(t) = R_k(t) u_m + p_k(t)          (M, 3) metres, world frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from umr_pin.sampling import sample_even
from umr_pin.scene.objects import Scene

#: Reference points per object.
POINTS_PER_OBJECT = 1024


@dataclass(frozen=True)
class EnvironmentPoints:
    """Samples of every object of a scene.

    Attributes:
        scene: the scene sampled.
        local: (M, 3) metres, each point in its object's frame.
        normals: (M, 3) unit outward face normals, object frame.
        object_ids: (M,) int, index of the object each point belongs to.
    """

    scene: Scene
    local: np.ndarray
    normals: np.ndarray
    object_ids: np.ndarray

    def __len__(self) -> int:
        return len(self.local)

    def world(self, t: int) -> np.ndarray:
        """(M, 3) world positions at frame ``t``."""
        out = np.empty_like(self.local)
        for k, o in enumerate(self.scene.objects):
            m = self.object_ids == k
            R, p = o.pose(t)
            out[m] = self.local[m] @ R.T + p
        return out


def sample_scene(scene: Scene, count: int = POINTS_PER_OBJECT, seed: int = 0) -> EnvironmentPoints:
    """``count`` points per object (seed ``seed + k`` for object k), in the objects' frames."""
    loc, nrm, ids = [], [], []
    for k, o in enumerate(scene.objects):
        s = sample_even(o.vertices, o.faces, count, seed + k)
        tri = o.vertices[o.faces[s.face_ids]]
        n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        loc.append(s.points)
        nrm.append(n / np.linalg.norm(n, axis=1, keepdims=True))
        ids.append(np.full(count, k, dtype=np.int64))
    if not loc:
        return EnvironmentPoints(scene, np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0, np.int64))
    return EnvironmentPoints(scene, np.concatenate(loc), np.concatenate(nrm), np.concatenate(ids))


__all__ = ["POINTS_PER_OBJECT", "EnvironmentPoints", "sample_scene"]
