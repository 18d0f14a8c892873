"""``Scene``: the environment of a motion, static meshes and moving objects with per-frame poses.

An object k is a triangle mesh in its own frame (vertices ``vertices_k`` (V, 3) metres) and a pose
per frame ``(p_k(t), R_k(t))`` (world frame of :mod:`umr_pin.conventions`, z up, metres), so its
world vertices at frame t are

    x(t) = R_k(t) v + p_k(t).

A static object has one pose for every frame (identity unless given).  Poses are stored as
(T, 7) rows ``px, py, pz, qx, qy, qz, qw`` (root-quaternion order of the project, x, y, z, w).

Human-to-robot scale (the same map as Stage II's targets, :mod:`umr_pin.retarget.targets`): with the
uniform scale sigma about the centre c, ``x -> c + sigma (x - c)``; for an object this is

    v -> sigma v,     p -> c + sigma (p - c),     R unchanged,

so a box the source stands on becomes a box the scaled source (and the robot) stands on.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from umr_pin.conventions import quat_xyzw_to_matrix
from umr_pin.errors import InputError

#: Largest accepted deviation of a pose quaternion's norm from 1.
QUAT_NORM_TOL = 1e-3


def identity_poses(n: int = 1) -> np.ndarray:
    """(n, 7) identity poses (zero position, quaternion x, y, z, w = 0, 0, 0, 1)."""
    out = np.zeros((n, 7))
    out[:, 6] = 1.0
    return out


@dataclass(frozen=True)
class SceneObject:
    """One environment object: a mesh in its own frame and its world pose per frame.

    Attributes:
        name: identifies the object in messages and metrics (e.g. the file name).
        vertices: (V, 3) float, metres, object frame.
        faces: (F, 3) int, triangles.
        poses: (T, 7) float ``px, py, pz, qx, qy, qz, qw`` per frame, or (1, 7) for a static object.
        held: the source holds this object (it gets the relative pose metric).
        parts: convex parts (each (P_k, 3) vertices in the object frame) for collision queries;
            empty until :func:`umr_pin.scene.decompose.with_convex_parts` fills them.
    """

    name: str
    vertices: np.ndarray
    faces: np.ndarray
    poses: np.ndarray = field(default_factory=identity_poses)
    held: bool = False
    parts: tuple[np.ndarray, ...] = ()

    def __post_init__(self) -> None:
        v = np.asarray(self.vertices, dtype=float)
        f = np.asarray(self.faces)
        P = np.asarray(self.poses, dtype=float)
        if v.ndim != 2 or v.shape[1] != 3 or len(v) < 4:
            raise InputError(f"{self.name}: mesh vertices must be (V >= 4, 3), got {v.shape}")
        if not np.isfinite(v).all():
            raise InputError(f"{self.name}: mesh vertices hold NaN or infinite values")
        if f.ndim != 2 or f.shape[1] != 3 or len(f) == 0 or not np.issubdtype(f.dtype, np.integer):
            raise InputError(f"{self.name}: mesh faces must be a non-empty (F, 3) integer array, got {f.shape}")
        if f.min() < 0 or f.max() >= len(v):
            raise InputError(f"{self.name}: mesh faces index vertices outside 0..{len(v) - 1}")
        if P.ndim != 2 or P.shape[1] != 7 or len(P) == 0:
            raise InputError(f"{self.name}: poses must be (T, 7) rows px,py,pz,qx,qy,qz,qw, got {P.shape}")
        check_poses(P, self.name)
        object.__setattr__(self, "vertices", v)
        object.__setattr__(self, "faces", f.astype(np.int64))
        object.__setattr__(self, "poses", P)
        object.__setattr__(self, "parts", tuple(np.asarray(p, dtype=float) for p in self.parts))

    @property
    def static(self) -> bool:
        """One pose for the whole clip."""
        return len(self.poses) == 1

    def pose(self, t: int) -> tuple[np.ndarray, np.ndarray]:
        """(R (3, 3), p (3,)) of frame ``t`` (a static object ignores ``t``)."""
        row = self.poses[0 if self.static else int(t)]
        return quat_xyzw_to_matrix(row[3:]), row[:3].copy()

    def world_vertices(self, t: int) -> np.ndarray:
        """(V, 3) world vertices at frame ``t``."""
        R, p = self.pose(t)
        return self.vertices @ R.T + p

    def scaled(self, scale: float, centre: np.ndarray) -> SceneObject:
        """The object under ``x -> centre + scale (x - centre)`` (see the module docstring)."""
        c = np.asarray(centre, dtype=float).reshape(3)
        P = self.poses.copy()
        P[:, :3] = c + scale * (P[:, :3] - c)
        return replace(self, vertices=self.vertices * scale, poses=P,
                       parts=tuple(p * scale for p in self.parts))


def check_poses(P: np.ndarray, source: str, first_line: int = 0) -> None:
    """Raise :class:`InputError` naming ``source`` and the row (``first_line + row``, 1-based) of the
    first non-finite pose or quaternion whose norm is not 1 (tolerance :data:`QUAT_NORM_TOL`)."""
    bad = np.flatnonzero(~np.isfinite(P).all(axis=1))
    if bad.size:
        raise InputError(f"{source}: line {first_line + bad[0] + 1} holds NaN or infinite values; expected "
                         f"finite px,py,pz,qx,qy,qz,qw")
    norm = np.linalg.norm(P[:, 3:7], axis=1)
    bad = np.flatnonzero(np.abs(norm - 1.0) > QUAT_NORM_TOL)
    if bad.size:
        raise InputError(f"{source}: line {first_line + bad[0] + 1} has a quaternion of norm {norm[bad[0]]:.4g}; "
                         f"expected a unit quaternion qx,qy,qz,qw")


@dataclass(frozen=True)
class Scene:
    """Static meshes and moving objects of one clip.

    Attributes:
        objects: the objects; every moving object has the same number of frames T.
    """

    objects: tuple[SceneObject, ...] = ()

    def __post_init__(self) -> None:
        object.__setattr__(self, "objects", tuple(self.objects))
        names = [o.name for o in self.objects]
        if len(set(names)) != len(names):
            raise InputError(f"scene: object names must be unique, got {names}")
        lengths = {len(o.poses) for o in self.objects if not o.static}
        if len(lengths) > 1:
            raise InputError(f"scene: moving objects have different numbers of frames {sorted(lengths)}; "
                             f"expected one pose per frame of the clip for each")

    def __len__(self) -> int:
        return len(self.objects)

    @property
    def n_frames(self) -> int | None:
        """Frames of the moving objects, ``None`` when every object is static."""
        for o in self.objects:
            if not o.static:
                return len(o.poses)
        return None

    def check_frames(self, n_frames: int, source: str = "scene") -> None:
        """Raise :class:`InputError` when moving objects do not have ``n_frames`` poses."""
        n = self.n_frames
        if n is not None and n != n_frames:
            raise InputError(f"{source}: object poses have {n} frames but the motion has {n_frames}; expected "
                             f"one pose per motion frame")

    def scaled(self, scale: float, centre: np.ndarray) -> Scene:
        """Every object under ``x -> centre + scale (x - centre)``."""
        if not (np.isfinite(scale) and scale > 0):
            raise InputError(f"scene: scale must be positive, got {scale}")
        return Scene(tuple(o.scaled(scale, centre) for o in self.objects))

    def with_frames(self, frame_ids: np.ndarray) -> Scene:
        """The scene restricted to ``frame_ids`` (moving objects keep those poses)."""
        ids = np.asarray(frame_ids, dtype=np.int64)
        return Scene(tuple(o if o.static else replace(o, poses=o.poses[ids]) for o in self.objects))

    def by_name(self, name: str) -> SceneObject:
        for o in self.objects:
            if o.name == name:
                return o
        raise InputError(f"scene: no object named {name!r}; expected one of {[o.name for o in self.objects]}")


def box_mesh(extents: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(vertices (8, 3), faces (12, 3)) of an axis-aligned box centred at the origin, outward normals."""
    import trimesh

    m = trimesh.creation.box(extents=np.asarray(extents, dtype=float))
    return np.asarray(m.vertices, dtype=float), np.asarray(m.faces, dtype=np.int64)


__all__ = ["QUAT_NORM_TOL", "Scene", "SceneObject", "box_mesh", "check_poses", "identity_poses"]
