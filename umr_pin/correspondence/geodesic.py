"""Geodesic k-nearest-neighbour graph of surface samples (the paper's "geodesic precomputation").

Graph (reference UMR section 1.8, plus one refinement):

* nodes: the V mesh vertices, then the N sample points (node ``V + i`` is sample ``i``);
* edges: every unique mesh edge, weighted by its Euclidean length; every sample to the three
  vertices of its triangle, weighted by the Euclidean distance;
* refinement (not in the reference): two samples on the *same* triangle are also joined by their
  straight segment, which is their exact geodesic inside a flat triangle. Without it, two samples on one
  large triangle are only connected through a corner, which distorts distances on low-poly meshes.

Distances are shortest paths in that graph (``scipy.sparse.csgraph.dijkstra``, undirected), an upper
bound on the true geodesic distance. Each sample keeps its ``k`` nearest *other* samples.

Speed: full Dijkstra rows cost O(nodes log nodes) per source. A radius ``limit`` stops each search
early. It starts at ``radius_factor`` times the radius of a geodesic disc expected to hold k samples,
``rho = sqrt(k A / (pi N))`` for total area A, and is doubled for the samples that still have fewer
than k neighbours inside it, so the answer equals the unlimited search.
"""

from __future__ import annotations

import logging

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import dijkstra
from scipy.spatial import cKDTree

from umr_pin.errors import InputError

from umr_pin.sampling import face_areas

log = logging.getLogger(__name__)

#: Geodesic neighbours per sample (reference value).
K_NEIGHBOURS = 32
#: Sources per Dijkstra call (bounds the dense (chunk, nodes) distance block to ~chunk x nodes x 8 bytes).
CHUNK = 256


def sample_graph(vertices: np.ndarray, faces: np.ndarray, sample_points: np.ndarray,
                 sample_face_ids: np.ndarray, same_face_radius: float | None = None) -> sp.csr_matrix:
    """The weighted graph (V + N, V + N) of the module docstring, symmetric CSR, metres.

    Args:
        vertices: (V, 3) mesh vertices.
        faces: (F, 3) int triangles.
        sample_points: (N, 3) samples on the mesh.
        sample_face_ids: (N,) triangle of each sample.
        same_face_radius: join same-triangle samples closer than this (default: 4 x the mean sample
            spacing ``sqrt(A / N)``); ``0`` disables the refinement (the reference graph).
    """
    v = np.asarray(vertices, dtype=float)
    f = np.asarray(faces, dtype=np.int64)
    s = np.asarray(sample_points, dtype=float)
    fid = np.asarray(sample_face_ids, dtype=np.int64)
    if s.ndim != 2 or s.shape[1] != 3 or fid.shape != (len(s),):
        raise InputError(f"samples must be (N, 3) with (N,) face ids, got {s.shape} and {fid.shape}")
    if fid.size and (fid.min() < 0 or fid.max() >= len(f)):
        raise InputError(f"sample face ids must lie in 0..{len(f) - 1}")
    nv, ns = len(v), len(s)
    edges = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    edges = np.unique(np.sort(edges, axis=1), axis=0)
    rows = [edges[:, 0]]
    cols = [edges[:, 1]]
    w = [np.linalg.norm(v[edges[:, 0]] - v[edges[:, 1]], axis=1)]
    corner = f[fid]  # (N, 3)
    rows.append(np.repeat(nv + np.arange(ns), 3))
    cols.append(corner.reshape(-1))
    w.append(np.linalg.norm(np.repeat(s, 3, axis=0) - v[corner.reshape(-1)], axis=1))
    if same_face_radius is None:
        same_face_radius = 4.0 * np.sqrt(face_areas(v, f).sum() / max(ns, 1))
    if same_face_radius > 0 and ns > 1:
        pairs = cKDTree(s).query_pairs(same_face_radius, output_type="ndarray")
        pairs = pairs[fid[pairs[:, 0]] == fid[pairs[:, 1]]]
        rows.append(nv + pairs[:, 0])
        cols.append(nv + pairs[:, 1])
        w.append(np.linalg.norm(s[pairs[:, 0]] - s[pairs[:, 1]], axis=1))
    r, c, d = np.concatenate(rows), np.concatenate(cols), np.concatenate(w)
    # A zero-length edge would vanish from a sparse matrix (a sample on a vertex): keep it, tiny.
    d = np.maximum(d, 1e-12)
    n = nv + ns
    g = sp.coo_matrix((np.concatenate([d, d]), (np.concatenate([r, c]), np.concatenate([c, r]))), shape=(n, n))
    return g.tocsr()  # duplicates (a mesh edge listed twice) are summed by tocsr: removed by unique above


def _knn_rows(dist: np.ndarray, self_cols: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """k smallest finite distances per row of ``dist`` (sources, N), excluding each row's own column."""
    dist = dist.copy()
    dist[np.arange(len(dist)), self_cols] = np.inf
    idx = np.argpartition(dist, k - 1, axis=1)[:, :k]
    dk = np.take_along_axis(dist, idx, axis=1)
    order = np.argsort(dk, axis=1, kind="stable")
    return np.take_along_axis(idx, order, axis=1), np.take_along_axis(dk, order, axis=1)


def geodesic_knn(vertices: np.ndarray, faces: np.ndarray, sample_points: np.ndarray,
                 sample_face_ids: np.ndarray, k: int = K_NEIGHBOURS, radius_factor: float = 2.0,
                 same_face_radius: float | None = None) -> np.ndarray:
    """Indices (N, k) int64 of each sample's k geodesically nearest other samples, nearest first.

    See the module docstring for the graph and the adaptive radius. Samples on a mesh component that
    holds fewer than k + 1 samples get their missing neighbours from Euclidean nearest samples, with a
    warning (the geodesic distance to another component is infinite).

    Args:
        vertices: (V, 3) mesh vertices (any unit; distances are only compared).
        faces: (F, 3) int triangles.
        sample_points: (N, 3) samples on the mesh (N > k).
        sample_face_ids: (N,) triangle of each sample.
        k: neighbours per sample.
        radius_factor: first search radius in units of the expected k-neighbour radius.
        same_face_radius: see :func:`sample_graph`.
    """
    s = np.asarray(sample_points, dtype=float)
    ns = len(s)
    if not 0 < k < ns:
        raise InputError(f"geodesic k must satisfy 0 < k < number of samples {ns}, got {k}")
    graph = sample_graph(vertices, faces, s, sample_face_ids, same_face_radius)
    nv = graph.shape[0] - ns
    area = face_areas(vertices, faces).sum()
    limit = radius_factor * np.sqrt(k * area / (np.pi * ns))
    out = np.full((ns, k), -1, dtype=np.int64)
    todo = np.arange(ns)
    while todo.size:
        unlimited = not np.isfinite(limit)
        missing = []
        for start in range(0, todo.size, CHUNK):
            src = todo[start:start + CHUNK]
            dist = dijkstra(graph, directed=False, indices=nv + src, limit=limit)[:, nv:]
            idx, dk = _knn_rows(dist, src, k)
            ok = np.isfinite(dk[:, -1])
            out[src[ok]] = idx[ok]
            if unlimited:
                # Disconnected component with too few samples: complete with Euclidean neighbours.
                tree = cKDTree(s) if (~ok).any() else None
                for row in np.flatnonzero(~ok):
                    good = idx[row][np.isfinite(dk[row])]
                    _, cand = tree.query(s[src[row]], k=2 * k + 1)
                    taken = set(good.tolist()) | {int(src[row])}
                    extra = [c for c in cand.tolist() if c not in taken]
                    out[src[row]] = np.concatenate([good, extra[:k - len(good)]])
                if (~ok).any():
                    log.warning("%d samples lie on mesh components with fewer than %d other samples; "
                                "their missing neighbours are Euclidean", int((~ok).sum()), k)
            else:
                missing.append(src[~ok])
        todo = np.concatenate(missing) if missing else np.empty(0, dtype=np.int64)
        if todo.size:
            log.debug("geodesic radius %.4g too small for %d samples; doubling", limit, todo.size)
            limit = limit * 2.0 if limit * 2.0 < 1e3 * np.sqrt(area) else np.inf
    return out


def edge_pairs(neighbours: np.ndarray) -> np.ndarray:
    """(N, k) neighbour table -> (N k, 2) int64 directed edges ``(i, neighbours[i, j])``."""
    nb = np.asarray(neighbours, dtype=np.int64)
    return np.stack([np.repeat(np.arange(len(nb)), nb.shape[1]), nb.reshape(-1)], axis=1)
