"""One call for Stage I: sample, normalise, build the geodesic graph, train, bind, cache.

Inputs are plain arrays in the world frame (z up, facing +x, metres):

* human: the template mesh (T-pose vertices and faces), optional per-vertex segment labels, and its
  pelvis centre (default: :func:`~.canonical.pelvis_center_from_segments`);
* robot: its exterior mesh in the T-pose (vertices, faces, a link id per face), N points sampled on it
  (the robot side owns the exterior filter and sampling), its pelvis centre and a hash of its
  description and mesh files.

Steps: N human samples (area-weighted candidates + FPS, seeded), sorted by
:func:`~.canonical.template_order`; both clouds in their :class:`~.canonical.CanonicalFrame`; geodesic
k-NN on the human mesh; :func:`~.train.train_correspondence`; the robot side mapped back to metres and
snapped to the robot mesh (:func:`~.binding.bind_to_mesh`), which gives each slot a face, a link and a
normal. Human slots are the samples themselves (exactly on the template, face + weights known); in
``train_human`` mode they are the human reconstruction snapped to the template.

With ``cache_path`` the result is stored under :func:`~.cache.cache_key` of every input (meshes,
labels, centres, robot samples and hash, settings, seeds, the torch version) and reused only when that
key matches.
"""

from __future__ import annotations

import dataclasses
import logging
import os
from dataclasses import dataclass

import numpy as np
import torch

from umr_pin.errors import InputError

from .binding import bind_to_mesh, point_labels
from .cache import cache_key, load_correspondence, save_correspondence
from .canonical import CanonicalFrame, pelvis_center_from_segments, template_order
from .geodesic import geodesic_knn
from .sampling import OVERSAMPLE, sample_even
from .train import TrainSettings, train_correspondence

log = logging.getLogger(__name__)

#: Human sampling seed (reference: 0 + 1000 x (spec index + 1) for the single default template).
HUMAN_SEED = 1000


@dataclass(frozen=True)
class Correspondence:
    """N ordered pairs (human slot i <-> robot slot i) with their bindings.

    Attributes:
        key: the cache key of the inputs that produced it.
        human_face_ids: (N,) int64 template triangle of each human slot.
        human_barycentric: (N, 3) float64 weights on that triangle.
        human_points: (N, 3) metres, template (T-pose) positions.
        human_labels: (N,) int64 segment label per slot (-1 when the template has no labels).
        robot_face_ids: (N,) int64 robot mesh triangle of each robot slot.
        robot_barycentric: (N, 3) float64 weights on that triangle.
        robot_points: (N, 3) metres, T-pose world positions on the robot surface.
        robot_normals: (N, 3) unit outward normals at ``robot_points``.
        robot_link_ids: (N,) int64 link id (the caller's face -> link table) of each robot slot.
        robot_offsets: (N,) float64 metres between the network's point and its surface projection.
        human_center, robot_center: (3,) metres, the pelvis centres used for normalisation.
        human_height, robot_height: metres, the normalisation heights.
        chamfer: (steps,) training Chamfer (canonical units) per step.
    """

    key: str
    human_face_ids: np.ndarray
    human_barycentric: np.ndarray
    human_points: np.ndarray
    human_labels: np.ndarray
    robot_face_ids: np.ndarray
    robot_barycentric: np.ndarray
    robot_points: np.ndarray
    robot_normals: np.ndarray
    robot_link_ids: np.ndarray
    robot_offsets: np.ndarray
    human_center: np.ndarray
    robot_center: np.ndarray
    human_height: float
    robot_height: float
    chamfer: np.ndarray

    @property
    def n_slots(self) -> int:
        return len(self.human_points)

    def arrays(self) -> dict[str, np.ndarray]:
        """Every field except ``key`` as arrays (for :func:`~.cache.save_correspondence`)."""
        return {f.name: np.asarray(getattr(self, f.name)) for f in dataclasses.fields(self) if f.name != "key"}

    @classmethod
    def from_arrays(cls, key: str, data: dict[str, np.ndarray]) -> Correspondence:
        names = [f.name for f in dataclasses.fields(cls) if f.name != "key"]
        missing = [n for n in names if n not in data]
        if missing:
            raise InputError(f"stored correspondence lacks {missing}; rebuild it")
        values = {n: data[n] for n in names}
        values["human_height"] = float(values["human_height"])
        values["robot_height"] = float(values["robot_height"])
        return cls(key=key, **values)


def _mesh(vertices: np.ndarray, faces: np.ndarray, name: str) -> tuple[np.ndarray, np.ndarray]:
    v = np.asarray(vertices, dtype=float)
    f = np.asarray(faces)
    if v.ndim != 2 or v.shape[1] != 3 or f.ndim != 2 or f.shape[1] != 3 or not np.issubdtype(f.dtype, np.integer):
        raise InputError(f"{name}: expected (V, 3) vertices and (F, 3) integer faces, got {v.shape}, {f.shape}")
    return v, f.astype(np.int64)


def build_correspondence(template: np.ndarray, template_faces: np.ndarray, robot_vertices: np.ndarray,
                         robot_faces: np.ndarray, robot_face_links: np.ndarray, robot_samples: np.ndarray,
                         robot_center: np.ndarray, robot_hash: str, *, segment_labels: np.ndarray | None = None,
                         human_center: np.ndarray | None = None,
                         settings: TrainSettings | None = None, human_seed: int = HUMAN_SEED,
                         oversample: int = OVERSAMPLE, cache_path: str | os.PathLike | None = None,
                         progress: bool = True) -> Correspondence:
    """Stage I end to end (see module docstring).

    Args:
        template: (V, 3) human T-pose vertices, metres, world frame.
        template_faces: (F, 3) int template triangles.
        robot_vertices: (Vr, 3) robot exterior mesh at the T-pose, metres, world frame.
        robot_faces: (Fr, 3) int robot triangles (outward wound).
        robot_face_links: (Fr,) int link (e.g. Pinocchio joint) id of each robot triangle.
        robot_samples: (M, 3) points sampled on the robot exterior (the Chamfer target).
        robot_center: (3,) robot pelvis position at the T-pose, metres.
        robot_hash: hash of the robot description and mesh bytes (part of the cache key).
        segment_labels: (V,) int template segment labels (needed when ``human_center`` is not given).
        human_center: (3,) human pelvis; default: mean of the ``hips`` vertices.
        settings: training settings (default :class:`TrainSettings`); ``num_points`` human slots are sampled.
        human_seed: seed of the human sampling.
        oversample: human candidates per slot before farthest-point sampling.
        cache_path: optional ``.npz`` to reuse (when its key matches) and to write.
        progress: show a progress bar while training.
    """
    settings = TrainSettings() if settings is None else settings
    tv, tf = _mesh(template, template_faces, "human template")
    rv, rf = _mesh(robot_vertices, robot_faces, "robot mesh")
    links = np.asarray(robot_face_links, dtype=np.int64)
    if links.shape != (len(rf),):
        raise InputError(f"robot_face_links must be ({len(rf)},), one link per robot face, got {links.shape}")
    samples = np.asarray(robot_samples, dtype=float)
    labels = None if segment_labels is None else np.asarray(segment_labels, dtype=np.int64)
    if human_center is None:
        if labels is None:
            raise InputError("build_correspondence needs human_center or segment_labels to place the human pelvis")
        human_center = pelvis_center_from_segments(tv, labels)
    hc = np.asarray(human_center, dtype=float)
    rc = np.asarray(robot_center, dtype=float)
    key = cache_key(template=tv, template_faces=tf, segment_labels=labels, human_center=hc,
                    robot_hash=str(robot_hash), robot_vertices=rv, robot_faces=rf, robot_face_links=links,
                    robot_samples=samples, robot_center=rc, settings=settings, human_seed=int(human_seed),
                    oversample=int(oversample), torch=torch.__version__)
    if cache_path is not None:
        stored = load_correspondence(cache_path, key)
        if stored is not None:
            log.info("Stage I correspondence reused from %s", cache_path)
            return Correspondence.from_arrays(key, stored)

    hframe = CanonicalFrame.from_mesh(tv, hc, name="human template")
    rframe = CanonicalFrame.from_mesh(rv, rc, name="robot mesh")
    human = sample_even(tv, tf, settings.num_points, human_seed, oversample)
    human = human.take(template_order(hframe.to_canonical(human.points)))
    neighbours = geodesic_knn(tv, tf, human.points, human.face_ids, k=settings.geodesic_k)
    robot_side, history = train_correspondence(hframe.to_canonical(human.points), rframe.to_canonical(samples),
                                               neighbours, settings, progress=progress)
    if settings.train_human:
        hb = bind_to_mesh(hframe.from_canonical(history["human_side"]), tv, tf)
        h_face, h_bary, h_pts = hb.face_ids, hb.barycentric, hb.points
    else:
        h_face, h_bary, h_pts = human.face_ids, human.barycentric, human.points
    rb = bind_to_mesh(rframe.from_canonical(robot_side), rv, rf)
    result = Correspondence(
        key=key, human_face_ids=h_face, human_barycentric=h_bary, human_points=h_pts,
        human_labels=(point_labels(tf, h_face, h_bary, labels) if labels is not None
                      else np.full(len(h_face), -1, dtype=np.int64)),
        robot_face_ids=rb.face_ids, robot_barycentric=rb.barycentric, robot_points=rb.points,
        robot_normals=rb.normals, robot_link_ids=links[rb.face_ids], robot_offsets=rb.distance,
        human_center=hc, robot_center=rc, human_height=hframe.scale, robot_height=rframe.scale,
        chamfer=history["chamfer"])
    log.info("Stage I: %d slots, robot points moved %.1f mm (p95) onto the surface", result.n_slots,
             1e3 * float(np.percentile(rb.distance, 95)))
    if cache_path is not None:
        save_correspondence(cache_path, result.arrays(), key)
    return result
