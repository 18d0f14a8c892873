"""Binding points to a triangle mesh: the exact closest surface point, its triangle and weights.

For a query point x the binding is the triangle f* and barycentric weights b (b_k >= 0, sum 1) of the
closest point of the *whole* mesh::

    f* = argmin_f min_{y in triangle f} |x - y|,      y* = sum_k b_k v_{f*,k}

found with trimesh's exact closest-point query (an R-tree over triangle boxes, then exact
point-triangle distances), not by looking at faces around the nearest vertices (the reference's
k = 24 vertex search misses large triangles; UMR section 6 item 3).

The normal at a bound point interpolates area-weighted vertex normals::

    n_v = normalize( sum_{f incident to v} (b_f - a_f) x (c_f - a_f) )     (|cross| = 2 area)
    n(y*) = normalize( sum_k b_k n_{f*,k} )

so it varies smoothly across low-poly triangles instead of jumping at every edge. Meshes loaded as
triangle soups (STL) repeat a vertex once per triangle; with ``weld=True`` coincident vertices share
one normal.

The robot caller maps face ids to links; the human caller keeps (face id, weights) and transports
the point with the posed vertices: ``s(t) = sum_k b_k v_{f*,k}(t)`` (:func:`interpolate`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh

from umr_pin.errors import InputError

#: Vertices closer than this (mesh units) share a normal when welding.
WELD_TOLERANCE = 1e-7


@dataclass(frozen=True)
class MeshBinding:
    """Closest-point bindings of N query points.

    Attributes:
        face_ids: (N,) int64 triangle of each closest point.
        barycentric: (N, 3) float64 weights of that triangle's vertices (non-negative, rows sum to 1).
        points: (N, 3) float64 the closest surface points, ``sum_k b_k v_k``.
        normals: (N, 3) float64 unit interpolated vertex normals (outward for a CCW mesh).
        distance: (N,) float64 distance from each query point to its closest point.
    """

    face_ids: np.ndarray
    barycentric: np.ndarray
    points: np.ndarray
    normals: np.ndarray
    distance: np.ndarray


def _unit(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return np.divide(v, n, out=np.zeros_like(v), where=n > 0)


def weld_groups(vertices: np.ndarray, tolerance: float = WELD_TOLERANCE) -> np.ndarray:
    """(V,) int64 label per vertex; vertices whose coordinates round to the same multiple of
    ``tolerance`` share one (the labels number the distinct rounded points in lexicographic order).

    Equal to ``np.unique(keys, axis=0, return_inverse=True)[1]`` of the rounded keys, by one
    ``lexsort`` of the three columns: ``np.unique`` on rows sorts them as opaque records (its sort
    alone 9 ms for Anny's 13.7k vertices, this whole function 2.5 ms), and the evaluator welds
    every posed frame.
    """
    v = np.asarray(vertices, dtype=float).reshape(-1, 3)
    if not len(v):
        return np.zeros(0, dtype=np.int64)
    key = np.round(v / tolerance).astype(np.int64)
    order = np.lexsort((key[:, 2], key[:, 1], key[:, 0]))
    ks = key[order]
    new = np.ones(len(v), dtype=bool)
    new[1:] = (ks[1:] != ks[:-1]).any(axis=1)
    labels = np.empty(len(v), dtype=np.int64)
    labels[order] = np.cumsum(new) - 1
    return labels


def vertex_normals(vertices: np.ndarray, faces: np.ndarray, weld: bool = True) -> np.ndarray:
    """(V, 3) unit area-weighted vertex normals (see module); zero for a vertex of no triangle."""
    # Hand-written: trimesh's Trimesh.vertex_normals weights faces by corner angle, not by area.
    v = np.asarray(vertices, dtype=float)
    f = np.asarray(faces, dtype=np.int64)
    cross = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])  # (F, 3), |.| = 2 area
    group = weld_groups(v) if weld else np.arange(len(v))
    n = int(group.max()) + 1 if len(v) else 0
    # each group's sum over its corners in corner order (first corners of every face, then second,
    # then third), as np.add.at per corner summed them, by bincount (0.75 against 5.7 ms on Anny)
    at = group[f.T.reshape(-1)]
    w = np.tile(cross, (3, 1))
    acc = np.stack([np.bincount(at, weights=w[:, d], minlength=n) for d in range(3)], axis=1)
    return _unit(acc[group])


def interpolate(vertices: np.ndarray, faces: np.ndarray, face_ids: np.ndarray,
                barycentric: np.ndarray) -> np.ndarray:
    """``sum_k b_k v_{f,k}``: (..., V, 3) vertices (e.g. posed frames) -> (..., N, 3) bound points."""
    v = np.asarray(vertices, dtype=float)
    corners = np.asarray(faces, dtype=np.int64)[np.asarray(face_ids, dtype=np.int64)]  # (N, 3)
    return np.einsum("nk,...nkd->...nd", np.asarray(barycentric, dtype=float), v[..., corners, :])


def bind_to_mesh(points: np.ndarray, vertices: np.ndarray, faces: np.ndarray,
                 weld: bool = True) -> MeshBinding:
    """Bind each of ``points`` (N, 3) to the closest point of the mesh (``vertices`` (V, 3), ``faces`` (F, 3)).

    Returns a :class:`MeshBinding`; see the module docstring for the query and the normals.
    """
    p = np.asarray(points, dtype=float)
    v = np.asarray(vertices, dtype=float)
    f = np.asarray(faces)
    if p.ndim != 2 or p.shape[1] != 3 or not np.isfinite(p).all():
        raise InputError(f"points to bind must be a finite (N, 3) array, got {p.shape}")
    if v.ndim != 2 or v.shape[1] != 3 or f.ndim != 2 or f.shape[1] != 3 or len(f) == 0:
        raise InputError(f"binding mesh must have (V, 3) vertices and (F, 3) faces, got {v.shape}, {f.shape}")
    f = f.astype(np.int64)
    mesh = trimesh.Trimesh(v, f, process=False, validate=False)
    closest, _, face_ids = trimesh.proximity.closest_point(mesh, p)
    face_ids = np.asarray(face_ids, dtype=np.int64)
    tri = v[f[face_ids]]  # (N, 3, 3)
    bary = trimesh.triangles.points_to_barycentric(tri, closest, method="cramer")
    bad = ~np.isfinite(bary).all(axis=1)
    if bad.any():  # degenerate triangle: bind to its nearest corner
        corner = np.linalg.norm(tri[bad] - closest[bad, None, :], axis=2).argmin(axis=1)
        bary[bad] = np.eye(3)[corner]
    bary = np.clip(bary, 0.0, None)
    bary /= bary.sum(axis=1, keepdims=True)
    on_surface = np.einsum("nk,nkd->nd", bary, tri)
    vn = vertex_normals(v, f, weld=weld)
    normals = _unit(np.einsum("nk,nkd->nd", bary, vn[f[face_ids]]))
    flat = np.linalg.norm(normals, axis=1) < 0.5  # opposite vertex normals cancel: use the face normal
    if flat.any():
        normals[flat] = _unit(np.cross(tri[flat, 1] - tri[flat, 0], tri[flat, 2] - tri[flat, 0]))
    return MeshBinding(face_ids, bary, on_surface, normals, np.linalg.norm(p - on_surface, axis=1))


def point_labels(faces: np.ndarray, face_ids: np.ndarray, barycentric: np.ndarray,
                 vertex_labels: np.ndarray) -> np.ndarray:
    """(N,) label of each bound point: the label of its triangle's vertex with the largest weight."""
    corners = np.asarray(faces, dtype=np.int64)[np.asarray(face_ids, dtype=np.int64)]
    heaviest = np.asarray(barycentric).argmax(axis=1)
    return np.asarray(vertex_labels)[corners[np.arange(len(corners)), heaviest]]
