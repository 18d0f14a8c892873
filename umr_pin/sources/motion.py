"""``SurfaceMotion``: the moving exterior surface of a human, the only thing Stage I/II read.

A surface motion is a canonical template mesh (the T-pose) plus posed vertices over time.  Posed
vertices are produced on demand, in chunks of frames, by a ``pose_fn`` supplied by the adapter, so a
10-minute clip at 120 fps never sits in memory whole.

Conventions: world frame of :mod:`umr_pin.conventions` (z up, metres, facing +x at the start), the
template stands on z = 0.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Iterator, Sequence

import numpy as np

from umr_pin.errors import InputError

#: ``pose_fn(frame_ids) -> (len(frame_ids), V, 3) float`` metres, world frame.
PoseFn = Callable[[np.ndarray], np.ndarray]
#: ``subset_pose_fn(frame_ids, vertex_ids) -> (len(frame_ids), len(vertex_ids), 3)``: the same vertices
#: as ``pose_fn(frame_ids)[:, vertex_ids]``, computed for those vertices only.
SubsetPoseFn = Callable[[np.ndarray, np.ndarray], np.ndarray]


@dataclass(frozen=True)
class SurfaceMotion:
    """A template mesh and its posed vertices over time.

    Attributes:
        template: (V, 3) float, metres, world frame; the canonical T-pose standing on z = 0, facing +x.
        faces: (F, 3) int, triangle vertex indices, counter-clockwise seen from outside.
        segments: (V,) int labels into :data:`umr_pin.sources.segments.SEGMENTS`, or ``None`` for an
            unsegmented source (Stage II then uses the reference's "uniform" mode).
        fps: frames per second of the posed vertices.
        n_frames: number of frames.
        pose_fn: callable returning posed vertices for an array of frame indices.
        provenance: where the motion came from (``path``, ``format``, ``hash``, body-model settings).
        joints_fn: optional callable returning (len(ids), J, 3) skeleton joint positions (diagnostics).
        joint_names: names of the joints of ``joints_fn``.
        valid: optional (n_frames,) bool mask of frames the source marks as valid.
        subset_pose_fn: optional :data:`SubsetPoseFn` (skinned bodies pose a few vertices for a
            fraction of the cost); without it :meth:`vertices` poses everything and indexes.
        lowest_candidates: optional zero-argument callable giving vertex ids among which the lowest
            posed vertex of every frame lies (to within a few millimetres), so the frame's lowest
            point can be found from a subset; ``None``: every vertex.
    """

    template: np.ndarray
    faces: np.ndarray
    segments: np.ndarray | None
    fps: float
    n_frames: int
    pose_fn: PoseFn = field(repr=False)
    provenance: dict = field(default_factory=dict)
    joints_fn: PoseFn | None = field(default=None, repr=False)
    joint_names: tuple[str, ...] = ()
    valid: np.ndarray | None = None
    subset_pose_fn: SubsetPoseFn | None = field(default=None, repr=False)
    lowest_candidates: Callable[[], np.ndarray] | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        name = self.provenance.get("path", "surface motion")
        t = np.asarray(self.template)
        f = np.asarray(self.faces)
        if t.ndim != 2 or t.shape[1] != 3:
            raise InputError(f"{name}: template must be (V, 3), got {t.shape}")
        if f.ndim != 2 or f.shape[1] != 3:
            raise InputError(f"{name}: faces must be (F, 3), got {f.shape}")
        if f.size and (f.min() < 0 or f.max() >= len(t)):
            raise InputError(f"{name}: faces index vertices outside 0..{len(t) - 1}")
        if self.segments is not None and np.asarray(self.segments).shape != (len(t),):
            raise InputError(f"{name}: segments must be ({len(t)},), got {np.asarray(self.segments).shape}")
        if not np.isfinite(t).all():
            raise InputError(f"{name}: template holds NaN or infinite values")
        if self.n_frames <= 0:
            raise InputError(f"{name}: the clip has no frames")
        if not (self.fps > 0 and np.isfinite(self.fps)):
            raise InputError(f"{name}: fps must be positive, got {self.fps}")

    @property
    def n_vertices(self) -> int:
        return int(len(self.template))

    @property
    def duration(self) -> float:
        """Length of the clip in seconds."""
        return self.n_frames / self.fps

    def vertices(self, frame_ids: Sequence[int] | np.ndarray,
                 vertex_ids: np.ndarray | None = None) -> np.ndarray:
        """Posed vertices (len(frame_ids), V, 3) for the given frames (metres, world frame); with
        ``vertex_ids`` (n,) only those, (len(frame_ids), n, 3)."""
        ids = np.asarray(frame_ids, dtype=np.int64).reshape(-1)
        if ids.size and (ids.min() < 0 or ids.max() >= self.n_frames):
            raise IndexError(f"frame ids must lie in 0..{self.n_frames - 1}")
        if vertex_ids is not None:
            vids = np.asarray(vertex_ids, dtype=np.int64).reshape(-1)
            if vids.size and (vids.min() < 0 or vids.max() >= self.n_vertices):
                raise IndexError(f"vertex ids must lie in 0..{self.n_vertices - 1}")
            if self.subset_pose_fn is None:
                return self.vertices(ids)[:, vids]
            out = np.asarray(self.subset_pose_fn(ids, vids))
            if out.shape != (len(ids), len(vids), 3):
                raise ValueError(f"subset_pose_fn returned {out.shape}, expected {(len(ids), len(vids), 3)}")
            return out
        out = np.asarray(self.pose_fn(ids))
        if out.shape != (len(ids), self.n_vertices, 3):
            raise ValueError(f"pose_fn returned {out.shape}, expected {(len(ids), self.n_vertices, 3)}")
        return out

    def joints(self, frame_ids: Sequence[int] | np.ndarray) -> np.ndarray | None:
        """Skeleton joint positions (len(frame_ids), J, 3), or ``None`` when the source has none."""
        if self.joints_fn is None:
            return None
        return np.asarray(self.joints_fn(np.asarray(frame_ids, dtype=np.int64).reshape(-1)))

    def chunks(self, frame_ids: Sequence[int] | np.ndarray | None = None,
               chunk_size: int = 256) -> Iterator[tuple[np.ndarray, np.ndarray]]:
        """Yield ``(ids, vertices)`` over ``frame_ids`` (default: every frame) in chunks of ``chunk_size``."""
        ids = np.arange(self.n_frames) if frame_ids is None else np.asarray(frame_ids, dtype=np.int64)
        for s in range(0, len(ids), chunk_size):
            sub = ids[s:s + chunk_size]
            yield sub, self.vertices(sub)

    def with_frames(self, frame_ids: Sequence[int] | np.ndarray, fps: float | None = None) -> "SurfaceMotion":
        """A view of this motion restricted to (or resampled at) ``frame_ids``; nothing is computed."""
        ids = np.asarray(frame_ids, dtype=np.int64)
        base_pose, base_joints, base_subset = self.pose_fn, self.joints_fn, self.subset_pose_fn
        return SurfaceMotion(
            template=self.template, faces=self.faces, segments=self.segments,
            fps=self.fps if fps is None else fps, n_frames=len(ids),
            pose_fn=lambda sub: base_pose(ids[sub]),
            provenance=dict(self.provenance),
            joints_fn=None if base_joints is None else (lambda sub: base_joints(ids[sub])),
            joint_names=self.joint_names,
            valid=None if self.valid is None else np.asarray(self.valid)[ids],
            subset_pose_fn=None if base_subset is None else (lambda sub, vids: base_subset(ids[sub], vids)),
            lowest_candidates=self.lowest_candidates,
        )
