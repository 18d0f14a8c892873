"""Surface sampling: area-weighted candidates on a triangle mesh, then farthest-point sampling.

Reference (UMR section 1.3): faces with area <= 1e-12 are dropped, faces are drawn with probability
proportional to their area (with replacement), and a point is placed uniformly inside its triangle
with ``r1 = sqrt(u)``, ``r2 = v``::

    p = (1 - r1) a + r1 (1 - r2) b + r1 r2 c,     u, v ~ U(0, 1)

Candidates (N x oversample, 8 in the reference) are then thinned to N points by farthest-point
sampling (FPS), which spreads the points evenly over the surface.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from umr_pin.errors import InputError

#: Faces with an area at or below this (m^2) are never sampled (reference value).
MIN_FACE_AREA = 1e-12
#: Candidates per final point before farthest-point sampling (reference value).
OVERSAMPLE = 8


@dataclass(frozen=True)
class SurfaceSamples:
    """Points on a triangle mesh with their binding.

    Attributes:
        points: (M, 3) float64, same frame and units as the mesh vertices.
        face_ids: (M,) int64 index of the triangle each point lies on.
        barycentric: (M, 3) float64 weights of the triangle's three vertices (rows sum to 1).
    """

    points: np.ndarray
    face_ids: np.ndarray
    barycentric: np.ndarray

    def take(self, index: np.ndarray) -> SurfaceSamples:
        """The subset ``index`` (e.g. the result of :func:`farthest_point_sampling`)."""
        index = np.asarray(index, dtype=np.int64)
        return SurfaceSamples(self.points[index], self.face_ids[index], self.barycentric[index])


def _check_mesh(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    v = np.asarray(vertices, dtype=float)
    f = np.asarray(faces)
    if v.ndim != 2 or v.shape[1] != 3:
        raise InputError(f"mesh vertices must be (V, 3), got {v.shape}")
    if f.ndim != 2 or f.shape[1] != 3 or not np.issubdtype(f.dtype, np.integer):
        raise InputError(f"mesh faces must be (F, 3) integers, got {f.shape} {f.dtype}")
    if f.size and (f.min() < 0 or f.max() >= len(v)):
        raise InputError(f"mesh faces index vertices outside 0..{len(v) - 1}")
    return v, f.astype(np.int64, copy=False)


def face_areas(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(F,) triangle areas ``|(b - a) x (c - a)| / 2`` in the square of the vertex unit."""
    v, f = _check_mesh(vertices, faces)
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    return 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)


def sample_surface(vertices: np.ndarray, faces: np.ndarray, count: int,
                   rng: np.random.Generator) -> SurfaceSamples:
    """Draw ``count`` points uniformly by area on a triangle mesh.

    Args:
        vertices: (V, 3) float mesh vertices.
        faces: (F, 3) int triangles.
        count: number of points M.
        rng: the random generator (the caller owns the seed).

    Returns:
        :class:`SurfaceSamples` with M points, their face ids and barycentric weights.
    """
    v, f = _check_mesh(vertices, faces)
    if count <= 0:
        raise InputError(f"sample count must be positive, got {count}")
    area = face_areas(v, f)
    usable = np.flatnonzero(area > MIN_FACE_AREA)
    if usable.size == 0:
        raise InputError(f"mesh has no triangle with area above {MIN_FACE_AREA} m^2 to sample")
    weights = area[usable] / area[usable].sum()
    face_ids = usable[rng.choice(usable.size, size=count, replace=True, p=weights)]
    u, w = rng.random(count), rng.random(count)
    r1 = np.sqrt(u)
    bary = np.stack([1.0 - r1, r1 * (1.0 - w), r1 * w], axis=1)
    tri = v[f[face_ids]]  # (M, 3 vertices, 3)
    points = np.einsum("mk,mkd->md", bary, tri)
    return SurfaceSamples(points, face_ids.astype(np.int64), bary)


def farthest_point_sampling(points: np.ndarray, count: int, rng: np.random.Generator) -> np.ndarray:
    """Indices of ``count`` points chosen greedily to be far from each other.

    Starting from one random index, each step takes the point whose squared distance to the chosen set
    ``d_i = min_{s in S} |p_i - p_s|^2`` is largest, then updates ``d`` with the new point: O(M x count)
    work, one vectorised numpy pass over the M candidates per step (float32 arithmetic, float64 input).

    Args:
        points: (M, 3) candidates.
        count: number of indices to return (<= M).
        rng: draws the first index.

    Returns:
        (count,) int64 indices into ``points``, in selection order, all distinct.
    """
    # Hand-written: no installed library offers FPS on CPU (torch_cluster / open3d are not dependencies).
    p = np.ascontiguousarray(np.asarray(points, dtype=np.float32))
    if p.ndim != 2 or p.shape[1] != 3:
        raise InputError(f"points must be (M, 3), got {p.shape}")
    m = len(p)
    if not 0 < count <= m:
        raise InputError(f"farthest-point sampling needs 0 < count <= {m} candidates, got {count}")
    out = np.empty(count, dtype=np.int64)
    out[0] = int(rng.integers(m))
    # Coordinates as separate contiguous columns: three fused multiply-adds per step beat a (M, 3) norm.
    x, y, z = (np.ascontiguousarray(p[:, i]) for i in range(3))
    dist = np.full(m, np.inf, dtype=np.float32)
    tmp = np.empty(m, dtype=np.float32)
    acc = np.empty(m, dtype=np.float32)
    for i in range(1, count):
        cx, cy, cz = p[out[i - 1]]
        np.subtract(x, cx, out=acc)
        np.multiply(acc, acc, out=acc)
        np.subtract(y, cy, out=tmp)
        np.multiply(tmp, tmp, out=tmp)
        acc += tmp
        np.subtract(z, cz, out=tmp)
        np.multiply(tmp, tmp, out=tmp)
        acc += tmp
        np.minimum(dist, acc, out=dist)
        out[i] = int(dist.argmax())
    return out


def sample_even(vertices: np.ndarray, faces: np.ndarray, count: int, seed: int,
                oversample: int = OVERSAMPLE) -> SurfaceSamples:
    """Area-weighted candidates (``count x oversample``) thinned to ``count`` points by FPS.

    Deterministic for a given ``seed`` (one ``numpy.random.default_rng(seed)`` drives both steps).
    """
    rng = np.random.default_rng(seed)
    candidates = sample_surface(vertices, faces, count * oversample, rng)
    return candidates.take(farthest_point_sampling(candidates.points, count, rng))
